"""`g2g config` and `g2g list` stay light: no SAPIEN, no warp (a CUDA-extension build), no MuJoCo, no pinocchio."""

from __future__ import annotations

import subprocess
import sys

import pytest

HEAVY = ("sapien", "warp", "mujoco", "pinocchio", "dex_retargeting", "rerun")


@pytest.mark.parametrize("argv", [["config"], ["list"], ["config", "--explain"]])
def test_config_and_list_import_nothing_heavy(argv):
    code = (
        "import sys, io, contextlib\n"
        "from g2g.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        f"    rc = main({argv!r})\n"
        f"heavy = sorted(m for m in sys.modules if m.split('.')[0] in {HEAVY!r})\n"
        "print(rc, ' '.join(heavy))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    rc, _, heavy = out.stdout.strip().partition(" ")
    assert rc == "0" and heavy == "", f"g2g {' '.join(argv)} imported {heavy}"
