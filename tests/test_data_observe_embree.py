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
