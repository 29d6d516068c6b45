"""Best-of-K selection by the object-contact energy (issue 30, beyond the paper; off by default).

A stochastic translator (the bridge's SDE sampler, the diffusion baseline) gives a different grasp for each draw.
With ``guidance.candidates = K > 1`` the translate stage draws K candidates for every requested sample and keeps
the one whose grasp has the lowest object-contact energy (:mod:`g2g.method.object_energy`: penetration and contact
distance with the ``[data]`` weights, plus ``guidance.w_fc`` times force closure), the energy that guided steps
follow, its contact-distance term over ``guidance.select_contacts`` contacts where set, the SDF a lattice where
``guidance.sdf_grid`` says so. It uses what guidance uses, the object's mesh, and no physics; the judged grasps stay
one per requested sample, so success rates compare with K = 1 rows grasp for grasp. Deterministic translators give
K equal candidates, so selection changes nothing for them.
"""

from __future__ import annotations

import dataclasses
import time
from typing import TYPE_CHECKING, Any

import torch

from g2g.method.object_energy import ContactEnergy
from g2g.objects.sdfgrid import cached_grid_object

if TYPE_CHECKING:
    from g2g.data.config import SynthConfig
    from g2g.experiment import GuidanceConfig
    from g2g.translator import TranslationResult


def candidate_energy(hand: Any, obj: Any, g: torch.Tensor, gcfg: GuidanceConfig, synth_cfg: SynthConfig,
                     device: Any = "cpu") -> torch.Tensor:
    """(N,) object-contact energy of grasps g (N, P) on ``obj``, computed on ``device`` with the hand's copy there
    (the translator's own hand stays where it is), returned on the CPU; +inf where it is not finite (never chosen
    over a finite one)."""
    from g2g.hands.device import hand_on_device

    obj = cached_grid_object(obj, gcfg.sdf_grid)  # the exact SDF itself at sdf_grid = 0
    energy = ContactEnergy(hand_on_device(hand, device), synth_cfg, synth_cfg.w_pen, synth_cfg.w_dis,
                           gcfg.select_contacts or gcfg.num_contacts, gcfg.w_fc)
    with torch.no_grad():
        e = energy.terms(obj, g.to(device).float())["total"].detach().cpu()
    return torch.where(torch.isfinite(e), e, torch.full_like(e, float("inf")))


def select_candidates(result: TranslationResult, k: int, hand: Any, obj: Any, gcfg: GuidanceConfig,
                      synth_cfg: SynthConfig, device: Any = "cpu") -> TranslationResult:
    """``result`` of (B, n * k) grasps, each sample's k candidates consecutive, reduced to (B, n): the lowest-energy
    candidate of each group, with its trajectory. The selection's wall-clock time is added to ``seconds``."""
    t = time.perf_counter()
    B, S, P = result.g.shape
    if k < 1 or S % k:
        raise ValueError(f"select_candidates: {S} samples a grasp is not a multiple of {k} candidates")
    n = S // k
    e = candidate_energy(hand, obj, result.g.reshape(B * S, P), gcfg, synth_cfg, device).reshape(B, n, k)
    best = e.argmin(-1)  # (B, n): the first of equal energies (a deterministic translator: the first draw)
    g = result.g.reshape(B, n, k, P)
    pick = torch.gather(g, 2, best[:, :, None, None].expand(B, n, 1, P)).squeeze(2)
    traj = result.trajectory
    if traj is not None:
        T = traj.shape[2]
        traj = torch.gather(traj.reshape(B, n, k, T, P), 2, best[:, :, None, None, None].expand(B, n, 1, T, P)).squeeze(2)
    extras = {**result.extras, "candidate_energy": e, "chosen_candidate": best}
    return dataclasses.replace(result, g=pick, trajectory=traj, extras=extras,
                               seconds=result.seconds + time.perf_counter() - t)
