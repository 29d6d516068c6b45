"""The experiment's [objects], [physics] and [data] reach synthesis and the loader (one source of truth)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import trimesh

from g2g.config import load_config
from g2g.experiment import ExperimentConfig
from g2g.physics.record import PhysicsRecord

CONF = Path(__file__).resolve().parents[1] / "conf"


def fake_physics(hand, obj, g):
    """Every grasp passes (stands in for SAPIEN: these tests are about what reaches synthesis)."""
    return [PhysicsRecord(success=True, reason="ok", penetration=0.0, index=i) for i in range(len(g))]


def tiny(**kw) -> list[str]:
    base = {"data.candidates": 2, "data.iterations": 1, "data.rounds": 1, "data.num_valid": 1,
            "data.object_points": 32, "data.hand_points": 32, "data.sdf_grid": 16, "data.jobs": 1}
    base.update(kw)
    return [f"{k}={v}" for k, v in base.items()]


def test_tiny_preset_object_count_reaches_synthesis(tmp_path):
    from g2g.data.synth import synthesize

    cfg = load_config(ExperimentConfig, CONF / "tiny.toml", tiny())
    assert cfg.objects.count == 24
    summary = synthesize(cfg.data, tmp_path, ["allegro"], show_progress=False, physics=fake_physics,
                         objects=cfg.objects, physics_config=cfg.physics)
    assert summary["pairs"] == 24 and len(summary["made"]) == 24


def test_data_root_and_hands_are_config_keys():
    cfg = load_config(ExperimentConfig, None, ["data.root=somewhere", "data.hands=['allegro']"])
    assert cfg.data.root == "somewhere" and cfg.data.hands == ["allegro"]
    assert ExperimentConfig().data.hands == ["human", "allegro", "shadow"]
    assert ExperimentConfig().data.root == "data/g2g-default"


def _write_meshes(folder: Path) -> None:
    folder.mkdir()
    trimesh.creation.box(extents=(0.06, 0.04, 0.08)).export(folder / "crate.obj")
    trimesh.creation.icosphere(subdivisions=2, radius=0.04).export(folder / "ball.stl")


def test_mesh_dir_from_a_config_file_alone_synthesises_and_reloads(tmp_path):
    from g2g.data.loader import GraspDataset
    from g2g.data.config import LoaderConfig
    from g2g.data.storage import read_manifest
    from g2g.data.synth import synthesize

    _write_meshes(tmp_path / "meshes")
    conf = tmp_path / "mine.toml"
    conf.write_text(f'[objects]\nname = "mesh_dir"\npath = "{tmp_path / "meshes"}"\ntarget_size = 0.09\n\n'
                    f'[data]\nroot = "{tmp_path / "root"}"\nhands = ["allegro"]\n')
    cfg = load_config(ExperimentConfig, conf, tiny())
    summary = synthesize(cfg.data, show_progress=False, physics=fake_physics, objects=cfg.objects,
                         physics_config=cfg.physics)
    assert sorted(m["object"] for m in summary["made"]) == ["ball", "crate"]
    root = tmp_path / "root"
    m = read_manifest(root)
    assert m["objects"]["name"] == "mesh_dir" and m["objects"]["path"] == str(tmp_path / "meshes")
    assert math.isclose(m["objects"]["target_size"], 0.09)
    assert "[objects]" in (root / "synth.toml").read_text()
    ds = GraspDataset(root, "allegro", "allegro", split=None,
                      cfg=LoaderConfig(descriptors=False, batch_size=2, object_points=64))
    assert type(ds.objects_set).__name__ == "MeshDirObjectSet"
    assert sorted(ds.objects_set.ids()) == ["ball", "crate"]
    assert math.isclose(float(np.max(ds.objects_set.get("crate").mesh.extents)), 0.09, rel_tol=1e-3)


def test_a_typo_in_the_object_set_writes_nothing(tmp_path):
    from g2g.data.synth import synthesize
    from g2g.objects import ObjectSetError
    from g2g.objects.mesh_dir import MeshDirConfig

    root = tmp_path / "root"
    cfg = load_config(ExperimentConfig, None, tiny())
    with pytest.raises(ObjectSetError):
        synthesize(cfg.data, root, ["allegro"], show_progress=False, physics=fake_physics,
                   objects=MeshDirConfig(name="mesh_dir", path=str(tmp_path / "nope")))
    assert not (root / "synth.toml").exists()


def test_progress_is_reported_per_optimiser_chunk_and_physics_batch():
    from g2g.data.config import SynthConfig
    from g2g.data.synth import synthesize_pair
    from g2g.hands import load_hand
    from g2g.objects import load_object_set

    cfg = SynthConfig(candidates=2, iterations=10, rounds=1, num_valid=1, object_points=32, hand_points=32, sdf_grid=16)
    msgs: list[str] = []
    rs = synthesize_pair(load_hand("allegro"), load_object_set("procedural").get("box_000"), cfg,
                         physics=fake_physics, progress=msgs.append)
    assert [m for m in msgs if "optimising" in m][-1] == "round 0: optimising 10/10"
    assert len([m for m in msgs if "optimising" in m]) == 10
    assert "round 0: physics 2/2" in msgs
    assert rs.records["index"].tolist() == [0, 1]


@pytest.mark.parametrize("threads, want", [(0, 1), (2, 2)])
def test_jobs_1_runs_on_the_cpus_this_process_may_use(threads, want, monkeypatch, tmp_path):
    """Issue 9: jobs = 1 with torch's host-wide default thread count ran the optimiser 3-6x slower on a loaded
    machine; it takes data.threads, else the CPUs of this process's affinity mask (here pretended to be 1)."""
    import torch

    import g2g.data.synth as synth

    seen = []

    def physics(hand, obj, g):
        seen.append(torch.get_num_threads())
        return fake_physics(hand, obj, g)

    monkeypatch.setattr(synth, "_cpu_count", lambda: 1)
    cfg = load_config(ExperimentConfig, None, tiny(**{"data.objects": "['box_000']", "data.threads": threads}))
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(3)  # what torch's host-wide default might say
        synth.synthesize(cfg.data, tmp_path, ["allegro"], show_progress=False,
                         physics=physics, objects=cfg.objects)
    finally:
        torch.set_num_threads(before)
    assert seen and set(seen) == {want}


