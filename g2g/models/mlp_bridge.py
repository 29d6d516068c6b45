"""A fast residual MLP bridge network for CPU presets (registry kind 'backbone', name 'mlp'): the hand latent,
a time embedding, the global object token, mean-pooled local tokens and the flattened anchors, concatenated."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from torch import nn

from g2g.config import ComponentConfig
from g2g.models.uvit import scale_positions, timestep_embedding
from g2g.registry import register


@dataclass
class MLPBridgeConfig(ComponentConfig):
    """Residual MLP sizes."""

    width: int = 256
    """Hidden width."""
    blocks: int = 3
    """Residual blocks (LayerNorm -> Linear -> SiLU -> Linear)."""
    time_dim: int = 64
    """Width of the sinusoidal time embedding."""
    time_scale: float = 1000.0
    """t in [0, 1] is multiplied by this before the embedding."""
    position_scale: float = 10.0
    """Anchors and local-token centres (metres) are multiplied by this (~unit scale)."""

    def __post_init__(self) -> None:
        if self.width < 1 or self.blocks < 0 or self.time_dim < 2:
            raise ValueError(f"mlp backbone needs width >= 1, blocks >= 0, time_dim >= 2; got {self}")


class _Residual(nn.Module):
    def __init__(self, width: int) -> None:
        super().__init__()
        self.net = nn.Sequential(nn.LayerNorm(width), nn.Linear(width, width), nn.SiLU(), nn.Linear(width, width))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.net(x)


@register("backbone", "mlp", config=MLPBridgeConfig)
class MLPBridge(nn.Module):
    """(t, z, condition) -> (B, num_outputs, Z) through a residual MLP; no attention over object tokens."""

    def __init__(self, cfg: MLPBridgeConfig, latent_dim: int, object_global_dim: int, object_local_dim: int,
                 num_anchors: int = 5, num_outputs: int = 1) -> None:
        super().__init__()
        self.cfg, self.latent_dim, self.num_outputs = cfg, latent_dim, num_outputs
        din = latent_dim + cfg.time_dim + object_global_dim + object_local_dim + 3 * num_anchors
        self.inp = nn.Linear(din, cfg.width)
        self.blocks = nn.Sequential(*[_Residual(cfg.width) for _ in range(cfg.blocks)])
        self.out = nn.Sequential(nn.LayerNorm(cfg.width), nn.Linear(cfg.width, latent_dim * num_outputs))
        nn.init.zeros_(self.out[1].weight)
        nn.init.zeros_(self.out[1].bias)

    def forward(self, t: torch.Tensor, z: torch.Tensor, cond: Any) -> torch.Tensor:
        B = z.shape[0]
        te = timestep_embedding(t.reshape(-1).expand(B) * self.cfg.time_scale, self.cfg.time_dim).to(z.dtype)
        local = scale_positions(cond.object_local.to(z.dtype), self.cfg.position_scale).mean(1)
        anchors = (cond.anchors.to(z.dtype) * self.cfg.position_scale).reshape(B, -1)
        x = torch.cat([z, te, cond.object_global.to(z.dtype), local, anchors], -1)
        return self.out(self.blocks(self.inp(x))).reshape(B, self.num_outputs, self.latent_dim)
