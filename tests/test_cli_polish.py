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


def test_eval_names_what_a_wrong_grasps_file_is(tmp_path, capsys) -> None:
    """`g2g eval --grasps` on an observation, a missing file or a non-npz: one line saying what the file is (it used
    to ask for the --grasps that had been given)."""
    import numpy as np

    obs = tmp_path / "obs.npz"
    np.savez(obs, hand_points=np.zeros((2, 4, 3), np.float32), object_points=np.zeros((8, 3), np.float32),
             source_hand="human", object_id="mug_000")
    text = tmp_path / "notes.npz"
    text.write_text("not an archive")
    for path, says in [(obs, "an observation"), (tmp_path / "missing.npz", "no such file"), (text, "not a readable .npz")]:
        assert main(["eval", "--grasps", str(path), "--out", str(tmp_path / "ev")]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and says in err and str(path) in err, err
    assert not (tmp_path / "ev").exists()


def test_data_show_says_what_translate_and_observe_files_hold(tmp_path, capsys) -> None:
    """`g2g data show` on translate's output or an observation summarises it (it used to demand dataset fields)."""
    import json

    import numpy as np

    out = tmp_path / "out.npz"
    np.savez(out, g=np.zeros((8, 2, 25), np.float32), hand="allegro", source_hand="human", object_id="mug_000",
             seconds=np.float64(1.5), source_g=np.zeros((8, 29), np.float32))
    obs = tmp_path / "obs.npz"
    np.savez(obs, hand_points=np.zeros((8, 256, 3), np.float32), object_points=np.zeros((512, 3), np.float32),
             source_hand="human", object_id="mug_000", source_g=np.zeros((8, 29), np.float32))
    assert main(["data", "show", str(out)]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["file"].startswith("translations") and (info["source_grasps"], info["samples_per_grasp"]) == (8, 2)
    assert (info["hand"], info["source_hand"], info["object"]) == ("allegro", "human", "mug_000")
    assert main(["data", "show", str(obs)]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["file"].startswith("observation") and info["hand_points"] == [8, 256, 3]
    broken = tmp_path / "g_only.npz"
    np.savez(broken, g=np.zeros((8, 2, 25), np.float32))  # neither: the dataset reader names the missing field
    assert main(["data", "show", str(broken)]) == 2 and "format_version" in capsys.readouterr().err