@pytest.mark.parametrize("batched", [False, True])
def test_a_batched_engine_judges_a_round_in_one_call_even_with_a_progress_bar(batched, monkeypatch):
    """With progress shown the judge is called per PHYSICS_CHUNK grasps (the bar moves); a batched engine (MuJoCo
    Warp: a model build and a graph capture per call) gets the whole round at once. Same records either way."""
    import g2g.data.synth as synth
    import g2g.physics.judging as judging
    from g2g.data.config import SynthConfig
    from g2g.hands import load_hand
    from g2g.objects import load_object_set
    from g2g.physics.config import PhysicsTestConfig

    calls: list[int] = []

    def counting_judge(hand, obj, g, cfg, workers=None):
        calls.append(len(g))
        return fake_physics(hand, obj, g)

    monkeypatch.setattr(judging, "judge", counting_judge)
    monkeypatch.setattr(synth, "PHYSICS_CHUNK", 2)
    monkeypatch.setattr(synth, "judges_in_one_batch", lambda cfg: batched)
    cfg = SynthConfig(candidates=5, iterations=2, rounds=1, num_valid=1, object_points=32, hand_points=32, sdf_grid=16)
    rs = synth.synthesize_pair(load_hand("allegro"), load_object_set("procedural").get("box_000"), cfg,
                               physics_config=PhysicsTestConfig(), progress=lambda m: None)
    assert calls == ([5] if batched else [2, 2, 1])
    assert rs.records["index"].tolist() == [0, 1, 2, 3, 4]


def test_only_mujoco_warp_says_it_judges_in_one_batch():
    from g2g.physics.config import PhysicsTestConfig
    from g2g.physics.judging import judges_in_one_batch

    assert [judges_in_one_batch(PhysicsTestConfig(engine=e)) for e in ("sapien", "mujoco", "mujoco_warp")] == [
        False, False, True]
