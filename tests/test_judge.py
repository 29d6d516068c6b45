"""The one judge interface (g2g.physics.judging): engines, callers, engine tables, no silent defaults."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from g2g import registry
from g2g.config import ConfigError, from_dict, load_config, to_dict
from g2g.physics.config import PhysicsTestConfig, SapienEngineConfig
from g2g.physics.record import PhysicsRecord

ROOT = Path(__file__).resolve().parents[1]

#: Modules allowed to call an engine's own entry points (the engines, the runner itself, benchmarks of one engine).
ENGINE_SIDE = {"g2g/physics/runner.py", "g2g/physics/mujoco_engine.py", "g2g/physics/mujoco_warp_engine.py",
               "g2g/physics/mujoco_batch.py", "g2g/physics/hand_frame.py", "g2g/bench/physics.py"}


def test_every_caller_goes_through_judge() -> None:
    """No module outside the engines calls run_physics_test(s) or run_mujoco_test: they all use judge()."""
    offenders = []
    for path in sorted((ROOT / "g2g").rglob("*.py")):
        rel = path.relative_to(ROOT).as_posix()
        if rel in ENGINE_SIDE or rel.startswith("g2g/physics/engines/"):
            continue
        text = path.read_text()
        for m in re.finditer(r"\b(run_physics_tests?|run_mujoco_test|run_mujoco_warp_test)\s*\(", text):
            line = text[:m.start()].count("\n") + 1
            if not text.splitlines()[line - 1].lstrip().startswith(("def ", "#", '"')):
                offenders.append(f"{rel}:{line}")
    assert not offenders, f"physics called around the judge interface: {offenders}"


class _CountingEngine:
    """A registered engine that passes every grasp and remembers what it was asked (a seam test double)."""

    calls: list[tuple[str, int]] = []

    def judge(self, hand, jobs, cfg, workers=None):
        out = []
        for obj, grasps in jobs:
            _CountingEngine.calls.append((str(getattr(obj, "id", "")), len(grasps)))
            out.append([PhysicsRecord(success=True, reason="ok", index=i, object_id=str(obj.id), hand=hand.name)
                        for i in range(len(grasps))])
        return out


@pytest.fixture()
def counting_engine():
    registry.add("physics_engine", "counting", _CountingEngine, None, "test double")
    _CountingEngine.calls = []
    yield _CountingEngine
    registry._entries["physics_engine"].pop("counting", None)


def test_engine_is_picked_by_config_and_named_in_records(counting_engine, tmp_path: Path) -> None:
    from g2g.hands import load_hand
    from g2g.objects import load_object_set
    from g2g.physics import judge
    from g2g.physics.cli import physics_test_command

    hand = load_hand("allegro")
    obj = load_object_set("procedural").get("box_000")
    g = np.zeros((3, hand.param_dim), np.float32)
    cfg = PhysicsTestConfig(engine="counting")
    recs = judge(hand, obj, g, cfg)
    assert [r.engine for r in recs] == ["counting"] * 3 and counting_engine.calls == [(obj.id, 3)]
    # a caller: `g2g physics test` judges a grasps file with the engine its config names
    f = tmp_path / "g.npz"
    np.savez(f, g=g, object_id=np.array(obj.id))
    code = physics_test_command("allegro", "procedural", f, cfg, False, tmp_path / "r.jsonl")
    assert code == 0 and counting_engine.calls[-1] == (obj.id, 3)
    assert all('"engine": "counting"' in line for line in (tmp_path / "r.jsonl").read_text().splitlines())


def test_synthesis_judges_with_the_engine_of_its_config(counting_engine) -> None:
    from g2g.data.config import SynthConfig
    from g2g.data.synth import synthesize_pair
    from g2g.hands import load_hand
    from g2g.objects import load_object_set

    cfg = SynthConfig(candidates=4, iterations=2, rounds=1, num_valid=1, hand_points=64, object_points=32,
                      sdf_grid=0, jobs=1, device="cpu")
    rs = synthesize_pair(load_hand("allegro"), load_object_set("procedural").get("sphere_000"), cfg,
                         physics_config=PhysicsTestConfig(engine="counting"))
    assert counting_engine.calls == [("sphere_000", 4)] and len(rs) == 4


def test_no_silent_defaults() -> None:
    from g2g.data.config import SynthConfig
    from g2g.data.synth import synthesize_pair
    from g2g.hands import load_hand
    from g2g.objects import load_object_set
    from g2g.physics import judge, run_physics_test
    from g2g.data.rejudge import rejudge_dataset

    hand, obj = load_hand("allegro"), load_object_set("procedural").get("box_000")
    g = np.zeros((1, hand.param_dim), np.float32)
    with pytest.raises(TypeError, match="no silent default"):
        judge(hand, obj, g, None)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="no silent default"):
        run_physics_test(hand, obj, g, None)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="no silent default"):
        synthesize_pair(hand, obj, SynthConfig())
    with pytest.raises(TypeError, match="no silent default"):
        rejudge_dataset(Path("nowhere"))


def test_engine_tables_and_their_errors(tmp_path: Path) -> None:
    # files written before the engine tables (flat PhysX keys in [physics]) still load, into [physics.sapien]
    old = from_dict(PhysicsTestConfig, {"max_depenetration_velocity": 1000.0, "velocity_iterations": 0, "threshold": 0.03})
    assert old.sapien == SapienEngineConfig(max_depenetration_velocity=1000.0, velocity_iterations=0) and old.threshold == 0.03
    assert from_dict(PhysicsTestConfig, to_dict(old)) == old  # saved nested, loaded back equal
    both = from_dict(PhysicsTestConfig, {"velocity_iterations": 0, "sapien": {"velocity_iterations": 1}})
    assert both.sapien.velocity_iterations == 0  # the old key (a --set line, an old file) wins over the table
    with pytest.raises(ConfigError, match=r"did you mean 'mujoco'\?.*known: .*sapien"):
        from_dict(PhysicsTestConfig, {"engine": "mujco"}, "x.toml", "physics")
    with pytest.raises(ConfigError, match=r"unknown key 'imp_ratio' in x.toml \[physics.mujoco\]; did you mean 'impratio'"):
        from_dict(PhysicsTestConfig, {"mujoco": {"imp_ratio": 3}}, "x.toml", "physics")
    with pytest.raises(ConfigError, match="solimp"):
        from_dict(PhysicsTestConfig, {"mujoco": {"solimp": [0.95, 0.9, 0.001]}}, "x.toml", "physics")


def test_legacy_judge_preset_equals_the_set_lines() -> None:
    from g2g.experiment import ExperimentConfig

    preset = load_config(ExperimentConfig, ROOT / "conf" / "judge_legacy.toml")
    sets = load_config(ExperimentConfig, None, ["physics.max_depenetration_velocity=1000",
                                                "physics.velocity_iterations=0"])
    assert preset.physics == sets.physics
    assert preset.physics.sapien.max_depenetration_velocity == 1000.0 and preset.physics.sapien.velocity_iterations == 0
    # the CPU-scale tables' preset: the whole config equals cpu.toml with the two lines (so the same stage ids)
    cpu_legacy = load_config(ExperimentConfig, ROOT / "conf" / "cpu_judge_legacy.toml")
    assert cpu_legacy == load_config(ExperimentConfig, ROOT / "conf" / "cpu.toml", ["physics.max_depenetration_velocity=1000",
                                                                                  "physics.velocity_iterations=0"])
    assert cpu_legacy != load_config(ExperimentConfig, ROOT / "conf" / "cpu.toml")


def test_mujoco_through_judge_equals_the_engine(tmp_path: Path) -> None:
    pytest.importorskip("mujoco")
    from g2g.hands import load_hand
    from g2g.objects import load_object_set
    from g2g.physics import judge
    from g2g.physics.mujoco_engine import run_mujoco_test

    hand, obj = load_hand("allegro"), load_object_set("procedural").get("box_000")
    g = hand.canonical_g()[None].numpy().astype(np.float32)
    g[:, 2] = -0.3  # far away: fails fast, no contact
    cfg = PhysicsTestConfig(engine="mujoco", workers=1, settle_steps=5, settle_min_steps=5, push_steps=10)
    via = judge(hand, obj, g, cfg)
    direct = run_mujoco_test(hand, obj, g, cfg)
    assert [r.engine for r in via] == ["mujoco"]
    assert [{**r.to_dict(), "engine": ""} for r in via] == [r.to_dict() for r in direct]
