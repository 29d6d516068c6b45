"""Cache relevance declared on each field (g2g.relevance) drives every digest: dataset, synth file, stage."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from g2g.config import to_dict
from g2g.relevance import content_tree, field_paths, relevant, stage_tree, undeclared

ROOT = Path(__file__).resolve().parents[1]
RECORD = ROOT / "tests" / "config_fields.txt"


def _record() -> set[str]:
    return {line.strip() for line in RECORD.read_text().splitlines() if line.strip() and not line.startswith("#")}


def test_every_new_field_declares_how_it_hashes() -> None:
    """A field added to the config tree after the record must say how it hashes (else it would silently
    enter every stage hash and orphan every stored stage, as data.require_unanimous and train.*.compile did)."""
    from g2g.experiment import ExperimentConfig

    missing = undeclared(ExperimentConfig, _record())
    assert not missing, (
        f"config fields without a relevance declaration: {missing}; declare each with g2g.relevance.relevant(...) "
        "(speed=True, scope=True, neutral=VALUE or irrelevant_when={...}; a result field that existed before "
        "stage stores: relevant(default) says so explicitly)")
    stale = sorted(_record() - set(field_paths(ExperimentConfig)))
    assert not stale, f"tests/config_fields.txt lists fields that no longer exist: {stale}"


@dataclasses.dataclass
class _Inner:
    old: int = 0
    new: int = 0
    told: int = relevant(0, speed=True)


@dataclasses.dataclass
class _Outer:
    inner: _Inner = dataclasses.field(default_factory=_Inner)


def test_undeclared_detects_a_new_field() -> None:
    assert undeclared(_Outer, {"inner", "inner.old"}) == ["inner.new"]


def test_unknown_spec_path_fails_at_once() -> None:
    from g2g.experiments.stages import SPECS, StageSpec, check_specs

    check_specs()  # the real table is clean
    with pytest.raises(ValueError, match=r"stage spec 'vae'.*physics.*no field 'wokers'"):
        check_specs({"vae": StageSpec(("vae", "physics.wokers"))})
    with pytest.raises(ValueError, match="no field 'bridg'"):
        check_specs({"fit": StageSpec(("bridg",))})
    assert "data" in SPECS


def _pose_row():
    from g2g.experiments.sweep import parse_sweep, resolve_run

    sweep = parse_sweep(ROOT / "sweeps" / "table1.toml", base_preset=ROOT / "conf" / "cpu.toml")
    run = next(r for r in sweep.runs if r.name == "ours-pose.HA")
    return lambda: resolve_run(run, sweep.path)


def _ids(cfg) -> dict[str, str]:
    from g2g.experiments.stages import run_graph

    return {n.label: n.id for n in run_graph(cfg)}


def test_speed_fields_change_no_stage() -> None:
    """The lists disagreed: physics.batch_size was out of the dataset digest but in the data stage hash, and
    data.jobs was out of the data stage but in every VAE stage. Declared once, neither changes a stage."""
    make = _pose_row()
    base = _ids(make())
    for path, value in [("physics.batch_size", 4), ("physics.workers", 3), ("data.jobs", 2), ("data.threads", 1),
                        ("data.device", "cpu"), ("eval.physics_workers", 2)]:
        cfg = make()
        section, key = path.split(".")
        setattr(getattr(cfg, section), key, value)
        assert _ids(cfg) == base, path
    # a result field does change the stages that read it
    cfg = make()
    cfg.physics.threshold = 0.03
    changed = {k for k, v in _ids(cfg).items() if v != base[k]}
    assert {"data_source", "data_target", "eval", "oracle"} <= changed and "object_encoder" not in changed


def test_dataset_and_synth_digests_follow_the_declarations() -> None:
    from g2g.data.config import SynthConfig
    from g2g.data.synth import dataset_digest
    from g2g.objects.procedural import ProceduralConfig
    from g2g.physics.config import PhysicsTestConfig

    base = SynthConfig()
    objs = ProceduralConfig(name="procedural")
    d0, s0 = dataset_digest(base, objs, PhysicsTestConfig()), base.digest()
    for change in ({"jobs": 3}, {"threads": 2}, {"device": "cpu"}, {"root": "elsewhere"}, {"hands": ["human"]},
                   {"objects": ["box_000"]}, {"require_unanimous": False}):
        cfg = dataclasses.replace(base, **change)
        assert dataset_digest(cfg, objs, PhysicsTestConfig()) == d0 and cfg.digest() == s0, change
    for change in ({"num_valid": 65}, {"require_strict": True}, {"require_unanimous": True}):
        cfg = dataclasses.replace(base, **change)
        assert dataset_digest(cfg, objs, PhysicsTestConfig()) != d0 and cfg.digest() != s0, change
    assert dataset_digest(base, objs, PhysicsTestConfig(batch_size=2, workers=1)) == d0
    assert dataset_digest(base, objs, PhysicsTestConfig(ensemble_jitter=0.003)) == d0  # ensemble = 1: irrelevant
    assert dataset_digest(base, objs, PhysicsTestConfig(ensemble=3, ensemble_jitter=0.003)) != \
        dataset_digest(base, objs, PhysicsTestConfig(ensemble=3))


def test_trees_by_hand_computation() -> None:
    """content_tree / stage_tree against the declarations written out by hand."""
    from g2g.physics.config import PhysicsTestConfig

    tree = to_dict(PhysicsTestConfig())
    content = content_tree(PhysicsTestConfig, tree)
    stage = stage_tree(PhysicsTestConfig, tree)
    flat = {**{k: v for k, v in tree.items() if k not in {"sapien", "mujoco", "mujoco_warp", "engine"}}, **tree["sapien"]}
    expected_content = {k: v for k, v in flat.items() if k not in {"batch_size", "workers", "ensemble", "ensemble_jitter"}}
    assert content == expected_content  # the engine tables: SAPIEN's flattened (its keys were [physics] keys), MuJoCo's out
    mj = content_tree(PhysicsTestConfig, {**tree, "engine": "mujoco"})
    assert mj["engine"] == "mujoco" and mj["mujoco"] == tree["mujoco"]
    assert stage == {**expected_content, "batch_size": 16, "workers": 0}  # legacy speed fields at their defaults
    tree["workers"] = 7
    assert stage_tree(PhysicsTestConfig, tree)["workers"] == 0
