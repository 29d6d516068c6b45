"""Synthesis -> files -> manifest -> resume -> per-object batches -> cached descriptors (tiny config)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from g2g.data.config import LoaderConfig, ObservationConfig, SynthConfig
from g2g.data.storage import DatasetError, grasp_path, load_grasps, read_manifest
from g2g.physics.config import PhysicsTestConfig

HAND = "allegro"
OBJECTS = ["box_000", "sphere_000"]
TINY_PHYSICS = PhysicsTestConfig(workers=1, settle_steps=30, settle_min_steps=10, push_steps=10)


def tiny_cfg(**kw) -> SynthConfig:
    base = dict(objects=OBJECTS, candidates=8, iterations=8, rounds=1, num_valid=1, object_points=64,
                hand_points=128, seed=3, jobs=2)
    base.update(kw)
    return SynthConfig(**base)


PROGRESS: list[tuple[str, str, str]] = []
"""(hand, object, message) as the parent received them while the module's dataset was made (jobs = 2)."""


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    from g2g.data.synth import synthesize

    out = tmp_path_factory.mktemp("data")
    summary = synthesize(tiny_cfg(), out, [HAND], show_progress=False, physics_config=TINY_PHYSICS,
                         on_progress=lambda *m: PROGRESS.append(m))
    assert summary["pairs"] == 2 and len(summary["made"]) == 2
    return out


def test_worker_progress_reaches_the_parent(root):
    """With worker processes, each optimiser chunk and physics batch of every pair reaches the parent."""
    for o in OBJECTS:
        msgs = [m for h, ob, m in PROGRESS if (h, ob) == (HAND, o)]
        assert [m for m in msgs if "optimising" in m] == [f"round 0: optimising {i}/8" for i in range(1, 9)]
        assert "round 0: physics 8/8" in msgs
        assert msgs[-1].startswith("round 0: ") and msgs[-1].endswith("total")


def test_synth_workers_report_progress_and_die_with_their_parent(tmp_path):
    """`jobs = 2`: the parent hears a worker mid-pair; after SIGKILL of the parent its workers exit."""
    import os
    import signal
    import subprocess
    import sys
    import textwrap
    import time
    from pathlib import Path

    script = tmp_path / "parent.py"
    script.write_text(textwrap.dedent(f"""
        import multiprocessing as mp, sys, time
        sys.path.insert(0, {str(Path(__file__).resolve().parents[1])!r})
        from g2g.data.config import SynthConfig
        from g2g.data.synth import synthesize
        from g2g.physics.config import PhysicsTestConfig

        def heard(hand, obj, msg):
            pids = " ".join(str(p.pid) for p in mp.active_children())
            print(f"{{pids}}|{{obj}} {{msg}}", flush=True)

        if __name__ == "__main__":
            cfg = SynthConfig(objects=["box_000", "sphere_000"], candidates=8, iterations=4000, rounds=1, num_valid=1,
                              object_points=64, hand_points=128, seed=3, jobs=2)
            synthesize(cfg, {str(tmp_path / "data")!r}, ["allegro"], show_progress=False, on_progress=heard,
                       physics_config=PhysicsTestConfig(workers=1, settle_steps=30, settle_min_steps=10, push_steps=10))
    """))
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    try:
        line = parent.stdout.readline()  # the first progress message: a worker is mid-pair
        assert "optimising" in line, line
        workers = [int(p) for p in line.split("|")[0].split()]
        assert len(workers) >= 1
    finally:
        parent.send_signal(signal.SIGKILL)
        parent.wait()
    deadline = time.time() + 10
    alive = list(workers)
    while alive and time.time() < deadline:
        alive = []
        for pid in workers:
            try:
                os.kill(pid, 0)
            except ProcessLookupError:
                continue
            stat = Path(f"/proc/{pid}/stat")  # a zombie (exited, not yet reaped) counts as gone
            if stat.exists() and stat.read_text().split()[2] != "Z":
                alive.append(pid)
        time.sleep(0.1)
    for pid in alive:
        os.kill(pid, signal.SIGKILL)
    assert not alive, f"synth workers {alive} outlived their SIGKILLed parent"


def test_files_hold_every_candidate_with_records(root):
    cfg = tiny_cfg()
    for o in OBJECTS:
        rs = load_grasps(grasp_path(root, HAND, o))
        assert rs.g.shape == (cfg.candidates, 9 + 16) and rs.success.shape == (cfg.candidates,)
        for field in ("reason", "penetration", "displacement", "num_contacts"):
            assert field in rs.records and len(rs.records[field]) == cfg.candidates
        assert set(rs.energy) >= {"fc", "dis", "pen", "spen", "joints", "total"}
        assert "candidates = 8" in rs.config and rs.format_version == 1
        assert rs.split in ("train", "test") and rs.meta["physics_config"]["push_steps"] == 10
    m = read_manifest(root)
    assert sorted(m["hands"][HAND]) == sorted(OBJECTS)
    assert m["objects"]["name"] == "procedural" and m["objects"]["count"] == 48  # the whole set config


