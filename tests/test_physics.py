"""Physics success test: cases that must pass and cases that must fail.

A tiny two-finger hand (URDF written here, boxes only) and a small cylinder (analytic SDF,
convex mesh) stand in for the real hands/objects, so the protocol itself is under test:
  - a power grasp wrapped around the cylinder passes;
  - the same hand 5 cm away fails (no contact);
  - one finger touching fails;
  - NaN grasp -> failed record, no exception; same input -> same result.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

from g2g.geometry import pose_from_g, transform_points
from g2g.physics import PhysicsRecord, PhysicsTestConfig, run_physics_test, success_rate
from g2g.physics.config import SapienEngineConfig

R = 0.03  # cylinder radius = finger base offset
HALF_LEN = 0.03  # cylinder half length (axis x)
T = 0.02  # finger thickness
W = 0.03  # finger width (x)
L1, L2 = 2 * R, 0.9 * R


def _rx(q: torch.Tensor) -> torch.Tensor:
    c, s = torch.cos(q), torch.sin(q)
    o, z = torch.ones_like(q), torch.zeros_like(q)
    return torch.stack([o, z, z, z, c, -s, z, s, c], -1).reshape(q.shape + (3, 3))


def _tf(Rm: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    M = torch.zeros(Rm.shape[:-2] + (4, 4), dtype=Rm.dtype)
    M[..., :3, :3] = Rm
    M[..., :3, 3] = t
    M[..., 3, 3] = 1
    return M


def _box_points(size, center, n_per_axis=5) -> torch.Tensor:
    """Points on the surface of an axis-aligned box."""
    s = np.asarray(size) / 2
    g = np.linspace(-1, 1, n_per_axis)
    pts = []
    for ax in range(3):
        for sign in (-1, 1):
            a, b = [i for i in range(3) if i != ax]
            u, v = np.meshgrid(g, g)
            p = np.zeros((u.size, 3))
            p[:, ax] = sign * s[ax]
            p[:, a] = u.ravel() * s[a]
            p[:, b] = v.ravel() * s[b]
            pts.append(p)
    return torch.as_tensor(np.unique(np.concatenate(pts), axis=0) + np.asarray(center), dtype=torch.float32)


class TinyHand:
    """Palm + two opposed 2-link fingers closing about ±x; palm frame = URDF root frame."""

    name = "tiny"
    joint_names = ["a_j1", "a_j2", "b_j1", "b_j2"]  # not SAPIEN's order (it sorts breadth-first)
    link_names = ["palm", "a1", "a2", "b1", "b2"]
    dtype = torch.float32

    def __init__(self, directory: Path):
        from g2g.hands.collision import read_collision_geometry

        self.dof = 4
        self.param_dim = 13
        self.joint_limits = torch.tensor([[0.0, 2.5]] * 4)
        self.urdf_path = directory / "tiny_hand.urdf"
        self.urdf_path.write_text(self._urdf())
        self.link_geometry = read_collision_geometry(self.urdf_path)  # exact penetration uses these
        self._pts = {
            "palm": _box_points((2 * W, 2 * R + 0.02, 0.02), (0, 0, -0.01)),
            "a1": _box_points((W, L1, T), (0, L1 / 2, -T / 2)),
            "a2": _box_points((W, L2, T), (0, L2 / 2, -T / 2)),
            "b1": _box_points((W, L1, T), (0, -L1 / 2, -T / 2)),
            "b2": _box_points((W, L2, T), (0, -L2 / 2, -T / 2)),
        }

    def _urdf(self) -> str:
        def link(name, size, xyz):
            return (f'<link name="{name}"><inertial><origin xyz="{xyz}"/><mass value="0.05"/>'
                    '<inertia ixx="1e-5" iyy="1e-5" izz="1e-5" ixy="0" ixz="0" iyz="0"/></inertial>'
                    f'<collision><origin xyz="{xyz}"/><geometry><box size="{size}"/></geometry></collision></link>')

        def joint(name, parent, child, xyz, axis):
            return (f'<joint name="{name}" type="revolute"><parent link="{parent}"/><child link="{child}"/>'
                    f'<origin xyz="{xyz}"/><axis xyz="{axis}"/><limit lower="0" upper="2.5" effort="100" velocity="10"/></joint>')

        s = '<?xml version="1.0"?><robot name="tiny">' + link("palm", f"{2 * W} {2 * R + 0.02} 0.02", "0 0 -0.01")
        for side, sgn, ax in (("a", 1, "1 0 0"), ("b", -1, "-1 0 0")):
            s += link(f"{side}1", f"{W} {L1} {T}", f"0 {sgn * L1 / 2} {-T / 2}")
            s += link(f"{side}2", f"{W} {L2} {T}", f"0 {sgn * L2 / 2} {-T / 2}")
            s += joint(f"{side}_j1", "palm", f"{side}1", f"0 {sgn * R} 0", ax)
            s += joint(f"{side}_j2", f"{side}1", f"{side}2", f"0 {sgn * L1} 0", ax)
        return s + "</robot>"

    def root_pose(self, g: torch.Tensor) -> torch.Tensor:
        return pose_from_g(g)

    def link_poses(self, g: torch.Tensor) -> dict[str, torch.Tensor]:
        base = pose_from_g(g)
        q = g[:, 9:]
        z = torch.zeros_like(q[:, 0])
        out = {"palm": base}
        for side, sgn, i in (("a", 1.0, 0), ("b", -1.0, 2)):
            t1 = torch.stack([z, z + sgn * R, z], -1)
            t2 = torch.stack([z, z + sgn * L1, z], -1)
            m1 = base @ _tf(_rx(sgn * q[:, i]), t1)
            out[f"{side}1"] = m1
            out[f"{side}2"] = m1 @ _tf(_rx(sgn * q[:, i + 1]), t2)
        return out

    def link_pose_tensor(self, g: torch.Tensor) -> torch.Tensor:
        poses = self.link_poses(g)
        return torch.stack([poses[k] for k in self.link_names], 1)

    def surface_points(self, g: torch.Tensor) -> torch.Tensor:
        poses = self.link_poses(g)
        return torch.cat([transform_points(poses[k], self._pts[k].to(g.dtype)[None]) for k in self._pts], dim=1)


class Cylinder:
    """Cylinder of radius R, axis x, centred at the origin (COM)."""

    id = "cylinder"

    def __init__(self, directory: Path):
        m = trimesh.creation.cylinder(radius=R, height=2 * HALF_LEN, sections=32)
        m.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, [0, 1, 0]))
        self.mesh = m
        self._file = directory / "cylinder.obj"
        m.export(self._file)

    def convex_part_files(self) -> list[Path]:
        return [self._file]

    def sdf(self, p: torch.Tensor) -> torch.Tensor:
        dr = torch.sqrt(p[..., 1] ** 2 + p[..., 2] ** 2 + 1e-12) - R
        dx = p[..., 0].abs() - HALF_LEN
        inside = torch.clamp(torch.maximum(dr, dx), max=0)
        outside = torch.sqrt(torch.clamp(dr, min=0) ** 2 + torch.clamp(dx, min=0) ** 2 + 1e-12)
        return inside + outside * ((dr > 0) | (dx > 0))


def grasp(q, t=(0.0, 0.0, -R), rot=None) -> np.ndarray:
    """g with the palm frame at t (identity rotation: palm +z toward the cylinder axis)."""
    r6 = [1, 0, 0, 0, 1, 0] if rot is None else rot
    return np.array(list(t) + list(r6) + list(q), dtype=np.float32)


POWER = [math.pi / 2, math.pi / 2, math.pi / 2, math.pi / 2]  # fingers wrapped: sides and top touch


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    d = tmp_path_factory.mktemp("physics")
    return TinyHand(d), Cylinder(d)


CFG = PhysicsTestConfig(workers=1)


def test_power_grasp_passes_and_far_hand_fails(setup):
    hand, obj = setup
    g = np.stack([
        grasp(POWER),  # firm power grasp
        grasp(POWER, t=(2 * HALF_LEN + 0.05, 0.0, -R)),  # same hand shifted along the axis: 5 cm gap
        grasp([0.0, 0.0, 0.0, 0.0], t=(0.0, 0.0, -R - 0.05)),  # open hand far away
    ])
    recs = run_physics_test(hand, obj, g, CFG)
    assert [r.index for r in recs] == [0, 1, 2]
    power, far, open_far = recs
    assert power.success, power
    assert power.reason == "ok"
    assert max(power.displacement) < CFG.threshold
    assert power.num_contacts > 0
    assert power.penetration < 1e-3
    assert not far.success and far.reason == "no_contact", far
    assert not open_far.success
    assert success_rate(recs) == pytest.approx(1 / 3)
    json.dumps([r.to_dict() for r in recs])  # JSON-able (NaN -> null)


def test_single_fingertip_fails(setup):
    hand, obj = setup
    # finger a closed, hand shifted +2 cm in y: only the tip edge of its distal link is on the
    # cylinder (0.2 mm above the surface, within the squeeze distance); palm and finger b clear
    y = 0.02
    tip_y = y + R - L2
    z_surface = math.sqrt(R * R - tip_y * tip_y)
    g = grasp([math.pi / 2, math.pi / 2, 0.0, 0.0], t=(0.0, y, z_surface + 0.0002 - L1))
    (rec,) = run_physics_test(hand, obj, g[None], CFG)
    assert rec.penetration == 0.0
    assert not rec.success, rec
    assert rec.reason.startswith("moved_") or rec.reason == "flung"


def test_nan_grasp_gives_failed_record(setup):
    hand, obj = setup
    g = np.stack([grasp(POWER), grasp(POWER)])
    g[1, 10] = np.nan
    recs = run_physics_test(hand, obj, torch.as_tensor(g), CFG)
    assert recs[0].success
    assert not recs[1].success and recs[1].reason == "invalid_grasp"
    assert PhysicsRecord.from_dict(json.loads(json.dumps(recs[1].to_dict()))).reason == "invalid_grasp"


def test_deterministic(setup):
    hand, obj = setup
    rng = np.random.default_rng(0)
    g = np.stack([grasp(np.array(POWER) + rng.normal(0, 0.05, 4), t=(0, rng.normal(0, 0.003), -R)) for _ in range(3)])
    a = run_physics_test(hand, obj, g, CFG)
    b = run_physics_test(hand, obj, g, CFG)
    assert [r.to_dict() for r in a] == [r.to_dict() for r in b]
    # a grasp's result depends on nothing but its inputs: not on order, neighbours or batch size
    c = run_physics_test(hand, obj, g[::-1].copy(), PhysicsTestConfig(workers=1, batch_size=2))[::-1]
    strip = lambda r: {k: v for k, v in r.to_dict().items() if k != "index"}  # noqa: E731
    assert [strip(r) for r in a] == [strip(r) for r in c]


def test_pool_matches_in_process(setup):
    hand, obj = setup
    g = np.stack([grasp(POWER), grasp(POWER, t=(2 * HALF_LEN + 0.05, 0.0, -R))] * 3)
    cfg = PhysicsTestConfig(batch_size=2)
    a = run_physics_test(hand, obj, g, cfg, workers=1)
    b = run_physics_test(hand, obj, g, cfg, workers=2)
    assert [r.to_dict() for r in a] == [r.to_dict() for r in b]
    assert [r.success for r in b] == [True, False] * 3


def test_penetrating_grasp_and_broken_hand_give_records(setup):
    hand, obj = setup
    # palm 2 cm inside the cylinder: PhysX pushes it out violently; a failed record, no exception
    (rec,) = run_physics_test(hand, obj, grasp([0.0, 0.0, 0.0, 0.0], t=(0.0, 0.0, -R + 0.02))[None], CFG)
    assert not rec.success and rec.reason not in ("ok", "sim_error", "invalid_grasp"), rec
    assert rec.settle_displacement > 0.01  # pushed out of the palm while settling
    assert rec.penetration == pytest.approx(0.02, abs=2e-3)

    class Renamed(TinyHand):
        joint_names = ["a_j1", "a_j2", "b_j1", "no_such_joint"]

    broken = Renamed(hand.urdf_path.parent)
    recs = run_physics_test(broken, obj, np.stack([grasp(POWER)] * 2), CFG)
    assert [r.reason for r in recs] == ["sim_error"] * 2 and "no_such_joint" in recs[0].detail


def test_worker_import_does_not_need_torch():
    # spawned workers unpickle g2g.physics.sim.run_chunk: that import must stay light (no torch)
    import subprocess
    import sys

    code = "import sys, g2g.physics.sim; assert 'torch' not in sys.modules, 'torch imported'"
    subprocess.run([sys.executable, "-c", code], check=True, cwd=Path(__file__).resolve().parents[1])


def test_start_pool(setup):
    from g2g.physics import shutdown_pool, start_pool

    hand, obj = setup
    assert start_pool(1) == 1  # in-process: nothing to start
    assert start_pool(2) == 2
    recs = run_physics_test(hand, obj, np.stack([grasp(POWER)] * 3), PhysicsTestConfig(batch_size=1), workers=2)
    assert [r.success for r in recs] == [True] * 3
    shutdown_pool()


def test_every_trial_starts_from_the_same_state(setup):
    # with no push, a trial's displacement is how far the object drifts from its start: under the old
    # protocol (relax_steps=0) trials 2-6 start from the unpacked state, whose reset contact cache
    # kicks the object (~0.2 mm here) while trial 1 barely moves; now all six are identical and calm
    hand, obj = setup
    g = np.stack([grasp(POWER), grasp([1.4, 1.6, 1.5, 1.7])])
    still = dict(workers=1, push_accel=0.0, early_stop=False)
    legacy_solver = SapienEngineConfig(max_depenetration_velocity=1000.0, velocity_iterations=0)  # the audit's settings
    old = run_physics_test(hand, obj, g, PhysicsTestConfig(relax_steps=0, sapien=legacy_solver, **still))
    new = run_physics_test(hand, obj, g, PhysicsTestConfig(**still))
    for o, n in zip(old, new):
        assert min(o.displacement[1:]) > 5 * o.displacement[0] and min(o.displacement[1:]) > 1e-4  # the jump
        assert n.displacement == [n.displacement[0]] * 6  # identical start, identical trajectory
        assert n.displacement[0] < 1e-4 < min(o.displacement[1:])  # and no jump: < 0.1 mm in a whole push's time
