"""Synthesis energy pieces: force closure, the hand's primitive SDF, the SDF grid, initialisation."""

from __future__ import annotations

import math

import torch

from g2g.data.config import SynthConfig
from g2g.data.energy import HandPrimitives, grasp_energy, make_context, skew


def test_skew_is_cross_product():
    a, b = torch.randn(5, 3), torch.randn(5, 3)
    torch.testing.assert_close((skew(a) @ b[..., None])[..., 0], torch.cross(a, b, dim=-1))


def test_primitive_sdf_of_the_posed_hand():
    from g2g.hands import load_hand

    hand = load_hand("shadow")
    g = hand.canonical_g()[None]
    prims = HandPrimitives(hand, torch.device("cpu"))
    surf, nrm = hand.surface_points_and_normals(g)
    poses = hand.link_poses(g)
    d = prims.sdf(poses, surf)
    assert float(d.max()) < 1e-4  # surface points lie on (or inside another) primitive
    out = prims.sdf(poses, surf + 0.004 * nrm)
    inside = prims.sdf(poses, surf - 0.002 * nrm)
    assert float((inside < 0).float().mean()) > 0.95
    assert float(out.median()) > 0.002


def test_energy_terms_and_init_face_the_object():
    from g2g.objects.sdfgrid import FastSDFObject
    from g2g.data.synth import initial_grasps
    from g2g.geometry import rot6d_to_matrix
    from g2g.hands import load_hand
    from g2g.objects import load_object_set

    hand = load_hand("allegro")
    obj = load_object_set("procedural").get("mug_000")
    fast = FastSDFObject(obj, 32)
    p = torch.as_tensor(obj.surface_samples(200, seed=3)[0]) + 0.01 * torch.randn(200, 3)
    assert float((fast.sdf(p) - obj.sdf(p)).abs().mean()) < 1e-3
    cfg = SynthConfig(object_points=64, hand_points=128)
    sphere = load_object_set("procedural").get("sphere_000")
    g0 = initial_grasps(hand, sphere, 16, cfg, torch.Generator().manual_seed(0))
    z = rot6d_to_matrix(g0[:, 3:9])[:, :, 2]
    d, n = sphere.sdf_and_normal(g0[:, :3])
    assert float(d.min()) > 0.015 and float(d.max()) < 0.055  # palm 2-5 cm off the surface
    cos = (z * -n).sum(-1)  # palm normal against the outward normal near the palm
    assert float(cos.min()) > math.cos(math.radians(cfg.init_jitter_angle + 1))
    g = initial_grasps(hand, obj, 16, cfg, torch.Generator().manual_seed(0))
    ctx = make_context(hand, fast, cfg, torch.device("cpu"))
    idx = torch.randint(0, hand.num_contact_candidates, (16, 4))
    gg = g.clone().requires_grad_(True)
    e = grasp_energy(hand, fast, gg, idx, ctx, cfg)
    assert set(e) == {"fc", "dis", "pen", "spen", "joints", "total"}
    assert all(v.shape == (16,) and torch.isfinite(v).all() for v in e.values())
    (grad,) = torch.autograd.grad(e["total"].sum(), gg)
    assert torch.isfinite(grad).all() and grad.abs().sum() > 0
