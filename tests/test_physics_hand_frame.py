"""Hand-frame scenes and the batched protocol (CPU MuJoCo) against the per-grasp MuJoCo judge."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

pytest.importorskip("mujoco")

from g2g.physics import PhysicsTestConfig  # noqa: E402
from g2g.physics.hand_frame import object_start, push_directions, relative_angle  # noqa: E402
from g2g.physics.mujoco_batch import BufferOverflow, CpuWorlds, judge_batched  # noqa: E402
from g2g.physics.mujoco_engine import run_mujoco_test  # noqa: E402
from test_physics import POWER, R, Cylinder, TinyHand, grasp  # noqa: E402

CFG = PhysicsTestConfig(workers=1)


def _turned(q, t, angle: float) -> np.ndarray:
    """grasp(q, t) turned by ``angle`` about the cylinder's axis (x): the same grasp of the same cylinder,
    with a root rotation that the hand frame must undo."""
    c, s = math.cos(angle), math.sin(angle)
    Rx = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    return grasp(q, t=tuple(Rx @ np.asarray(t, float)), rot=list(np.concatenate([Rx[:, 0], Rx[:, 1]])))


GRASPS = np.stack([
    _turned(POWER, (0.0, 0.0, -R), 0.7),  # power grasp: pass
    _turned(POWER, (0.0, 0.0, -R), -2.1),
    _turned(POWER, (0.11, 0.0, -R), 0.5),  # far along the axis: no contact
    _turned(POWER, (0.0, 0.0, -R + 0.01), 1.0),  # palm 10 mm inside: pass, strict fail
    _turned([0.8, 0.8, 0.8, 0.8], (0.0, 0.0, -R - 0.005), 0.3),  # half-open, 5 mm off: no contact
    _turned([1.57, 1.57, 0.0, 0.0], (0.0, 0.0, -R), 0.3),  # one finger wrapped
    _turned([1.57, 0.0, 1.57, 0.0], (0.0, 0.0, -R), 0.3),  # both fingers' first links only
])
STRONG = dataclasses.replace(CFG, push_accel=300.0)  # pushes that the one- and half-finger grasps lose


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    d = tmp_path_factory.mktemp("hand_frame")
    return TinyHand(d), Cylinder(d)


def _cpu(cfg):
    return lambda scene, n: CpuWorlds(scene, n, cfg)


def _homogeneous(root7: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(np.r_[root7[4:7], root7[3]]).as_matrix()
    T[:3, 3] = root7[:3]
    return T


def test_object_start_is_the_inverse_root_pose_and_pushes_turn_with_it():
    rng = np.random.default_rng(0)
    q = rng.normal(size=(5, 4))
    root7 = np.concatenate([rng.normal(size=(5, 3)), q / np.linalg.norm(q, axis=1, keepdims=True)], 1)
    start, dirs = object_start(root7), push_directions(root7)
    for r, s, d in zip(root7, start, dirs):
        T = _homogeneous(r)
        assert np.allclose(_homogeneous(s), np.linalg.inv(T), atol=1e-12)
        world = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)  # DIRECTIONS
        assert np.allclose(d, world @ T[:3, :3], atol=1e-12)  # rows R^T e
    assert np.allclose(relative_angle(start[:1, 3:], start[:1, 3:]), 0.0)
    half = np.array([[math.cos(0.2), math.sin(0.2), 0.0, 0.0]])  # 0.4 rad about x
    assert relative_angle(np.array([[1.0, 0, 0, 0]]), half)[0] == pytest.approx(0.4)


def _compare(a, b, tol: float) -> None:
    assert [r.reason for r in a] == [r.reason for r in b]
    assert [(r.success, r.strict_success, r.strict_reason, r.runs) for r in a] == \
           [(r.success, r.strict_success, r.strict_reason, r.runs) for r in b]
    for x, y in zip(a, b):
        dx, dy = np.array(x.displacement), np.array(y.displacement)
        assert np.array_equal(np.isnan(dx), np.isnan(dy)), (x.displacement, y.displacement)  # same trials skipped
        assert np.nanmax(np.abs(dx - dy), initial=0.0) <= tol
        assert abs(x.settle_displacement - y.settle_displacement) <= tol
        assert x.num_contacts == y.num_contacts


def test_hand_frame_equals_the_per_grasp_scene(setup):
    """Same verdicts, reasons and skipped trials; displacements within 1e-7 m here (2e-9 m measured; 1.1e-6 m at worst on
    112 stored human/shadow grasps, physics README)."""
    hand, obj = setup
    # the paper's pushes hold the object: rounding stays at 1e-9 m; pushes of 300 m/s^2 make it slide and the
    # two frames' rounding grows through the slip (1.2e-5 m measured)
    for cfg, tol in ((CFG, 1e-7), (STRONG, 1e-4)):
        per_grasp = run_mujoco_test(hand, obj, GRASPS, cfg)
        _compare(per_grasp, judge_batched(hand, obj, GRASPS, cfg, _cpu(cfg), nworld=3), tol=tol)
    # the cases cover the protocol's branches: passes, no contact, a first push lost, a fourth push lost
    assert [r.reason for r in per_grasp] == ["ok", "ok", "no_contact", "ok", "no_contact", "moved_+x", "moved_-y"]
    assert [int(np.isfinite(r.displacement).sum()) for r in per_grasp[5:]] == [1, 4]


def test_batched_protocol_without_early_stop_and_with_an_ensemble(setup):
    hand, obj = setup
    for cfg in (dataclasses.replace(STRONG, early_stop=False), dataclasses.replace(STRONG, ensemble=3)):
        _compare(run_mujoco_test(hand, obj, GRASPS, cfg), judge_batched(hand, obj, GRASPS, cfg, _cpu(cfg), nworld=4),
                 tol=1e-4)


def test_batch_size_does_not_change_a_record(setup):
    """World slots, refills and batch boundaries are bookkeeping: one world or many give identical records."""
    hand, obj = setup
    one = judge_batched(hand, obj, GRASPS, STRONG, _cpu(STRONG), nworld=1)
    many = judge_batched(hand, obj, GRASPS, STRONG, _cpu(STRONG), nworld=16)
    assert [r.to_dict() for r in one] == [r.to_dict() for r in many]


class _Overflowing(CpuWorlds):
    """CPU worlds that report a buffer overflow until they are opened large enough."""

    def __init__(self, scene, n, cfg, size):
        super().__init__(scene, n, cfg)
        self.size = size

    def overflow(self) -> str:
        return "" if self.size >= 4 else f"contacts (nconmax {self.size})"


def test_overflow_reruns_the_batch_with_larger_buffers_or_raises(setup):
    hand, obj = setup
    opened = []

    def opener(size):
        def open_worlds(scene, n):
            opened.append(size)
            return _Overflowing(scene, n, CFG, size)
        return open_worlds

    def grow(err, attempt):
        if attempt > 2:
            raise BufferOverflow(str(err))
        return opener(2 ** (attempt + 1))

    recs = judge_batched(hand, obj, GRASPS[:2], CFG, opener(2), nworld=2, on_overflow=grow)
    assert opened == [2, 4]  # rerun once, with the doubled buffers
    _compare(run_mujoco_test(hand, obj, GRASPS[:2], CFG), recs, tol=1e-7)
    with pytest.raises(BufferOverflow, match="nconmax 1"):  # never a verdict
        judge_batched(hand, obj, GRASPS[:2], CFG, opener(1), nworld=2)


def test_warp_buffers_are_sized_from_the_hand_and_object(setup):
    from g2g.physics.hand_frame import build_scene
    from g2g.physics.mujoco_warp_engine import MujocoWarpConfig, buffer_sizes
    from g2g.physics.runner import object_spec

    hand, obj = setup
    scene = build_scene(hand, object_spec(obj, CFG), CFG)
    assert (scene.hand_geoms, scene.object_parts, scene.njoint_limits) == (5, 1, 4)  # tiny_hand.urdf: 5 boxes, 4 joints
    assert buffer_sizes(scene, MujocoWarpConfig()) == (4 * 5 * 1, 3 * 20 + 4)
    assert buffer_sizes(scene, MujocoWarpConfig(), scale=2) == (40, 128)
    with pytest.raises(ValueError, match="worlds"):
        MujocoWarpConfig(worlds=0)
    with pytest.raises(ValueError, match="determinism"):
        MujocoWarpConfig(determinism="ordered")


def test_warp_determinism_is_one_line_errors_from_toml(tmp_path):
    """physics.mujoco_warp.determinism from a file: a wrong value is one line naming the file, the key and the choices."""
    import subprocess
    import sys

    bad = tmp_path / "bad.toml"
    bad.write_text('[physics]\nengine = "mujoco_warp"\n[physics.mujoco_warp]\ndeterminism = "ordered"\n')
    r = subprocess.run([sys.executable, "-m", "g2g", "config", "--config", str(bad)], capture_output=True, text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "bad.toml" in r.stderr and "physics.mujoco_warp.determinism" in r.stderr and "'contacts'" in r.stderr
    ok = subprocess.run([sys.executable, "-m", "g2g", "config", "--set", "physics.mujoco_warp.determinism=all"],
                        capture_output=True, text=True)
    assert ok.returncode == 0 and 'determinism = "all"' in ok.stdout


@pytest.mark.parametrize("old, new", [("true", "all"), ("false", "none")])
def test_files_from_before_the_rename_load_with_what_deterministic_meant(tmp_path, old, new):
    """Stage configs and data roots written before 2026-12-25 hold [physics.mujoco_warp] deterministic = true (then
    MuJoCo Warp's DeterminismType.ALL); they load as determinism = "all" (false: "none"); a non-bool is one line."""
    from g2g.config import ConfigError, load_config
    from g2g.experiment import ExperimentConfig

    f = tmp_path / "old.toml"
    f.write_text(f"[physics.mujoco_warp]\ndeterministic = {old}\nworlds = 64\n")
    cfg = load_config(ExperimentConfig, f, [])
    assert (cfg.physics.mujoco_warp.determinism, cfg.physics.mujoco_warp.worlds) == (new, 64)
    f.write_text("[physics.mujoco_warp]\ndeterministic = 3\n")
    with pytest.raises(ConfigError, match="'deterministic' in .*old.toml.*expected true or false"):
        load_config(ExperimentConfig, f, [])
