"""The MuJoCo cross-check judge gives the constructed cases the same verdicts as SAPIEN."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("mujoco")

from g2g.physics import PhysicsTestConfig, run_physics_test  # noqa: E402
from g2g.physics.mujoco_engine import run_mujoco_test  # noqa: E402
from test_physics import POWER, R, Cylinder, TinyHand, grasp  # noqa: E402


def test_mujoco_agrees_on_constructed_cases(tmp_path):
    hand, obj = TinyHand(tmp_path), Cylinder(tmp_path)
    g = np.stack([
        grasp(POWER),  # pass, strict pass
        grasp(POWER, t=(0.11, 0.0, -R)),  # far: fail
        grasp(POWER, t=(0.0, 0.0, -R + 0.01)),  # palm 10 mm inside: pass, strict fail
    ])
    cfg = PhysicsTestConfig(workers=1)
    mj = run_mujoco_test(hand, obj, g, cfg)
    sp = run_physics_test(hand, obj, g, cfg)
    assert [r.success for r in mj] == [True, False, True] == [r.success for r in sp]
    assert [r.strict_reason for r in mj] == ["ok", "failed", "penetration"] == [r.strict_reason for r in sp]
    assert mj[1].reason == "no_contact" and max(mj[0].displacement) < cfg.threshold
    assert [r.to_dict() for r in mj] == [r.to_dict() for r in run_mujoco_test(hand, obj, g, cfg)]  # deterministic


def test_mujoco_ensemble(tmp_path):
    hand, obj = TinyHand(tmp_path), Cylinder(tmp_path)
    g = np.stack([grasp(POWER), grasp(POWER, t=(0.11, 0.0, -R))])
    one = run_mujoco_test(hand, obj, g, PhysicsTestConfig(workers=1))
    three = run_mujoco_test(hand, obj, g, PhysicsTestConfig(workers=1, ensemble=3))
    assert [r.runs for r in one] == ["S", "F"] and [r.runs for r in three] == ["SSS", "FFF"]
    assert [r.success for r in three] == [True, False]
    assert three[0].displacement == one[0].displacement  # a unanimous ensemble reports run 0
