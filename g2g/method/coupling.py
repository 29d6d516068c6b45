"""Paired latent minibatches: frozen VAEs encode unpaired source and target grasps of each object, minibatch OT
under the configured ground cost couples them, and the object encoder and source anchors give the condition.

Both the bridge and the diffusion baseline train on these pairs (the paper's diffusion baseline is trained
with samples from the contact-cost OT, conditioned on the source contacts).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from g2g.costs import index_descriptor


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


def object_condition(encoder: torch.nn.Module, object_points: torch.Tensor, anchors: torch.Tensor,
                     token_cache: dict[str, Any] | None = None, key: str = "") -> Any:
    """BridgeCondition from (O, P, 3) object clouds (one per row, or one for all) and (N, k, 3) anchors."""
    from g2g.models.condition import BridgeCondition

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


def couple(batches: list[Any], src_vae: torch.nn.Module, tgt_vae: torch.nn.Module, src_std: LatentStandardiser,
           tgt_std: LatentStandardiser, encoder: torch.nn.Module, planner: Any, cost_label: str,
           latent_cost: bool, token_cache: dict[str, Any] | None = None) -> LatentPairs:
    """Encode, OT-couple and condition the per-object batches of one training step.

    ``token_cache`` (object id -> tokens) skips re-encoding objects when the encoder is frozen."""
    z0s, z1s, conds, costs = [], [], [], []
    for b in batches:
        z0 = src_std(encode_mean(src_vae, b.source.observation.hand_points))
        z1 = tgt_std(encode_mean(tgt_vae, b.target.observation.hand_points))
        if latent_cost:
            ds, dt = {"x": z0}, {"x": z1}
        else:
            ds, dt = b.source.descriptors[cost_label], b.target.descriptors[cost_label]
        i, j, info = planner.pairs(ds, dt)
        i, j = i.to(z0.device), j.to(z0.device)
        costs.append(float(info["cost_matrix"][i.cpu(), j.cpu()].float().mean()) / max(float(info["scale"]), 1e-12))
        z0s.append(z0[i])
        z1s.append(z1[j])
        conds.append((b.object_id, b.object_points[None], b.source.observation.anchors[i]))
    from g2g.models.condition import BridgeCondition

    parts = [object_condition(encoder, pts, anc, token_cache, oid) for oid, pts, anc in conds]
    cond = BridgeCondition(object_global=torch.cat([c.object_global for c in parts]),
                           object_local=torch.cat([c.object_local for c in parts]),
                           anchors=torch.cat([c.anchors for c in parts]))
    return LatentPairs(torch.cat(z0s), torch.cat(z1s), cond, float(np.mean(costs)))


def draw_objects(object_ids: list[str], n: int, step: int, rank: int, world_size: int, seed: int) -> list[str]:
    """The objects of one step on one rank: each rank draws from its own shard (the DistributedSampler rule)."""
    shard = object_ids[rank::world_size] or object_ids
    rng = np.random.default_rng([seed, step, rank, 7])
    return [shard[int(k)] for k in rng.integers(0, len(shard), size=n)]


def step_rng(seed: int, step: int, rank: int) -> np.random.Generator:
    return np.random.default_rng([seed, step, rank])


__all__ = ["LatentStandardiser", "LatentPairs", "encode_mean", "object_condition", "couple", "draw_objects",
           "step_rng", "index_descriptor"]
