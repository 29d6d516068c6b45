"""bench/bench_warp.py's --set: each KEY=VALUE lands in the one place that owns it."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))

from bench_warp import apply_settings  # noqa: E402

from g2g.physics import PhysicsTestConfig  # noqa: E402
from g2g.physics.config import MujocoWarpConfig  # noqa: E402


def test_settings_route_to_option_engine_scene_and_protocol():
    cfg, ekw, opt = apply_settings(["opt.iterations=10", "determinism=none", "contacts_per_pair=2", "multiccd=0",
                                    "iterations=20", "substeps=4"], PhysicsTestConfig(), {"worlds": 64})
    assert opt == {"iterations": "10"}  # MuJoCo Warp's Option: the GPU only
    assert ekw == {"worlds": 64, "determinism": "none", "contacts_per_pair": 2}
    assert MujocoWarpConfig(**ekw).contacts_per_pair == 2
    assert (cfg.mujoco.multiccd, cfg.mujoco.iterations, cfg.substeps) == (False, 20, 4)  # the scene both engines build
    assert PhysicsTestConfig().mujoco.iterations == 50  # the default is untouched


@pytest.mark.parametrize("item", ["bogus=1", "iterations"])
def test_bad_settings_exit_with_one_line(item):
    with pytest.raises(SystemExit, match="--set"):
        apply_settings([item], PhysicsTestConfig(), {})
