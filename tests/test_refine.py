"""Test-time refinement (g2g.method.refine): it lowers each grasp's synthesis energy, pulls the grasp's own
nearest contacts onto the surface (checked with the object's SDF, independently of the energy), keeps
grasps valid, and is off by default."""

from __future__ import annotations

import pytest
import torch

from g2g.data.config import SynthConfig
from g2g.data.energy import grasp_energy, make_context
from g2g.data.synth import initial_grasps
from g2g.hands import load_hand
from g2g.method.refine import RefineConfig, nearest_contacts, refine_grasps
from g2g.objects import load_object_set


@pytest.fixture(scope="module")
def scene():
    hand = load_hand("allegro")
    obj = load_object_set("procedural", count=16).get("box_000")
    cfg = SynthConfig()
    g0 = initial_grasps(hand, obj, 6, cfg, torch.Generator().manual_seed(0))
    return hand, obj, cfg, g0


def test_off_by_default_and_zero_steps_return_the_grasps(scene):
    hand, obj, cfg, g0 = scene
    assert RefineConfig().steps == 0
    g, info = refine_grasps(hand, obj, g0, RefineConfig(), cfg)
    assert torch.equal(g, g0) and info == {}


def test_refinement_lowers_every_energy_and_pulls_its_contacts_to_the_surface(scene):
    hand, obj, cfg, g0 = scene
    rcfg = RefineConfig(steps=25)
    g, info = refine_grasps(hand, obj, g0, rcfg, cfg)
    assert g.shape == g0.shape and torch.isfinite(g).all()
    assert (info["after"] <= info["before"]).all() and (info["after"] < info["before"]).any()
    # the energy of the returned grasps, recomputed here, is the one reported
    idx = nearest_contacts(hand, obj, g0, rcfg.num_contacts)
    ctx = make_context(hand, obj, cfg, torch.device("cpu"))
    again = grasp_energy(hand, obj, g.clone().requires_grad_(True), idx, ctx, cfg)["total"].detach()
    assert torch.allclose(again, info["after"], rtol=1e-4, atol=1e-4)
    # independent of the energy: the chosen contacts' distance to the surface shrinks on the whole
    def contact_distance(x):
        cand = hand.contact_candidates(x)
        return obj.sdf(torch.gather(cand, 1, idx[..., None].expand(-1, -1, 3))).abs().sum(-1)
    with torch.no_grad():
        assert contact_distance(g).mean() < 0.7 * contact_distance(g0).mean()
    # valid grasps: orthonormal rotations, joints within their limits
    from g2g.geometry import rot6d_to_matrix
    R = rot6d_to_matrix(g[:, 3:9])
    assert torch.allclose(R @ R.transpose(-1, -2), torch.eye(3).expand_as(R), atol=1e-5)
    lim = hand.joint_limits
    assert (g[:, 9:] >= lim[:, 0] - 1e-6).all() and (g[:, 9:] <= lim[:, 1] + 1e-6).all()


def test_bad_settings_name_the_field():
    with pytest.raises(ValueError, match="steps"):
        RefineConfig(steps=-1)
    with pytest.raises(ValueError, match="step_size"):
        RefineConfig(steps=5, step_size=0)
