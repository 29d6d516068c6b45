"""A fast residual-MLP bridge backbone for CPU presets (same interface as ``uvit``).

Input: [z, time embedding, object global token, flattened anchors (xyz times ``xyz_scale``)];
the conditioning part (time, object, anchors) is also added inside every residual block, so that
depth does not wash it out. The local object tokens are not used (the U-ViT's job); the constructor
takes their width only for a common signature.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from g2g.config import ComponentConfig
from g2g.models.condition import BridgeCondition
from g2g.models.layers import batch_times, mlp, sinusoidal_embedding
from g2g.registry import register


@dataclass
class MLPBridgeConfig(ComponentConfig):
    """Residual MLP bridge backbone sizes."""

    hidden: int = 512
    """Width of the residual stream."""

    blocks: int = 4
    """Residual blocks (LayerNorm, Linear, +condition, SiLU, Linear)."""

    time_dim: int = 128
    """Width of the sinusoidal time embedding (then an MLP of the same width)."""

    time_scale: float = 1000.0
    """t in [0, 1] is multiplied by this before the sinusoidal embedding."""

    xyz_scale: float = 10.0
    """Anchor coordinates (metres) are multiplied by this."""

    dropout: float = 0.0
    """Dropout inside each residual block."""


class _ResBlock(nn.Module):
    def __init__(self, hidden: int, cond_dim: int, dropout: float) -> None:
        super().__init__()
        self.norm = nn.LayerNorm(hidden)
        self.fc1 = nn.Linear(hidden, hidden)
        self.cond = nn.Linear(cond_dim, hidden)
        self.fc2 = nn.Linear(hidden, hidden)
        self.act = nn.SiLU()
        self.drop = nn.Dropout(dropout)

    def forward(self, h: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        return h + self.fc2(self.drop(self.act(self.fc1(self.norm(h)) + self.cond(c))))


@register("bridge_net", "mlp", config=MLPBridgeConfig)
class MLPBridge(nn.Module):
    """Residual MLP over [z, time, object global, anchors]: forward(t, z, cond) -> (B, num_outputs, Z)."""

    def __init__(self, cfg: MLPBridgeConfig, latent_dim: int, object_global_dim: int, object_local_dim: int,
                 num_anchors: int = 5, num_outputs: int = 1) -> None:
        super().__init__()
        self.cfg = cfg
        self.latent_dim, self.num_anchors, self.num_outputs = latent_dim, num_anchors, num_outputs
        self.object_global_dim, self.object_local_dim = object_global_dim, object_local_dim
        self.time_embed = mlp([cfg.time_dim, cfg.time_dim, cfg.time_dim])
        cond_dim = cfg.time_dim + object_global_dim + 3 * num_anchors
        self.inp = nn.Linear(latent_dim + cond_dim, cfg.hidden)
        self.blocks = nn.ModuleList(_ResBlock(cfg.hidden, cond_dim, cfg.dropout) for _ in range(cfg.blocks))
        self.norm = nn.LayerNorm(cfg.hidden)
        self.out = nn.Linear(cfg.hidden, num_outputs * latent_dim)

    def forward(self, t: torch.Tensor, z: torch.Tensor, cond: BridgeCondition) -> torch.Tensor:
        """t (B,) in [0, 1] (or a scalar), z (B, Z), cond -> (B, num_outputs, Z)."""
        B = z.shape[0]
        if cond.anchors.shape[1:] != (self.num_anchors, 3):
            raise ValueError(f"MLP bridge built for {self.num_anchors} anchors (B, k, 3), got {tuple(cond.anchors.shape)}")
        t = batch_times(t, B, z.device)
        te = self.time_embed(sinusoidal_embedding(t * self.cfg.time_scale, self.cfg.time_dim).to(z.dtype))
        c = torch.cat([te, cond.object_global, cond.anchors.reshape(B, -1) * self.cfg.xyz_scale], dim=-1)
        h = self.inp(torch.cat([z, c], dim=-1))
        for blk in self.blocks:
            h = blk(h, c)
        return self.out(self.norm(h)).reshape(B, self.num_outputs, self.latent_dim)
