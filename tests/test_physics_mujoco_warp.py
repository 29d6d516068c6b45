"""The MuJoCo Warp judge on Warp's CPU device against CPU MuJoCo (skips without mujoco_warp).

The first run compiles MuJoCo Warp's kernels for the CPU (about 100 s on 2 cores; Warp caches them under
~/.cache/warp, later runs take about 10 s each).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

pytest.importorskip("mujoco")

from g2g.physics.mujoco_warp_engine import MujocoWarpConfig, available, run_mujoco_warp_test  # noqa: E402

pytestmark = [pytest.mark.slow, pytest.mark.skipif(bool(available()), reason=available() or "")]

from g2g.physics.mujoco_batch import BufferOverflow  # noqa: E402
from g2g.physics.mujoco_engine import run_mujoco_test  # noqa: E402
from test_physics import Cylinder, TinyHand  # noqa: E402
from test_physics_hand_frame import CFG, GRASPS  # noqa: E402

ENGINE = MujocoWarpConfig(worlds=4, device="cpu")


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    d = tmp_path_factory.mktemp("mujoco_warp")
    return TinyHand(d), Cylinder(d)


def test_mujoco_warp_gives_cpu_mujocos_verdicts(setup):
    hand, obj = setup
    g = GRASPS[:4]  # pass, pass, no contact, pass with 10 mm penetration
    cpu = run_mujoco_test(hand, obj, g, CFG)
    gpu = run_mujoco_warp_test(hand, obj, g, CFG, ENGINE)
    assert [(r.reason, r.success, r.strict_success) for r in gpu] == [(r.reason, r.success, r.strict_success) for r in cpu]
    for a, b in zip(cpu, gpu):  # float32 and other kernels: the same physics, not the same numbers
        da, db = np.array(a.displacement), np.array(b.displacement)
        assert np.array_equal(np.isnan(da), np.isnan(db))
        assert np.nanmax(np.abs(da - db), initial=0.0) < 0.1 * CFG.threshold
        assert abs(a.settle_displacement - b.settle_displacement) < 1e-3
        assert (a.num_contacts > 0) == (b.num_contacts > 0)


def test_mujoco_warp_overflow_is_an_error_or_a_rerun(setup):
    hand, obj = setup
    g = GRASPS[:1]  # the power grasp: 18 contacts
    tiny = dataclasses.replace(ENGINE, contacts_per_pair=1, parts_per_geom=1, grow_on_overflow=0)  # 5 per world
    with pytest.raises(BufferOverflow, match="contacts"):
        run_mujoco_warp_test(hand, obj, g, CFG, tiny)
    grown = run_mujoco_warp_test(hand, obj, g, CFG, dataclasses.replace(tiny, grow_on_overflow=3))  # 5 -> 40
    assert grown[0].reason == run_mujoco_test(hand, obj, g, CFG)[0].reason == "ok"


def test_a_refilled_world_forgets_its_last_occupants_blow_up(setup):
    """Push trials refill the worlds whose trials ended. MuJoCo Warp flags a world's bad acceleration (BADQACC)
    and never clears it, so a trial placed in the world of a run that had blown up was judged "unstable_nan"
    however it went (2026-12-25: 38 of 149 human grasps of lshape_001, CPU MuJoCo 26.8 % success, Warp 1.3 %)."""
    from mujoco_warp import OverflowType

    from g2g.physics.mujoco_batch import build_scene
    from g2g.physics.mujoco_warp_engine import WarpWorlds, buffer_sizes
    from g2g.physics.runner import object_spec, prepare

    hand, obj = setup
    prep = prepare(hand, obj, GRASPS[:2], CFG)
    scene = build_scene(hand, object_spec(obj, CFG), CFG)
    qpos, ctrl = scene.initial_state(prep.root7, prep.q_init, prep.q_target)
    worlds = WarpWorlds(scene, 2, CFG, ENGINE, *buffer_sizes(scene, ENGINE))
    worlds.reset(np.arange(2), qpos, ctrl)
    snap = worlds.snapshot()
    ov = worlds.d.overflow.numpy()
    ov[1] |= int(OverflowType.BADQACC)  # world 1's run blew up
    worlds.d.overflow.assign(ov)
    assert np.isnan(worlds.object_pose()[1]).all()
    worlds.restore(np.array([1]), snap, np.array([0]))  # world 1 takes a push trial of run 0
    pose = worlds.object_pose()
    assert np.isfinite(pose).all() and np.allclose(pose[1], pose[0])


@pytest.mark.parametrize("determinism", ["all", "none"])
def test_each_determinism_sets_mujoco_warps_mask_and_keeps_the_verdicts(setup, determinism):
    """MujocoWarpConfig.determinism reaches MuJoCo Warp's opt.deterministic, and the verdicts do not depend on it
    (the default, "contacts", is the first test's)."""
    import mujoco_warp as mjw

    from g2g.physics.mujoco_batch import build_scene
    from g2g.physics.mujoco_warp_engine import WarpWorlds, buffer_sizes
    from g2g.physics.runner import object_spec

    hand, obj = setup
    ecfg = dataclasses.replace(ENGINE, determinism=determinism)
    scene = build_scene(hand, object_spec(obj, CFG), CFG)
    worlds = WarpWorlds(scene, 2, CFG, ecfg, *buffer_sizes(scene, ecfg))
    want = {"all": mjw.DeterminismType.ALL, "none": mjw.DeterminismType.NONE}[determinism]
    assert worlds.m.opt.deterministic == int(want)
    assert int(WarpWorlds(scene, 2, CFG, ENGINE, *buffer_sizes(scene, ENGINE)).m.opt.deterministic) == int(
        mjw.DeterminismType.CONTACTS)
    g = GRASPS[:4]
    cpu = run_mujoco_test(hand, obj, g, CFG)
    gpu = run_mujoco_warp_test(hand, obj, g, CFG, ecfg)
    assert [(r.reason, r.success, r.strict_success) for r in gpu] == [(r.reason, r.success, r.strict_success) for r in cpu]
