"""Paired latent minibatches: frozen VAEs encode unpaired source and target grasps of each object (once, into a
:class:`LatentBank`), minibatch OT under the configured ground cost couples them, and the object encoder and the
source anchors give the condition.

Both the bridge and the diffusion baseline train on these pairs (the paper's diffusion baseline is trained
with samples from the contact-cost OT, conditioned on the source contacts).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from g2g.costs import index_descriptor
from g2g.data.observe import observe
from g2g.models.condition import BridgeCondition

if TYPE_CHECKING:
    from g2g.data.config import ObservationConfig

__all__ = ["LatentStandardiser", "LatentPairs", "LatentBank", "BankPick", "encode_mean", "encode_params_mean", "target_latent", "object_condition",
           "couple_from_bank", "draw_objects", "draw_picks", "step_rng"]


class LatentStandardiser(torch.nn.Module):
    """Per-dimension mean/std of a hand's VAE latents over its training grasps: the bridge works in
    standardised units, so σ means the same for every VAE (set ``bridge.standardise_latents = false`` for raw)."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("std", torch.ones(dim))

    @torch.no_grad()
    def fit(self, z: torch.Tensor) -> None:
        self.mean.copy_(z.mean(0))
        self.std.copy_(z.std(0).clamp_min(1e-6))

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return (z - self.mean) / self.std

    def inverse(self, z: torch.Tensor) -> torch.Tensor:
        return z * self.std + self.mean


@dataclass
class LatentPairs:
    """N coupled (source, target) latents and their condition."""

    z0: torch.Tensor
    """(N, Z) standardised source latents."""
    z1: torch.Tensor
    """(N, Z) standardised target latents (OT partner of each source)."""
    cond: Any
    """g2g.models.condition.BridgeCondition, N rows (object tokens repeated per pair, source anchors)."""
    ot_cost: float
    """Mean ground cost of the drawn pairs (normalised), for logging."""


def encode_mean(vae: torch.nn.Module, points: torch.Tensor, chunk: int = 512) -> torch.Tensor:
    """VAE posterior means of (B, N, 3) observations, in chunks (no grad)."""
    with torch.no_grad():
        return torch.cat([vae.encode(points[s:s + chunk])[0] for s in range(0, points.shape[0], chunk)], 0)


def encode_params_mean(vae: torch.nn.Module, g: torch.Tensor, chunk: int = 512) -> torch.Tensor:
    """Parameter-encoder means (N, Z) of grasps g (N, 9 + dof) (``vae.latent_from = 'params'``), in chunks, no grad."""
    with torch.no_grad():
        g = g.to(vae.g_mean)
        return torch.cat([vae.encode_params(g[s:s + chunk]) for s in range(0, g.shape[0], chunk)], 0)


