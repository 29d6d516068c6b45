"""`g2g data synth --shard I/N` into one shared root, its lock, `--print-config` with --out/--hands, and
the per-object table of `g2g data show` (g2g/data/lock.py, g2g/data/synth.py, g2g/data/stats.py)."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from g2g.cli import main
from g2g.data.config import SynthConfig
from g2g.data.lock import parse_shard, shard_of, synth_lock
from g2g.data.storage import DatasetError, grasp_path, load_grasps, read_manifest
from g2g.physics.record import PhysicsRecord

ROOT = Path(__file__).resolve().parents[1]
OBJECTS = ["box_000", "sphere_000", "cylinder_000"]
HANDS = ["allegro"]


def fake_physics(hand, obj, g):
    """Grasps pass by object (stands in for SAPIEN): every one on the sphere, one in two on the cylinder,
    none on the box, so that the yields differ and are known."""
    passes = {"sphere_000": lambda i: True, "cylinder_000": lambda i: i % 2 == 0}.get(obj.id, lambda i: False)
    return [PhysicsRecord(success=passes(i), reason="ok" if passes(i) else "dropped", penetration=0.0, index=i)
            for i in range(len(g))]


def tiny() -> SynthConfig:
    return SynthConfig(objects=OBJECTS, candidates=4, iterations=2, rounds=1, num_valid=1, object_points=32,
                       hand_points=32, sdf_grid=16, seed=5, jobs=1)


def _synth(root: Path, shard=None) -> dict:
    from g2g.data.synth import synthesize

    return synthesize(tiny(), root, HANDS, show_progress=False, physics=fake_physics, shard=shard)


def test_shards_fill_one_root_as_an_unsharded_run_does(tmp_path, capsys):
    whole = _synth(tmp_path / "whole")
    parts = [_synth(tmp_path / "shared", (i, 2)) for i in (1, 0)]  # any order, one root
    assert whole["pairs"] == 3 and [p["pairs"] for p in parts] == [2, 1] and parts[0]["pairs_total"] == 3
    a, b = read_manifest(tmp_path / "whole"), read_manifest(tmp_path / "shared")
    assert a["hands"].keys() == b["hands"].keys() == {"allegro"}
    assert sorted(b["hands"]["allegro"]) == sorted(OBJECTS)  # every pair once
    for o in OBJECTS:  # each pair is seeded by (hand, object): the same grasps wherever it was made
        x, y = load_grasps(grasp_path(tmp_path / "whole", "allegro", o)), load_grasps(grasp_path(tmp_path / "shared", "allegro", o))
        assert np.array_equal(x.g, y.g) and np.array_equal(x.success, y.success)
    assert main(["data", "show", str(tmp_path / "whole")]) == 0
    out_whole = capsys.readouterr().out
    assert main(["data", "show", str(tmp_path / "shared")]) == 0
    out_shared = capsys.readouterr().out
    strip = lambda text: [line.split()[:5] for line in text.splitlines() if line.startswith("allegro")]  # noqa: E731
    assert strip(out_whole) == strip(out_shared) and strip(out_shared)[0][1] == "3"  # 3 pairs, counted once


def test_shard_blocks_cover_every_pair_once():
    pairs = [(h, o) for o in range(7) for h in "ab"]
    for n in (1, 2, 3, 5, 14, 20):
        blocks = [shard_of(pairs, i, n) for i in range(n)]
        assert [p for b in blocks for p in b] == pairs
        assert max(map(len, blocks)) - min(map(len, blocks)) <= 1
    assert parse_shard("2/4") == (2, 4) and parse_shard(" 0 / 1 ") == (0, 1)
    for bad in ("4/4", "-1/4", "1", "a/b", "1/0"):
        with pytest.raises(ValueError, match="expected I/N with 0 <= I < N"):
            parse_shard(bad)


def test_bad_shard_is_one_line(capsys):
    assert main(["data", "synth", "--shard", "3/2", "--out", "/nonexistent/never"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--shard '3/2'" in err and "Traceback" not in err


def test_overlapping_runs_refuse_and_disjoint_shards_do_not(tmp_path):
    root = tmp_path / "data"
    with synth_lock(root, (0, 2)):
        with pytest.raises(DatasetError, match="another g2g data synth is writing shard 0/2"):
            _synth(root, (0, 2))
        with pytest.raises(DatasetError, match="shard 0/2 .* overlap"):
            _synth(root)  # the whole root overlaps every shard
        with pytest.raises(DatasetError, match="shard 0/2 .* overlap"):
            _synth(root, (1, 3))  # another split: its pairs overlap
        assert _synth(root, (1, 2))["pairs"] == 2  # the other half runs beside it
    assert _synth(root)["skipped"] == 2  # released: the whole root now runs (and resumes)


def test_runs_over_other_hands_share_a_root_and_overlapping_hands_refuse(tmp_path):
    """A sweep's data stages, one per hand, write one root at once: a run over other hands' pairs starts beside
    a holder; a run over any of its hands (or over every hand) refuses."""
    root = tmp_path / "data"
    with synth_lock(root, hands=["human"]):
        assert _synth(root)["pairs"] == 3  # allegro's pairs only: disjoint from the holder's
        with pytest.raises(DatasetError, match="another g2g data synth is writing the whole root for human"):
            with synth_lock(root, hands=["human", "shadow"]):
                pass
        with pytest.raises(DatasetError, match="overlap"):
            with synth_lock(root):  # every hand: overlaps
                pass
    with synth_lock(root):  # every hand after the holder left
        with pytest.raises(DatasetError, match="overlap"):
            _synth(root)


def test_second_concurrent_synth_on_one_out_refuses_in_one_line(tmp_path, capsys):
    """A real second process holds the root (as a running `g2g data synth` does); the CLI refuses up front and
    changes nothing; once the holder is killed (SIGKILL: no clean-up ran) the root is free again."""
    root = tmp_path / "data"
    holder = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
        import sys, time
        from g2g.data.lock import synth_lock
        with synth_lock({str(root)!r}):
            print("holding", flush=True)
            time.sleep(60)
        """)], stdout=subprocess.PIPE, text=True, cwd=ROOT, env={**__import__("os").environ, "PYTHONPATH": str(ROOT)})
    try:
        assert holder.stdout.readline().strip() == "holding"
        before = sorted(p.name for p in root.iterdir())
        assert main(["data", "synth", "--out", str(root), "--hands", "allegro"]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "another g2g data synth is writing" in err and "Traceback" not in err
        assert f"pid {holder.pid}" in err
        assert sorted(p.name for p in root.iterdir()) == before  # no synth.toml, manifest or grasps written
    finally:
        holder.kill()
        holder.wait()
    with synth_lock(root):  # the kernel released the killed holder's lock
        pass


def test_print_config_shows_out_and_hands(tmp_path, capsys):
    import tomllib

    assert main(["data", "synth", "--print-config", "--out", str(tmp_path / "elsewhere"), "--hands", "allegro", "shadow"]) == 0
    printed = tomllib.loads(capsys.readouterr().out)
    assert printed["data"]["root"] == str(tmp_path / "elsewhere") and printed["data"]["hands"] == ["allegro", "shadow"]
    assert not (tmp_path / "elsewhere").exists()  # printed, not run


def test_data_show_lists_objects_lowest_yield_first(tmp_path, capsys):
    root = tmp_path / "data"
    _synth(root)
    expected = []
    for o in OBJECTS:
        rs = load_grasps(grasp_path(root, "allegro", o))
        expected.append((int(rs.success.sum()) / len(rs), o, int(rs.success.sum()), len(rs)))
    expected.sort()
    assert [e[1] for e in expected] == ["box_000", "cylinder_000", "sphere_000"]  # 0, 1/2, 1 of the grasps pass
    assert main(["data", "show", str(root)]) == 0
    lines = capsys.readouterr().out.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("object "))
    rows = [line.split() for line in lines[start + 1:start + 1 + len(OBJECTS)]]
    assert [r[0] for r in rows] == [e[1] for e in expected]
    for r, (y, _, ok, n) in zip(rows, expected):
        assert (int(r[2]), int(r[3]), float(r[4]), r[5]) == (n, ok, round(100 * y, 1), f"{ok}/{n}")
