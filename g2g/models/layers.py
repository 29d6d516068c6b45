"""Small building blocks shared by the networks: MLPs, time embeddings, point sampling and grouping."""

from __future__ import annotations

import math
from typing import Sequence

import torch
from torch import nn


def mlp(dims: Sequence[int], activation: type[nn.Module] = nn.SiLU, last_activation: bool = False) -> nn.Sequential:
    """Linear layers through ``dims`` (in, hidden..., out) with ``activation`` between them."""
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(dims[:-1], dims[1:])):
        layers.append(nn.Linear(a, b))
        if i < len(dims) - 2 or last_activation:
            layers.append(activation())
    return nn.Sequential(*layers)


def sinusoidal_embedding(t: torch.Tensor, dim: int, max_period: float = 10000.0) -> torch.Tensor:
    """(B,) -> (B, dim): [cos(t w_i), sin(t w_i)] with log-spaced frequencies (the DDPM/U-ViT embedding).

    ``t`` is used as given: callers scale t in [0, 1] by their ``time_scale`` first.
    """
    half = dim // 2
    freqs = torch.exp(-math.log(max_period) * torch.arange(half, device=t.device, dtype=torch.float32) / half)
    args = t.float()[:, None] * freqs[None]
    emb = torch.cat([torch.cos(args), torch.sin(args)], dim=-1)
    if dim % 2:
        emb = torch.cat([emb, torch.zeros_like(emb[:, :1])], dim=-1)
    return emb


def batch_times(t: torch.Tensor | float, batch: int, device: torch.device) -> torch.Tensor:
    """t as a (batch,) float tensor: a scalar (or one-element tensor) is repeated, (batch, 1) flattened."""
    t = torch.as_tensor(t, device=device, dtype=torch.float32).reshape(-1)
    if t.numel() == 1:
        return t.expand(batch)
    if t.numel() != batch:
        raise ValueError(f"t has {t.numel()} entries for a batch of {batch}")
    return t


def farthest_point_sampling(points: torch.Tensor, k: int) -> torch.Tensor:
    """(B, N, 3) -> (B, k) indices of a farthest-point sample, batched.

    Starts from the point farthest from the centroid (deterministic, independent of point order up to
    ties); each next point maximises the distance to those already taken. ``k <= N``.
    """
    B, N, _ = points.shape
    if k > N:
        raise ValueError(f"farthest_point_sampling: k={k} is more than the {N} points")
    pts = points.detach()
    idx = torch.empty(B, k, dtype=torch.long, device=points.device)
    rows = torch.arange(B, device=points.device)
    far = (pts - pts.mean(dim=1, keepdim=True)).square().sum(-1).argmax(dim=1)
    dist = torch.full((B, N), float("inf"), device=points.device, dtype=pts.dtype)
    for i in range(k):
        idx[:, i] = far
        d = (pts - pts[rows, far][:, None]).square().sum(-1)
        dist = torch.minimum(dist, d)
        far = dist.argmax(dim=1)
    return idx


def gather_points(points: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """points (B, N, C), idx (B, ...) -> (B, ..., C)."""
    B = points.shape[0]
    flat = idx.reshape(B, -1)
    out = torch.gather(points, 1, flat[..., None].expand(-1, -1, points.shape[-1]))
    return out.reshape(*idx.shape, points.shape[-1])


def knn(query: torch.Tensor, points: torch.Tensor, k: int) -> torch.Tensor:
    """(B, M, 3), (B, N, 3) -> (B, M, k) indices of each query's k nearest points (nearest first)."""
    d = torch.cdist(query.detach(), points.detach())
    return d.topk(k, dim=-1, largest=False).indices


def chamfer(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """(B,) symmetric Chamfer distance: mean squared nearest distance a->b plus b->a."""
    d = (a.square().sum(-1)[:, :, None] + b.square().sum(-1)[:, None, :] - 2 * a @ b.transpose(1, 2)).clamp_min(0)
    return d.min(dim=2).values.mean(dim=1) + d.min(dim=1).values.mean(dim=1)
