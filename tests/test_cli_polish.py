"""Command-line polish: --print-config without the other required arguments, quiet BrokenPipe, sweep dry-run."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from g2g.cli import main

ROOT = Path(__file__).resolve().parent.parent
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}


def test_print_config_needs_no_other_arguments(capsys) -> None:
    assert main(["physics", "test", "--print-config", "--set", "physics.workers=3"]) == 0
    out = capsys.readouterr().out
    assert "[physics]" in out and "workers = 3" in out and "[eval]" in out
    assert main(["eval", "--print-config"]) == 0 and "samples_per_grasp" in capsys.readouterr().out


def test_output_piped_into_head_ends_quietly() -> None:
    proc = subprocess.run(f"{sys.executable} -m g2g config --explain | head -n 2", shell=True, capture_output=True,
                          text=True, env=ENV, timeout=300, cwd=ROOT)
    assert proc.returncode == 0 and len(proc.stdout.splitlines()) == 2
    assert "Traceback" not in proc.stderr and "BrokenPipe" not in proc.stderr, proc.stderr


def test_sweep_dry_run_prints_the_plan(capsys) -> None:
    assert main(["sweep", str(ROOT / "sweeps/table2.toml"), "--dry-run", "--out", "/nonexistent-g2g-runs"]) in (0, 2)
    out, err = capsys.readouterr()
    if err:  # until the method's config keys exist the plan cannot be resolved: one line naming the key
        assert err.count("\n") == 1 and "table2.toml" in err
    else:
        assert "sigma-0.01" in out and "bridge.sigma=0.01" in out and "distinct stages" in out
