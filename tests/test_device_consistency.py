"""Device consistency on a CPU-only machine (issue 33, "Translate on a GPU"): refinement with its grasps on a second
(simulated) device keeps every tensor on that device and gives the CPU's result; the translator's hand stays on the
CPU. Before the fix, `g2g translate --refine-steps N` on a GPU failed with "Expected all tensors to be on the same
device, cuda:0 and cpu": refinement moved the grasps to the GPU but ran the CPU hand's FK on them."""

from __future__ import annotations

import pytest
import torch

from device_sim import OnSim, SimulatedDevice  # tests/ is on sys.path under pytest


@pytest.fixture(scope="module")
def scene():
    from g2g.data.config import SynthConfig
    from g2g.data.synth import initial_grasps
    from g2g.hands import load_hand
    from g2g.objects import load_object_set

    hand = load_hand("allegro")
    obj = load_object_set("procedural", count=16).get("box_000")
    cfg = SynthConfig()
    return hand, obj, cfg, initial_grasps(hand, obj, 3, cfg, torch.Generator().manual_seed(0))


def test_the_simulated_device_fails_as_cuda_does_on_mixed_devices():
    with SimulatedDevice():
        a = torch.ones(3).to("meta")
        assert isinstance(a, OnSim) and a.device.type == "meta"
        assert torch.equal((a * 2).cpu(), torch.full((3,), 2.0))
        with pytest.raises(RuntimeError, match="same device"):
            a + torch.ones(3)


def test_refinement_runs_on_the_grasps_device_with_a_cpu_hand(scene):
    from g2g.method.refine import RefineConfig, refine_grasps

    hand, obj, cfg, g0 = scene
    want, info = refine_grasps(hand, obj, g0, RefineConfig(steps=3), cfg)
    with SimulatedDevice():
        got, info_sim = refine_grasps(hand, obj, g0, RefineConfig(steps=3), cfg, device="meta")
    assert not isinstance(got, OnSim) and got.device.type == "cpu"  # returned on the CPU, as documented
    assert torch.equal(got, want) and torch.equal(info_sim["after"], info["after"])
    assert hand.device.type == "cpu"  # the caller's hand was not moved


def test_contact_energy_and_its_gradient_follow_the_device(scene):
    """The energy that the object-aware head and guidance use, on the simulated device, equals the CPU's."""
    from g2g.data.grasp_step import hand_on_device
    from g2g.method.object_energy import ContactEnergy

    hand, obj, cfg, g0 = scene
    cpu = ContactEnergy(hand, cfg, cfg.w_pen, cfg.w_dis, 4)
    x = g0.clone().requires_grad_(True)
    e = cpu.terms(obj, x)["total"]
    (grad,) = torch.autograd.grad(e.sum(), x)
    with SimulatedDevice():
        sim = ContactEnergy(hand_on_device(hand, "meta"), cfg, cfg.w_pen, cfg.w_dis, 4)
        xs = g0.to("meta").requires_grad_(True)
        es = sim.terms(obj, xs)["total"]
        (grad_s,) = torch.autograd.grad(es.sum(), xs)
        assert isinstance(es, OnSim) and isinstance(grad_s, OnSim)
        es, grad_s = es.cpu(), grad_s.cpu()
    assert torch.allclose(es, e) and torch.allclose(grad_s, grad)


def test_best_of_k_runs_on_the_grasps_device_with_a_cpu_hand(scene):
    """Best-of-K selection (g2g.method.select) with device = the grasps' device and the translator's CPU hand: the
    CPU's energies and choice. Before the fix, every `guidance.candidates > 1` translate stage on a GPU failed with
    "Expected all tensors to be on the same device" (the CPU hand's FK inside the GPU energy context)."""
    from g2g.experiment import GuidanceConfig
    from g2g.method.select import candidate_energy

    hand, obj, cfg, g0 = scene
    want = candidate_energy(hand, obj, g0, GuidanceConfig(), cfg)
    with SimulatedDevice():
        got = candidate_energy(hand, obj, g0.to("meta"), GuidanceConfig(), cfg, device="meta")
    assert not isinstance(got, OnSim) and got.device.type == "cpu"
    assert torch.allclose(got, want) and hand.device.type == "cpu"
