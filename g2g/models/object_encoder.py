"""Object tokens for the bridge (LION, pretrained on ShapeNet, is not available here): one global token and M local
tokens from farthest-point-sampled centres, kNN groups and a shared per-group PointNet; pretrained by autoencoding
the training objects (``pretrain = "autoencode"``) or trained with the bridge (``"joint"``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import torch
from torch import nn


@dataclass
class ObjectEncoderConfig:
    """Object tokens: how many, how wide, how they are learned."""

    num_tokens: int = 512
    """Local tokens M (farthest-point-sampled centres; paper: 512 from LION)."""
    neighbours: int = 32
    """Points per local group (kNN of each centre)."""
    global_dim: int = 128
    """Width of the global token (paper: LION's 128)."""
    local_dim: int = 4
    """Feature width of each local token, after its centre xyz (paper: LION's 4 per point)."""
    hidden: list[int] = field(default_factory=lambda: [64, 128])
    """Shared per-point MLP of the group PointNet."""
    position_scale: float = 10.0
    """Point coordinates (metres) are multiplied by this inside the encoder."""
    pretrain: Literal["autoencode", "joint"] = "autoencode"
    """'autoencode': pretrain on the object set (g2g train objects) and freeze; 'joint': train with the bridge."""
    decoder_points: int = 8
    """Autoencoder: points each local token reconstructs around its centre."""

    def __post_init__(self) -> None:
        if self.num_tokens < 1 or self.neighbours < 1 or self.global_dim < 1 or self.local_dim < 1:
            raise ValueError("object_encoder sizes must be >= 1")
        if self.pretrain not in ("autoencode", "joint"):
            raise ValueError(f"object_encoder.pretrain must be 'autoencode' or 'joint', got {self.pretrain!r}")


@dataclass
class ObjectTokens:
    """Output of :class:`ObjectEncoder` for B clouds."""

    global_: torch.Tensor
    """(B, global_dim)."""
    centres: torch.Tensor
    """(B, M, 3) token centres (object frame, metres)."""
    local: torch.Tensor
    """(B, M, local_dim) token features."""


def farthest_point_sample(points: torch.Tensor, k: int) -> torch.Tensor:
    """(B, N, 3) -> (B, k) indices of a farthest-point sample (first point: index 0; deterministic)."""
    B, N, _ = points.shape
    k = min(k, N)
    idx = torch.zeros(B, k, dtype=torch.long, device=points.device)
    dist = torch.full((B, N), float("inf"), device=points.device, dtype=points.dtype)
    last = torch.zeros(B, dtype=torch.long, device=points.device)
    ar = torch.arange(B, device=points.device)
    for i in range(k):
        idx[:, i] = last
        d = ((points - points[ar, last][:, None]) ** 2).sum(-1)
        dist = torch.minimum(dist, d)
        last = dist.argmax(-1)
    return idx


def _gather(points: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """points (B, N, C), idx (B, ...) -> (B, ..., C)."""
    B = points.shape[0]
    flat = idx.reshape(B, -1)
    out = torch.gather(points, 1, flat[..., None].expand(-1, -1, points.shape[-1]))
    return out.reshape(*idx.shape, points.shape[-1])


class ObjectEncoder(nn.Module):
    """(B, N, 3) object clouds -> :class:`ObjectTokens`."""

    def __init__(self, cfg: ObjectEncoderConfig) -> None:
        super().__init__()
        self.cfg = cfg
        dims = [3] + list(cfg.hidden)
        layers: list[nn.Module] = []
        for a, b in zip(dims[:-1], dims[1:]):
            layers += [nn.Linear(a, b), nn.LayerNorm(b), nn.GELU()]
        self.group_mlp = nn.Sequential(*layers)
        self.local_out = nn.Linear(dims[-1], cfg.local_dim)
        self.global_out = nn.Sequential(nn.Linear(dims[-1] + 3, 2 * cfg.global_dim), nn.GELU(),
                                        nn.Linear(2 * cfg.global_dim, cfg.global_dim))

    def forward(self, points: torch.Tensor) -> ObjectTokens:
        pts = points.float()
        centre_idx = farthest_point_sample(pts, self.cfg.num_tokens)
        centres = _gather(pts, centre_idx)  # (B, M, 3)
        k = min(self.cfg.neighbours, pts.shape[1])
        nn_idx = torch.cdist(centres, pts).topk(k, dim=-1, largest=False).indices  # (B, M, k)
        groups = (_gather(pts, nn_idx) - centres[:, :, None]) * self.cfg.position_scale  # local frames
        feat = self.group_mlp(groups).amax(2)  # (B, M, H)
        local = self.local_out(feat)
        glob = self.global_out(torch.cat([feat, centres * self.cfg.position_scale], -1).amax(1))
        return ObjectTokens(global_=glob, centres=centres, local=local)


def chamfer(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Symmetric mean squared Chamfer distance between (B, N, 3) and (B, M, 3), per cloud (B,)."""
    d = torch.cdist(a, b) ** 2
    return d.amin(2).mean(1) + d.amin(1).mean(1)


class ObjectAutoencoder(nn.Module):
    """Encoder + a decoder that puts ``decoder_points`` points around each local token's centre, from the
    token and the global code; trained by Chamfer distance to the input cloud."""

    def __init__(self, cfg: ObjectEncoderConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.encoder = ObjectEncoder(cfg)
        self.decoder = nn.Sequential(nn.Linear(cfg.local_dim + cfg.global_dim, 128), nn.GELU(),
                                     nn.Linear(128, 128), nn.GELU(), nn.Linear(128, 3 * cfg.decoder_points))

    def reconstruct(self, points: torch.Tensor) -> torch.Tensor:
        tok = self.encoder(points)
        B, M, _ = tok.local.shape
        h = torch.cat([tok.local, tok.global_[:, None].expand(-1, M, -1)], -1)
        offsets = self.decoder(h).reshape(B, M, self.cfg.decoder_points, 3) / self.cfg.position_scale
        return (tok.centres[:, :, None] + offsets).reshape(B, -1, 3)

    def loss(self, points: torch.Tensor) -> tuple[torch.Tensor, dict[str, float]]:
        """Mean Chamfer (m², scaled to cm² in metrics) between input and reconstruction."""
        rec = self.reconstruct(points)
        cd = chamfer(rec, points.float()).mean()
        return cd * self.cfg.position_scale ** 2, {"chamfer_cm2": float(cd.detach()) * 1e4}
