"""Object encoder: one global token and M local tokens of an object point cloud (our stand-in for LION).

The paper conditions on a LION VAE pretrained on ShapeNet (one 128-d global token, local latent
points); that model is not available, so this is a small point encoder trained on our own objects:

1. M centres by farthest-point sampling (batched, plain torch), k nearest neighbours of each;
2. a PointNet per group (shared MLP over the neighbours' offsets from their centre, max over the k)
   gives each local token its feature: a local token is (centre xyz, feature);
3. a PointNet over the local tokens (shared MLP, max over M, linear) gives the global token.

``pretrain = "autoencode"``: :class:`ObjectAutoencoder` trains it alone, on the object set, by
Chamfer reconstruction (each local token predicts ``points_per_token`` points around its centre;
the global token alone predicts a coarse cloud, so that it encodes the whole shape), and the bridge
uses it frozen. ``"joint"``: the bridge trains it with its own loss (the training glue's choice).

Units: points in metres (object frame); the network sees them times ``input_scale``; centres in
:class:`ObjectTokens` are metres.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import torch
from torch import nn

from g2g.models.layers import chamfer, farthest_point_sampling, gather_points, knn, mlp


@dataclass
class ObjectEncoderConfig:
    """Object point-cloud encoder (global + local tokens) and its autoencoder pretraining."""

    num_tokens: int = 512
    """M, local tokens (farthest-point-sampled centres); at most the number of object points."""

    neighbours: int = 32
    """k, points grouped around each centre."""

    global_dim: int = 128
    """Width of the global object token."""

    local_dim: int = 32
    """Feature width of each local token (the token is xyz + this: 3 + local_dim)."""

    group_hidden: list[int] = field(default_factory=lambda: [64, 128])
    """Hidden layers of the per-group PointNet (offsets -> local feature)."""

    global_hidden: list[int] = field(default_factory=lambda: [128, 256])
    """Hidden layers of the PointNet over local tokens (-> global token)."""

    input_scale: float = 10.0
    """Points (metres) are multiplied by this (objects of 0.06-0.15 m become ~1)."""

    group_scale: float = 5.0
    """Neighbour offsets from their centre are multiplied by this on top of input_scale (groups are small)."""

    pretrain: Literal["autoencode", "joint"] = "autoencode"
    """"autoencode": pretrain alone by Chamfer reconstruction, then frozen; "joint": trained with the bridge."""

    decoder_hidden: list[int] = field(default_factory=lambda: [128, 128])
    """Autoencoder: hidden layers of the per-token point decoder."""

    points_per_token: int = 8
    """Autoencoder: points each local token reconstructs around its centre."""

    coarse_points: int = 256
    """Autoencoder: points the global token alone reconstructs (0: no coarse branch)."""

    coarse_weight: float = 0.5
    """Autoencoder: weight of the coarse (global-only) Chamfer term."""


@dataclass
class ObjectTokens:
    """What the object encoder gives the bridge: global_ (B, global_dim), centres (B, M, 3) metres, local (B, M, local_dim)."""

    global_: torch.Tensor
    centres: torch.Tensor
    local: torch.Tensor

    def local_tokens(self) -> torch.Tensor:
        """(B, M, 3 + local_dim): centre xyz (metres) then feature, the layout of BridgeCondition.object_local."""
        return torch.cat([self.centres, self.local], dim=-1)


class ObjectEncoder(nn.Module):
    """Object points (B, N, 3) -> ObjectTokens: FPS centres, kNN groups, PointNet per group, global PointNet."""

    def __init__(self, cfg: ObjectEncoderConfig | None = None) -> None:
        super().__init__()
        cfg = cfg if cfg is not None else ObjectEncoderConfig()
        self.cfg = cfg
        self.group_net = mlp([3, *cfg.group_hidden, cfg.local_dim])
        self.token_net = mlp([3 + cfg.local_dim, *cfg.global_hidden], last_activation=True)
        self.to_global = nn.Linear(cfg.global_hidden[-1] if cfg.global_hidden else 3 + cfg.local_dim, cfg.global_dim)
        self.global_dim: int = cfg.global_dim
        """Width of ObjectTokens.global_."""
        self.local_token_dim: int = 3 + cfg.local_dim
        """Width of ObjectTokens.local_tokens() (xyz + feature)."""

    def forward(self, points: torch.Tensor) -> ObjectTokens:
        """(B, N, 3) metres -> ObjectTokens with M = min(num_tokens, N) local tokens."""
        if points.ndim != 3 or points.shape[-1] != 3:
            raise ValueError(f"ObjectEncoder takes points of shape (B, N, 3), got {tuple(points.shape)}")
        cfg = self.cfg
        N = points.shape[1]
        m, k = min(cfg.num_tokens, N), min(cfg.neighbours, N)
        x = points * cfg.input_scale
        centres = gather_points(x, farthest_point_sampling(x, m))  # (B, M, 3)
        groups = gather_points(x, knn(centres, x, k)) - centres[:, :, None]  # (B, M, k, 3)
        local = self.group_net(groups * cfg.group_scale).amax(dim=2)  # (B, M, local_dim)
        tokens = torch.cat([centres, local], dim=-1)
        global_ = self.to_global(self.token_net(tokens).amax(dim=1))
        return ObjectTokens(global_=global_, centres=centres / cfg.input_scale, local=local)


class ObjectAutoencoder(nn.Module):
    """ObjectEncoder plus a point decoder, for pretraining by Chamfer reconstruction (pretrain = "autoencode")."""

    def __init__(self, cfg: ObjectEncoderConfig | None = None) -> None:
        super().__init__()
        cfg = cfg if cfg is not None else ObjectEncoderConfig()
        self.cfg = cfg
        self.encoder = ObjectEncoder(cfg)
        self.point_decoder = mlp([cfg.local_dim + cfg.global_dim, *cfg.decoder_hidden, 3 * cfg.points_per_token])
        self.coarse_decoder = (
            mlp([cfg.global_dim, *cfg.decoder_hidden, 3 * cfg.coarse_points]) if cfg.coarse_points > 0 else None
        )

    def reconstruct(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """(B, N, 3) -> (fine (B, M * points_per_token, 3), coarse (B, coarse_points, 3) or None), metres."""
        cfg = self.cfg
        tok = self.encoder(points)
        B, M, _ = tok.centres.shape
        feat = torch.cat([tok.local, tok.global_[:, None].expand(B, M, -1)], dim=-1)
        offsets = self.point_decoder(feat).reshape(B, M, cfg.points_per_token, 3) / (cfg.input_scale * cfg.group_scale)
        fine = (tok.centres[:, :, None] + offsets).reshape(B, M * cfg.points_per_token, 3)
        coarse = None
        if self.coarse_decoder is not None:
            coarse = self.coarse_decoder(tok.global_).reshape(B, cfg.coarse_points, 3) / cfg.input_scale
        return fine, coarse

    def loss(self, points: torch.Tensor) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """(loss, metrics): Chamfer (squared, in units of points * input_scale) of the fine reconstruction,
        plus coarse_weight times that of the coarse one. Metrics: loss, fine, coarse, fine_m2 (fine in metres^2)."""
        s = self.cfg.input_scale
        fine, coarse = self.reconstruct(points)
        target = points * s
        fine_cd = chamfer(fine * s, target).mean()
        loss = fine_cd
        metrics = {"fine": fine_cd.detach(), "fine_m2": fine_cd.detach() / s**2}
        if coarse is not None:
            coarse_cd = chamfer(coarse * s, target).mean()
            loss = loss + self.cfg.coarse_weight * coarse_cd
            metrics["coarse"] = coarse_cd.detach()
        metrics["loss"] = loss.detach()
        return loss, metrics
