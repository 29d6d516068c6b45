"""U-ViT (Bao et al. 2023) over [time, hand latent, global object, M local object tokens, k anchors]: the paper's
v_θ / s_θ backbone (registry kind 'backbone', name 'uvit').

Every input kind has its own linear projection and a learned token embedding; time is a sinusoidal embedding of
t · time_scale passed through an MLP. depth//2 in-blocks push their outputs, a mid block follows, and depth//2
out-blocks pop them as long skips (concatenate, then Linear(2D → D)). The output is read from the hand token.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import torch
import torch.nn.functional as F
from torch import nn

from g2g.config import ComponentConfig
from g2g.registry import register


@dataclass
class UViTConfig(ComponentConfig):
    """U-ViT sizes (defaults: the paper's Table 9)."""

    depth: int = 12
    """Transformer blocks (in-blocks + mid + out-blocks; even depth gives depth//2 long skips)."""
    dim: int = 512
    """Token width D."""
    heads: int = 8
    """Attention heads."""
    mlp_ratio: float = 4.0
    """MLP hidden width = mlp_ratio x D."""
    attn_drop: float = 0.1
    """Dropout on attention weights during training."""
    drop: float = 0.0
    """Dropout after attention and MLP projections."""
    time_scale: float = 1000.0
    """t in [0, 1] is multiplied by this before the sinusoidal embedding."""
    norm: Literal["pre", "post"] = "pre"
    """LayerNorm before each sub-layer (U-ViT) or after the residual (the authors' UViTContact)."""
    skip: bool = True
    """Long skip connections from in-blocks to out-blocks."""
    position_scale: float = 10.0
    """Anchors and local-token centres (metres) are multiplied by this before their projections (~unit scale)."""

    def __post_init__(self) -> None:
        if self.depth < 1 or self.dim < 1 or self.heads < 1 or self.dim % self.heads:
            raise ValueError(f"uvit needs depth >= 1 and dim divisible by heads, got depth={self.depth}, "
                             f"dim={self.dim}, heads={self.heads}")


def timestep_embedding(t: torch.Tensor, dim: int, max_period: float = 10000.0) -> torch.Tensor:
    """(B,) -> (B, dim) sinusoidal embedding (cos, sin halves)."""
    half = dim // 2
    freqs = torch.exp(-math.log(max_period) * torch.arange(half, device=t.device, dtype=torch.float32) / half)
    args = t.float()[:, None] * freqs[None]
    emb = torch.cat([torch.cos(args), torch.sin(args)], -1)
    return F.pad(emb, (0, dim % 2))


def scale_positions(local: torch.Tensor, scale: float) -> torch.Tensor:
    """Local tokens with their leading xyz multiplied by ``scale`` (features untouched)."""
    return torch.cat([local[..., :3] * scale, local[..., 3:]], -1)


class Attention(nn.Module):
    def __init__(self, dim: int, heads: int, attn_drop: float, drop: float) -> None:
        super().__init__()
        self.heads, self.attn_drop = heads, attn_drop
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)
        self.proj_drop = nn.Dropout(drop)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        B, N, D = x.shape
        q, k, v = self.qkv(x).reshape(B, N, 3, self.heads, D // self.heads).permute(2, 0, 3, 1, 4)
        out = F.scaled_dot_product_attention(q, k, v, dropout_p=self.attn_drop if self.training else 0.0)
        return self.proj_drop(self.proj(out.transpose(1, 2).reshape(B, N, D)))


class Block(nn.Module):
    """Self-attention + MLP, pre- or post-norm, with an optional long-skip input."""

    def __init__(self, cfg: UViTConfig, skip: bool) -> None:
        super().__init__()
        D = cfg.dim
        self.pre = cfg.norm == "pre"
        self.norm1, self.norm2 = nn.LayerNorm(D), nn.LayerNorm(D)
        self.attn = Attention(D, cfg.heads, cfg.attn_drop, cfg.drop)
        hidden = int(D * cfg.mlp_ratio)
        self.mlp = nn.Sequential(nn.Linear(D, hidden), nn.GELU(), nn.Linear(hidden, D), nn.Dropout(cfg.drop))
        self.skip_linear = nn.Linear(2 * D, D) if skip else None

    def forward(self, x: torch.Tensor, skip: torch.Tensor | None = None) -> torch.Tensor:
        if self.skip_linear is not None and skip is not None:
            x = self.skip_linear(torch.cat([x, skip], -1))
        if self.pre:
            x = x + self.attn(self.norm1(x))
            return x + self.mlp(self.norm2(x))
        x = self.norm1(x + self.attn(x))
        return self.norm2(x + self.mlp(x))


@register("backbone", "uvit", config=UViTConfig)
class UViT(nn.Module):
    """U-ViT bridge network: (t, z, condition) -> (B, num_outputs, Z), read from the hand token."""

    def __init__(self, cfg: UViTConfig, latent_dim: int, object_global_dim: int, object_local_dim: int,
                 num_anchors: int = 5, num_outputs: int = 1) -> None:
        super().__init__()
        self.cfg, self.latent_dim, self.num_outputs = cfg, latent_dim, num_outputs
        D = cfg.dim
        self.time_mlp = nn.Sequential(nn.Linear(D, 4 * D), nn.SiLU(), nn.Linear(4 * D, D))
        self.hand_in = nn.Linear(latent_dim, D)
        self.global_in = nn.Linear(object_global_dim, D)
        self.local_in = nn.Linear(object_local_dim, D)
        self.anchor_in = nn.Linear(3, D)
        # token-type embeddings: time, hand, global, local, anchor; anchors also get a per-slot embedding
        self.type_embed = nn.Parameter(torch.zeros(5, D))
        self.anchor_embed = nn.Parameter(torch.zeros(num_anchors, D))
        nn.init.trunc_normal_(self.type_embed, std=0.02)
        nn.init.trunc_normal_(self.anchor_embed, std=0.02)
        half = cfg.depth // 2
        self.in_blocks = nn.ModuleList([Block(cfg, skip=False) for _ in range(half)])
        self.mid_block = Block(cfg, skip=False) if cfg.depth % 2 else None
        self.out_blocks = nn.ModuleList([Block(cfg, skip=cfg.skip) for _ in range(half)])
        self.norm = nn.LayerNorm(D)
        self.head = nn.Linear(D, latent_dim * num_outputs)
        nn.init.zeros_(self.head.weight)
        nn.init.zeros_(self.head.bias)

    def num_tokens(self, num_local: int, num_anchors: int) -> int:
        return 3 + num_local + num_anchors

    def tokens(self, t: torch.Tensor, z: torch.Tensor, cond: Any) -> torch.Tensor:
        """(B, 3 + M + k, D) input tokens."""
        B = z.shape[0]
        te = self.time_mlp(timestep_embedding(t.reshape(-1).expand(B) * self.cfg.time_scale, self.cfg.dim).to(z.dtype))
        e = self.type_embed
        parts = [
            (te + e[0])[:, None],
            (self.hand_in(z) + e[1])[:, None],
            (self.global_in(cond.object_global.to(z.dtype)) + e[2])[:, None],
            self.local_in(scale_positions(cond.object_local.to(z.dtype), self.cfg.position_scale)) + e[3],
            self.anchor_in(cond.anchors.to(z.dtype) * self.cfg.position_scale) + e[4]
            + self.anchor_embed[: cond.anchors.shape[1]],
        ]
        return torch.cat(parts, 1)

    def forward(self, t: torch.Tensor, z: torch.Tensor, cond: Any) -> torch.Tensor:
        x = self.tokens(t, z, cond)
        skips = []
        for blk in self.in_blocks:
            x = blk(x)
            skips.append(x)
        if self.mid_block is not None:
            x = self.mid_block(x)
        for blk in self.out_blocks:
            x = blk(x, skips.pop() if self.cfg.skip else None)
        out = self.head(self.norm(x[:, 1]))  # the hand token
        return out.reshape(z.shape[0], self.num_outputs, self.latent_dim)