def test_resume_skips_done_pairs_and_is_seeded(root):
    from g2g.data.synth import synthesize

    before = load_grasps(grasp_path(root, HAND, OBJECTS[0])).g
    summary = synthesize(tiny_cfg(), root, [HAND], show_progress=False, physics_config=TINY_PHYSICS)
    assert summary["skipped"] == 2 and summary["made"] == []
    with pytest.raises(DatasetError, match="iterations"):
        synthesize(tiny_cfg(iterations=9), root, [HAND], show_progress=False, physics_config=TINY_PHYSICS)
    with pytest.raises(DatasetError, match="physics.push_steps"):  # the experiment's [physics] is part of the data
        synthesize(tiny_cfg(), root, [HAND], show_progress=False,
                   physics_config=PhysicsTestConfig(workers=1, settle_steps=30, settle_min_steps=10, push_steps=11))
    # same seed, same candidates (optimiser only; the physics test is not re-run here)
    from g2g.data.synth import initial_grasps, optimise, pair_seed
    from g2g.hands import load_hand
    from g2g.objects import load_object_set

    hand, obj = load_hand(HAND), load_object_set("procedural").get(OBJECTS[0])
    cfg = tiny_cfg()
    gen = torch.Generator().manual_seed(pair_seed(cfg.seed, HAND, OBJECTS[0], 0))
    g0 = initial_grasps(hand, obj, cfg.candidates, cfg, gen)
    from g2g.data.energy import make_context

    ctx = make_context(hand, obj, cfg, torch.device("cpu"), seed=pair_seed(cfg.seed, HAND, OBJECTS[0], 0))
    res = optimise(hand, obj, g0, cfg, gen, ctx=ctx)
    np.testing.assert_allclose(res.g.numpy(), before, atol=1e-5)


def test_minibatches_share_the_object_and_have_shapes(root):
    from g2g.data.loader import GraspDataset

    cfg = LoaderConfig(batch_size=6, successful_only=False, object_points=256, costs=["pose", "contact"],
                       observation=ObservationConfig(hand_points=128, object_points=256))
    ds = GraspDataset(root, HAND, HAND, split=None, cfg=cfg)
    assert len(ds) == 2
    batches = list(ds)
    assert sorted(b.object_id for b in batches) == sorted(OBJECTS)
    b = batches[0]
    for hb in (b.source, b.target):
        assert hb.g.shape == (6, 25) and hb.index.shape == (6,)
        assert hb.observation.hand_points.shape == (6, 128, 3)
        assert hb.observation.object_points.shape == (6, 256, 3)
        assert hb.observation.anchors.shape == (6, 5, 3)
        assert set(hb.descriptors) == {"pose", "contact"}
        rs = load_grasps(grasp_path(root, HAND, b.object_id))
        np.testing.assert_allclose(hb.g.numpy(), rs.g[hb.index.numpy()])  # both from the batch's object
        for d in hb.descriptors.values():
            assert all(v.shape[0] == 6 for v in d.values())
    assert b.object_points.shape == (256, 3)


def test_cached_descriptors_equal_fresh_ones(root):
    from g2g.data.loader import DescriptorCache, GraspDataset, default_costs

    cfg = LoaderConfig(batch_size=4, successful_only=False, costs=["pose", "contact", "gwh", "jacobian"])
    ds = GraspDataset(root, HAND, HAND, split=None, cfg=cfg)
    oid = ds.object_ids[0]
    first = ds.descriptors(HAND, oid)
    files = sorted((root / "cache" / HAND).glob(f"{oid}-*.pt"))
    assert len(files) == 4
    again = GraspDataset(root, HAND, HAND, split=None, cfg=cfg).descriptors(HAND, oid)  # from disk
    costs = default_costs(cfg.costs)
    rows = ds.usable[(HAND, oid)]
    for label, cost in costs.items():
        # `first` was computed fresh (and written); `again` read back from the cache file
        assert set(again[label]) == set(first[label])
        for k in first[label]:
            torch.testing.assert_close(again[label][k], first[label][k])
    fresh = DescriptorCache.compute(ds.hands[HAND], ds.objects_set.get(oid), ds.records[(HAND, oid)], costs["pose"], rows)
    for k in fresh:
        torch.testing.assert_close(again["pose"][k], fresh[k])


def test_loader_errors_name_the_problem(root, tmp_path):
    from g2g.data.loader import GraspDataset

    with pytest.raises(DatasetError, match="shadow"):
        GraspDataset(root, HAND, "shadow", split=None)
    with pytest.raises(DatasetError, match="manifest"):
        GraspDataset(tmp_path, HAND, HAND)


def test_show_command(root, capsys):
    from g2g.data.cli import data_show_command

    assert data_show_command(root) == 0
    assert HAND in capsys.readouterr().out
    assert data_show_command(grasp_path(root, HAND, OBJECTS[0])) == 0
    assert data_show_command(root / "nope.npz") == 2
