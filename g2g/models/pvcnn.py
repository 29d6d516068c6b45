"""PVCNN hand point-cloud encoder (Liu et al. 2019, "Point-Voxel CNN"), in plain torch.

Each point-voxel layer (``PVConv``) has two branches whose outputs are added:

- voxel branch: the layer's point features are averaged into an ``r^3`` grid (scatter-mean over the
  points that fall in a voxel; coordinates are normalised per cloud: centred on the mean and divided
  by twice the largest radius, so the cloud fills the grid), passed through 3-D convolutions
  (Conv3d + BatchNorm + LeakyReLU) and read back at every point by trilinear interpolation
  (``F.grid_sample``);
- point branch: a shared point-wise MLP (Conv1d with kernel 1) of the same features.

The paper's blocks (out_channels, layers, voxel resolution) are (64, 1, 32), (64, 2, 16), (128, 1, 16),
then a 1024-channel point MLP, then a point MLP [256, 128]. The output is the max over points of
the outputs of the PV blocks listed in ``pooled_blocks`` (default: the first, 64), of the 1024-channel
MLP and of each head layer: 64 + 1024 + 256 + 128 = 1472 at paper size, the input width of the
paper's latent MLP (Table: Encoder input 1472). Input features are the point coordinates themselves
(absolute, so that the encoding keeps where the hand is).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
import torch.nn.functional as F
from torch import nn

from g2g.config import ComponentConfig
from g2g.registry import register


@dataclass
class PVCNNConfig(ComponentConfig):
    """Sizes of the PVCNN hand encoder (defaults: the paper's)."""

    channels: list[int] = field(default_factory=lambda: [64, 64, 128])
    """Output channels of each point-voxel block."""

    layers: list[int] = field(default_factory=lambda: [1, 2, 1])
    """Point-voxel layers (PVConv) in each block."""

    resolutions: list[int] = field(default_factory=lambda: [32, 16, 16])
    """Voxel grid resolution r (r^3 voxels) of each block."""

    resolution_multiplier: float = 1.0
    """Scales every voxel resolution (PVCNN's voxel_resolution_multiplier)."""

    point_mlp: int = 1024
    """Channels of the point-wise MLP after the blocks."""

    head: list[int] = field(default_factory=lambda: [256, 128])
    """Point-wise MLP layers after the point MLP; each layer's output is max-pooled into the output."""

    pooled_blocks: list[int] = field(default_factory=lambda: [0])
    """Indices of the blocks whose (last layer's) output is max-pooled into the output too."""

    voxel_convs: int = 2
    """3-D convolutions in the voxel branch of each PVConv layer."""

    kernel_size: int = 3
    """Kernel size of the 3-D convolutions."""

    batch_norm: bool = True
    """BatchNorm after every convolution (false: none)."""

    negative_slope: float = 0.1
    """LeakyReLU slope."""


def normalised_voxel_coords(coords: torch.Tensor, resolution: int) -> torch.Tensor:
    """(B, 3, N) -> (B, 3, N) continuous grid coordinates in [0, r-1] (centred, scaled to fill the grid)."""
    c = coords - coords.mean(dim=2, keepdim=True)
    radius = c.norm(dim=1, keepdim=True).amax(dim=2, keepdim=True)
    c = c / (2.0 * radius + 1e-8) + 0.5
    return (c * resolution).clamp(0, resolution - 1)


def voxelize(features: torch.Tensor, grid_coords: torch.Tensor, resolution: int) -> torch.Tensor:
    """Scatter-mean of features (B, C, N) into (B, C, r, r, r) at the rounded grid coordinates (B, 3, N).

    Axis order of the grid: (x, y, z) = (dim 2, dim 3, dim 4). Empty voxels are zero.
    """
    B, C, N = features.shape
    r = resolution
    v = grid_coords.detach().round().long()
    flat = ((torch.arange(B, device=v.device)[:, None] * r + v[:, 0]) * r + v[:, 1]) * r + v[:, 2]  # (B, N)
    flat = flat.reshape(-1)
    src = features.permute(0, 2, 1).reshape(B * N, C)
    total = torch.zeros(B * r**3, C, device=features.device, dtype=features.dtype).index_add(0, flat, src)
    count = torch.zeros(B * r**3, device=features.device, dtype=features.dtype).index_add(
        0, flat, torch.ones(B * N, device=features.device, dtype=features.dtype)
    )
    mean = total / count.clamp_min(1)[:, None]
    return mean.reshape(B, r, r, r, C).permute(0, 4, 1, 2, 3).contiguous()


def devoxelize(grid: torch.Tensor, grid_coords: torch.Tensor) -> torch.Tensor:
    """Trilinear interpolation of grid (B, C, r, r, r) at grid coordinates (B, 3, N) in [0, r-1] -> (B, C, N)."""
    B, C, r = grid.shape[0], grid.shape[1], grid.shape[2]
    # grid_sample's last grid axis indexes (W, H, D) = (z, y, x); align_corners: -1 and 1 are voxel centres 0, r-1
    g = grid_coords.detach().flip(1) / max(r - 1, 1) * 2 - 1  # (B, 3, N) as (z, y, x)
    out = F.grid_sample(grid, g.permute(0, 2, 1)[:, None, None], mode="bilinear", align_corners=True)
    return out.reshape(B, C, -1)


def _norm(kind: str, channels: int, enabled: bool) -> nn.Module:
    if not enabled:
        return nn.Identity()
    return nn.BatchNorm1d(channels) if kind == "1d" else nn.BatchNorm3d(channels)


class SharedMLP(nn.Module):
    """Point-wise Conv1d (kernel 1) + BatchNorm + LeakyReLU over (B, C, N)."""

    def __init__(self, cin: int, cout: int, batch_norm: bool = True, slope: float = 0.1) -> None:
        super().__init__()
        self.net = nn.Sequential(nn.Conv1d(cin, cout, 1), _norm("1d", cout, batch_norm), nn.LeakyReLU(slope))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


class PVConv(nn.Module):
    """One point-voxel layer: voxel branch (scatter-mean, Conv3d, trilinear read-back) + point branch."""

    def __init__(self, cin: int, cout: int, resolution: int, convs: int = 2, kernel_size: int = 3,
                 batch_norm: bool = True, slope: float = 0.1) -> None:
        super().__init__()
        self.resolution = resolution
        layers: list[nn.Module] = []
        for i in range(convs):
            layers += [
                nn.Conv3d(cin if i == 0 else cout, cout, kernel_size, padding=kernel_size // 2),
                _norm("3d", cout, batch_norm),
                nn.LeakyReLU(slope),
            ]
        self.voxel = nn.Sequential(*layers)
        self.point = SharedMLP(cin, cout, batch_norm, slope)

    def forward(self, features: torch.Tensor, coords: torch.Tensor) -> torch.Tensor:
        """features (B, Cin, N), coords (B, 3, N) -> (B, Cout, N)."""
        gc = normalised_voxel_coords(coords, self.resolution)
        grid = self.voxel(voxelize(features, gc, self.resolution))
        return devoxelize(grid, gc) + self.point(features)


@register("point_encoder", "pvcnn", config=PVCNNConfig)
class PVCNNEncoder(nn.Module):
    """PVCNN hand point-cloud encoder: (B, N, 3) points -> (B, out_dim) max-pooled features (1472 at paper size)."""

    def __init__(self, cfg: PVCNNConfig | None = None, in_channels: int = 3) -> None:
        super().__init__()
        cfg = cfg if cfg is not None else PVCNNConfig()
        if not (len(cfg.channels) == len(cfg.layers) == len(cfg.resolutions)):
            raise ValueError("PVCNNConfig: channels, layers and resolutions need one entry per block")
        if any(not 0 <= i < len(cfg.channels) for i in cfg.pooled_blocks):
            raise ValueError(f"PVCNNConfig.pooled_blocks {cfg.pooled_blocks} must index the {len(cfg.channels)} blocks")
        self.cfg = cfg
        self.blocks = nn.ModuleList()
        cin = in_channels
        for cout, n, r in zip(cfg.channels, cfg.layers, cfg.resolutions):
            res = max(1, int(round(r * cfg.resolution_multiplier)))
            layers = []
            for _ in range(n):
                layers.append(PVConv(cin, cout, res, cfg.voxel_convs, cfg.kernel_size, cfg.batch_norm, cfg.negative_slope))
                cin = cout
            self.blocks.append(nn.ModuleList(layers))
        self.point_mlp = SharedMLP(cin, cfg.point_mlp, cfg.batch_norm, cfg.negative_slope)
        dims = [cfg.point_mlp, *cfg.head]
        self.head = nn.ModuleList(SharedMLP(a, b, cfg.batch_norm, cfg.negative_slope) for a, b in zip(dims[:-1], dims[1:]))
        self.out_dim: int = sum(cfg.channels[i] for i in cfg.pooled_blocks) + cfg.point_mlp + sum(cfg.head)
        """Width of the pooled feature (1472 at paper size)."""

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        """(B, N, 3) -> (B, out_dim)."""
        if points.ndim != 3 or points.shape[-1] != 3:
            raise ValueError(f"PVCNN takes points of shape (B, N, 3), got {tuple(points.shape)}")
        coords = points.transpose(1, 2)
        x = coords
        pooled = []
        for i, block in enumerate(self.blocks):
            for layer in block:
                x = layer(x, coords)
            if i in self.cfg.pooled_blocks:
                pooled.append(x.amax(dim=2))
        x = self.point_mlp(x)
        pooled.append(x.amax(dim=2))
        for layer in self.head:
            x = layer(x)
            pooled.append(x.amax(dim=2))
        return torch.cat(pooled, dim=1)