def target_latent(vae: torch.nn.Module, points: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
    """The latent a known target grasp gets: its parameters' with ``latent_from = 'params'`` (issue 30), else the
    observation's (the paper)."""
    return encode_params_mean(vae, g) if getattr(vae, "encodes_params", False) else encode_mean(vae, points)


def object_condition(encoder: torch.nn.Module, object_points: torch.Tensor, anchors: torch.Tensor,
                     token_cache: dict[str, Any] | None = None, key: str = "") -> Any:
    """BridgeCondition from (O, P, 3) object clouds (one per row, or one for all) and (N, k, 3) anchors."""
    if token_cache is not None and key in token_cache:
        tokens = token_cache[key]
    else:
        tokens = encoder(object_points)
        if token_cache is not None and key:
            token_cache[key] = tokens
    n = anchors.shape[0]
    glob, cent, loc = tokens.global_, tokens.centres, tokens.local
    if glob.shape[0] == 1 and n > 1:
        glob, cent, loc = glob.expand(n, -1), cent.expand(n, -1, -1), loc.expand(n, -1, -1)
    return BridgeCondition(object_global=glob, object_local=torch.cat([cent, loc], -1), anchors=anchors)


def draw_objects(object_ids: list[str], n: int, step: int, rank: int, world_size: int, seed: int) -> list[str]:
    """The objects of one step on one rank: each rank draws from its own shard (the DistributedSampler rule)."""
    shard = object_ids[rank::world_size] or object_ids
    rng = np.random.default_rng([seed, step, rank, 7])
    return [shard[int(k)] for k in rng.integers(0, len(shard), size=n)]


def step_rng(seed: int, step: int, rank: int) -> np.random.Generator:
    return np.random.default_rng([seed, step, rank])




class LatentBank:
    """Frozen-VAE latents (standardised) and contact anchors of every usable grasp of a dataset, computed once.

    The VAEs do not change during bridge training, so each grasp is observed once (seeded) and encoded once;
    a training step then costs OT plus the network. Row j of a (hand, object) entry is usable row j of the
    dataset (the rows its descriptors are indexed by).
    """

    def __init__(self, dataset: Any, encoders: dict[str, tuple[torch.nn.Module, LatentStandardiser]], obs_cfg: ObservationConfig,
                 seed: int = 0) -> None:
        """The target hand's latents come from its grasps' parameters when its VAE encodes them (latent_from =
        'params'); the source hand's always from the observation, as at test time."""
        self.z: dict[tuple[str, str], torch.Tensor] = {}
        self.anchors: dict[tuple[str, str], torch.Tensor] = {}
        for (hand, oid), rows in sorted(dataset.usable.items()):
            if oid not in dataset.object_ids or len(rows) == 0:
                continue
            rs = dataset.records[(hand, oid)]
            g = torch.as_tensor(rs.g[rows])
            obs = observe(dataset.hands[hand], dataset.objects_set.get(oid), g, obs_cfg,
                          seed=int(np.random.default_rng([seed, len(self.z)]).integers(2**31)))
            vae, std = encoders[hand]
            dev = std.mean.device
            with torch.no_grad():
                pts = obs.hand_points.to(dev)
                z = target_latent(vae, pts, g) if hand == dataset.target_hand else encode_mean(vae, pts)
                self.z[(hand, oid)] = std(z).cpu()
            self.anchors[(hand, oid)] = obs.anchors.float()
        self._on: dict[str, tuple[dict, dict]] = {}

    def on(self, device: torch.device) -> tuple[dict, dict]:
        """(z, anchors) dicts on ``device`` (copied once per device)."""
        key = str(device)
        if key not in self._on:
            self._on[key] = ({k: v.to(device) for k, v in self.z.items()}, {k: v.to(device) for k, v in self.anchors.items()})
        return self._on[key]


@dataclass
class BankPick:
    """One object's minibatch as positions among its usable rows (what a bank-based training step draws)."""

    object_id: str
    source_pos: torch.Tensor
    target_pos: torch.Tensor


def draw_picks(dataset: Any, object_ids: list[str], batch_size: int, rng: np.random.Generator) -> list[BankPick]:
    """``batch_size`` source and target rows of each object, by success mask (the loader's rule)."""
    out = []
    for oid in object_ids:
        pos = []
        for hand in (dataset.source_hand, dataset.target_hand):
            n = len(dataset.usable[(hand, oid)])
            pos.append(torch.as_tensor(rng.choice(n, size=batch_size, replace=n < batch_size)))
        out.append(BankPick(oid, pos[0], pos[1]))
    return out


def couple_from_bank(picks: list[BankPick], bank: LatentBank, dataset: Any, encoder: torch.nn.Module, planner: Any,
                     cost_label: str, latent_cost: bool, device: torch.device,
                     token_cache: dict[str, Any] | None = None) -> LatentPairs:
    """Like :func:`couple`, from precomputed latents: OT per object, then conditions."""
    zb, ab = bank.on(device)
    src, tgt = dataset.source_hand, dataset.target_hand
    z0s, z1s, parts, costs = [], [], [], []
    for p in picks:
        z0 = zb[(src, p.object_id)][p.source_pos.to(device)]
        z1 = zb[(tgt, p.object_id)][p.target_pos.to(device)]
        if latent_cost:
            ds, dt = {"x": z0}, {"x": z1}
        else:
            descs = dataset.descriptors(src, p.object_id)[cost_label], dataset.descriptors(tgt, p.object_id)[cost_label]
            ds = {k: v.to(device) for k, v in index_descriptor(descs[0], p.source_pos).items()}
            dt = {k: v.to(device) for k, v in index_descriptor(descs[1], p.target_pos).items()}
        i, j, info = planner.pairs(ds, dt)
        i, j = i.to(device), j.to(device)
        costs.append(float(info["cost_matrix"][i.cpu(), j.cpu()].float().mean()) / max(float(info["scale"]), 1e-12))
        z0s.append(z0[i])
        z1s.append(z1[j])
        anchors = ab[(src, p.object_id)][p.source_pos.to(device)][i]
        pts = dataset.object_cloud(p.object_id)[0].to(device)[None]
        parts.append(object_condition(encoder, pts, anchors, token_cache, p.object_id))
    cond = BridgeCondition(object_global=torch.cat([c.object_global for c in parts]),
                           object_local=torch.cat([c.object_local for c in parts]),
                           anchors=torch.cat([c.anchors for c in parts]))
    return LatentPairs(torch.cat(z0s), torch.cat(z1s), cond, float(np.mean(costs)))
