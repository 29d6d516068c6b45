"""PointNet hand point-cloud encoder (Qi et al. 2017): a shared point-wise MLP, then max pooling.

The paper's Table 6 ablation replaces PVCNN with a PointNet; same interface as ``pvcnn``:
``forward(points (B, N, 3)) -> (B, out_dim)``, ``out_dim = channels[-1]``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import nn

from g2g.config import ComponentConfig
from g2g.models.pvcnn import SharedMLP
from g2g.registry import register


@dataclass
class PointNetConfig(ComponentConfig):
    """Sizes of the PointNet hand encoder."""

    channels: list[int] = field(default_factory=lambda: [64, 128, 256, 1024])
    """Output channels of each shared point-wise layer; the last is the pooled feature width."""

    batch_norm: bool = True
    """BatchNorm after every layer (false: none)."""

    negative_slope: float = 0.1
    """LeakyReLU slope."""


@register("point_encoder", "pointnet", config=PointNetConfig)
class PointNetEncoder(nn.Module):
    """PointNet hand point-cloud encoder: (B, N, 3) -> (B, channels[-1]) by shared MLP + max pooling."""

    def __init__(self, cfg: PointNetConfig | None = None, in_channels: int = 3) -> None:
        super().__init__()
        cfg = cfg if cfg is not None else PointNetConfig()
        if not cfg.channels:
            raise ValueError("PointNetConfig.channels needs at least one layer")
        self.cfg = cfg
        dims = [in_channels, *cfg.channels]
        self.net = nn.Sequential(*(SharedMLP(a, b, cfg.batch_norm, cfg.negative_slope) for a, b in zip(dims[:-1], dims[1:])))
        self.out_dim: int = cfg.channels[-1]
        """Width of the pooled feature."""

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        """(B, N, 3) -> (B, out_dim)."""
        if points.ndim != 3 or points.shape[-1] != 3:
            raise ValueError(f"PointNet takes points of shape (B, N, 3), got {tuple(points.shape)}")
        return self.net(points.transpose(1, 2)).amax(dim=2)
