"""Depth views through embree (embreex) hit the same points as trimesh's pure-Python ray caster."""

import numpy as np
import pytest
import trimesh

from g2g.data.observe import camera_rays, depth_view, random_camera, ray_intersector

pytest.importorskip("embreex")


def _scene():
    obj = trimesh.creation.box(extents=[0.1, 0.08, 0.06])
    hand = trimesh.creation.icosphere(subdivisions=2, radius=0.03)
    hand.apply_translation([0.02, 0.0, 0.07])
    return obj, hand


def test_embree_hits_equal_pure_python_hits():
    obj, hand = _scene()
    scene = trimesh.util.concatenate([obj, hand])
    for seed in range(3):
        cam = random_camera(np.random.default_rng(seed), (0.35, 0.5))
        o, d = camera_rays(cam, 24, 30.0)
        hits = {}
        for engine in ("embree", "triangle"):
            locs, rays, tri = ray_intersector(scene, engine).intersects_location(o, d, multiple_hits=False)
            order = np.argsort(rays)
            hits[engine] = (rays[order], tri[order], locs[order])
        (re, te, le), (rp, tp, lp) = hits["embree"], hits["triangle"]
        assert len(re) > 50
        assert np.array_equal(re, rp)  # the same rays hit
        same_tri = te == tp
        assert same_tri.mean() > 0.98  # rays through a shared edge may pick either triangle
        assert np.abs(le - lp).max() < 1e-5  # embree works in float32: ~1e-6 m


def test_depth_view_engines_agree_and_bad_engine():
    obj, hand = _scene()
    cam = random_camera(np.random.default_rng(4), (0.35, 0.5))
    he, oe = depth_view(hand, obj, cam, 24, 30.0, engine="embree")
    hp, op = depth_view(hand, obj, cam, 24, 30.0, engine="triangle")
    assert len(he) == len(hp) > 0 and len(oe) == len(op) > 0
    assert np.abs(np.sort(he, 0) - np.sort(hp, 0)).max() < 1e-5
    with pytest.raises(ValueError, match="ray engine"):
        depth_view(hand, obj, cam, 8, 30.0, engine="nope")


def test_fast_paths_equal_the_plain_computations():
    """k-d tree nearest distances = all-pairs distances; the posed-hand soup = trimesh's copy+transform+concatenate."""
    import torch

    from g2g.data.observe import _min_dists, hand_collision_meshes, posed_hand_mesh
    from g2g.hands import load_hand

    gen = torch.Generator().manual_seed(0)
    op, hp = torch.rand(2, 300, 3, generator=gen), torch.rand(2, 200, 3, generator=gen)
    ref = torch.cdist(op.double(), hp.double()).amin(-1).float()
    assert torch.allclose(_min_dists(op, hp), ref, atol=1e-6)
    hand = load_hand("allegro")
    g = hand.canonical_g().reshape(-1)
    mesh = posed_hand_mesh(hand, g)
    poses = hand.link_poses(g.reshape(1, -1).float())
    parts = []
    for name, m in hand_collision_meshes(hand).items():
        if name in poses:
            m = m.copy()
            m.apply_transform(poses[name][0].double().numpy())
            parts.append(m)
    plain = trimesh.util.concatenate(parts)
    assert np.allclose(mesh.vertices, plain.vertices, atol=1e-12) and np.array_equal(mesh.faces, plain.faces)
