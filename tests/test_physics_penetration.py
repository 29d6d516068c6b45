"""Exact penetration (g2g.physics.penetration) against independent computations.

* a capsule pushed into a box: the depth is known in closed form (and a 2048-point surface sample
  of the capsule misses part of it);
* the tiny test hand's box fingers driven into a cylinder: the depth matches a dense brute-force
  sample of the boxes' volume (which can only be lower), and the penetrating volume matches a
  Monte Carlo estimate of the boxes' intersection with the cylinder.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from g2g.geometry import pose_from_g
from g2g.hands.collision import LinkGeometry, Primitive
from g2g.physics.penetration import hand_penetration
from test_physics import Cylinder, TinyHand, grasp

HALF = 0.03  # box object half size


class Box:
    """Axis-aligned cube of half size HALF at the origin, analytic SDF."""

    id = "box"
    sdf_kind = "analytic"

    def sdf(self, p: torch.Tensor) -> torch.Tensor:
        q = p.abs() - HALF
        outside = torch.clamp(q, min=0).norm(dim=-1)
        return outside + torch.clamp(q.amax(-1), max=0)


class CapsuleHand:
    """One link holding one capsule (radius r, segment length L along the link's z axis)."""

    link_names = ["l"]
    dtype = torch.float64

    def __init__(self, r: float, L: float):
        self.link_geometry = {"l": LinkGeometry("l", [Primitive("capsule", np.eye(4), (r, L))])}

    def link_pose_tensor(self, g: torch.Tensor) -> torch.Tensor:
        return pose_from_g(g.to(torch.float64))[:, None]


def _rot6_about_y(angle: float) -> list[float]:
    c, s = math.cos(angle), math.sin(angle)
    R = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return list(R[:, 0]) + list(R[:, 1])


def test_capsule_into_box_face_exact():
    r, L = 0.01, 0.04
    hand = CapsuleHand(r, L)
    rows, expected = [], []
    for depth, tilt in [(0.0005, 0.3), (0.00285, 1.1), (0.006, 0.0), (0.012, 0.7), (-0.002, 0.4)]:
        # capsule axis tilted in the x-z plane; its lowest segment end sits at z = HALF + r - depth
        c = math.cos(tilt)
        zc = HALF + r - depth + abs(c) * L / 2
        rows.append([0.0, 0.0, zc] + _rot6_about_y(tilt) + [])
        expected.append(max(depth, 0.0))
    g = torch.tensor(rows, dtype=torch.float64)
    d, vol = hand_penetration(hand, Box(), g)
    assert d.numpy() == pytest.approx(np.array(expected), abs=1e-5)
    assert vol[-1] == 0.0 and (vol[:-1] >= 0).all()
    assert vol[3] > vol[1] > 0  # deeper -> more volume inside


def test_tiny_hand_fingers_in_cylinder_match_brute_force(tmp_path):
    hand, obj = TinyHand(tmp_path), Cylinder(tmp_path)
    g = torch.tensor(np.stack([
        grasp([1.7, 1.7, 1.7, 1.7]),  # fingers driven past the wrap into the cylinder
        grasp([1.9, 1.2, 1.4, 2.0], t=(0.01, 0.004, -0.027)),
        grasp([0.0, 0.0, 0.0, 0.0], t=(0.0, 0.0, -0.05)),  # clear
    ]))
    depth, volume = hand_penetration(hand, obj, g)
    rng = np.random.default_rng(0)
    T = hand.link_pose_tensor(g).double()
    brute_d, brute_v = np.zeros(3), np.zeros(3)
    for li, name in enumerate(hand.link_names):
        for prim in hand.link_geometry[name].primitives:
            size = np.asarray(prim.size)
            u = rng.uniform(-0.5, 0.5, size=(200_000, 3)) * size
            local = torch.tensor(u @ prim.T[:3, :3].T + prim.T[:3, 3])
            for b in range(3):
                w = local @ T[b, li, :3, :3].T + T[b, li, :3, 3]
                s = obj.sdf(w).numpy()
                brute_d[b] = max(brute_d[b], float(np.clip(-s, 0, None).max()))
                brute_v[b] += float((s < 0).mean() * size.prod())
    d = depth.numpy()
    assert d[2] == 0.0 and volume[2] == 0.0
    assert brute_d[0] > 0.003 and brute_d[1] > 0.003
    assert (d >= brute_d - 1e-6).all()  # never below a dense sample (it is a lower bound)
    assert d == pytest.approx(brute_d, abs=4e-4)
    assert volume.numpy()[:2] == pytest.approx(brute_v[:2], rel=0.35)  # a 3 mm grid on thin slivers


def test_records_carry_exact_penetration_and_strict_verdict(tmp_path):
    from g2g.physics import PhysicsTestConfig, run_physics_test

    hand, obj = TinyHand(tmp_path), Cylinder(tmp_path)
    g = np.stack([grasp([math.pi / 2] * 4), grasp([1.75, 1.75, 1.75, 1.75])])
    recs = run_physics_test(hand, obj, g, PhysicsTestConfig(workers=1))
    d, v = hand_penetration(hand, obj, torch.tensor(g))
    for r, di, vi in zip(recs, d.numpy(), v.numpy()):
        assert r.penetration == pytest.approx(di, abs=1e-7) and r.penetration_volume == pytest.approx(vi)
        assert r.strict_reason in ("ok", "failed", "penetration", "drift", "rotation")
        assert r.strict_success == (r.strict_reason == "ok")
        assert not r.strict_success or r.success
