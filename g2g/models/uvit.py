"""U-ViT bridge backbone (Bao et al. 2023, "All are Worth Words"), over grasp-translation tokens.

Tokens, in order: [time, hand latent, global object, M local object tokens, k contact anchors]
(1 + 1 + 1 + 512 + 5 = 520 at paper size). Each group has its own input projection and a learned
token-type embedding; local tokens and anchors carry their xyz (metres, times ``xyz_scale``) through
their projection. Time: sinusoidal embedding of ``t * time_scale`` (t in [0, 1], scale 1000) -> MLP.

Blocks: ``depth // 2`` in-blocks push their outputs, one mid block, ``depth // 2`` out-blocks pop them
as long skips (concatenate, then Linear(2D -> D)) -- 13 transformer blocks at depth 12, as in U-ViT.
Pre-norm by default (U-ViT), ``norm = "post"`` for the authors' variant. Attention is
``F.scaled_dot_product_attention`` with dropout ``attn_dropout`` in training only.

Output: the final hand token through ``num_outputs`` linear heads -> (B, num_outputs, Z); with 2
outputs one trunk gives v and s (the paper uses two separate networks: build two with 1 output).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch
import torch.nn.functional as F
from torch import nn
from torch.utils.checkpoint import checkpoint as recompute

from g2g.config import ComponentConfig
from g2g.models.condition import BridgeCondition
from g2g.models.layers import batch_times, sinusoidal_embedding
from g2g.registry import register
from g2g.relevance import relevant

TOKEN_TYPES = ("time", "hand", "object_global", "object_local", "anchor")


@dataclass
class UViTConfig(ComponentConfig):
    """U-ViT sizes (defaults: the paper's Table of U-ViT settings)."""

    depth: int = 12
    """Transformer depth: depth // 2 in-blocks, 1 mid block, depth // 2 out-blocks."""

    dim: int = 512
    """Token width D."""

    heads: int = 8
    """Attention heads (dim must divide by it)."""

    mlp_ratio: float = 4.0
    """MLP hidden width = mlp_ratio * dim."""

    attn_dropout: float = 0.1
    """Dropout on attention weights (training only)."""

    dropout: float = 0.0
    """Dropout after the attention projection and in the MLP."""

    time_scale: float = 1000.0
    """t in [0, 1] is multiplied by this before the sinusoidal embedding."""

    norm: Literal["pre", "post"] = "pre"
    """LayerNorm placement in each block: "pre" (U-ViT) or "post" (the authors' UViTContact)."""

    skips: bool = True
    """Long skips from in-blocks to out-blocks (false: a plain ViT of the same depth)."""

    qkv_bias: bool = False
    """Bias in the attention's qkv projection."""

    xyz_scale: float = 10.0
    """Anchor and local-token coordinates (metres) are multiplied by this before their projection."""

    checkpoint: bool = relevant(False, speed=True)
    """Activation checkpointing in training: keep only each block's input and recompute the block in the backward
    pass (torch.utils.checkpoint). Same gradients, about a third more compute, a fraction of the memory: the
    paper's batch of 512 at 520 tokens needs ~170 GB of activations without it (docs/PERFORMANCE.md, P4)."""


KV = tuple[torch.Tensor, torch.Tensor]


class Attention(nn.Module):
    """Multi-head self-attention through F.scaled_dot_product_attention; with ``kv`` the queries also attend to
    extra keys and values (the cached context of :mod:`g2g.models.uvit_cached`), or, when ``kv`` has an
    ``attend(q, k, v, dropout_p)`` method (:class:`g2g.models.uvit_shared.GroupKV`), that method attends."""

    def __init__(self, dim: int, heads: int, qkv_bias: bool, attn_dropout: float, dropout: float) -> None:
        super().__init__()
        if dim % heads:
            raise ValueError(f"U-ViT dim {dim} must divide by heads {heads}")
        self.heads = heads
        self.attn_dropout = attn_dropout
        self.qkv = nn.Linear(dim, 3 * dim, bias=qkv_bias)
        self.proj = nn.Linear(dim, dim)
        self.proj_drop = nn.Dropout(dropout)

    def kv(self, c: torch.Tensor) -> KV:
        """Keys and values (B, H, T_c, D/H) of tokens c (B, T_c, D), through this layer's projection."""
        B, T, D = c.shape
        w, b = self.qkv.weight[D:], None if self.qkv.bias is None else self.qkv.bias[D:]
        k, v = F.linear(c, w, b).reshape(B, T, 2, self.heads, D // self.heads).permute(2, 0, 3, 1, 4)
        return k, v

    def forward(self, x: torch.Tensor, kv: KV | None = None) -> torch.Tensor:
        B, T, D = x.shape
        q, k, v = self.qkv(x).reshape(B, T, 3, self.heads, D // self.heads).permute(2, 0, 3, 1, 4)
        p = self.attn_dropout if self.training else 0.0
        if kv is not None and hasattr(kv, "attend"):  # keys/values shared by groups of rows (uvit_shared)
            out = kv.attend(q, k, v, p)
        else:
            if kv is not None:
                k, v = torch.cat([k, kv[0]], dim=2), torch.cat([v, kv[1]], dim=2)
            out = F.scaled_dot_product_attention(q, k, v, dropout_p=p)
        return self.proj_drop(self.proj(out.transpose(1, 2).reshape(B, T, D)))


class Block(nn.Module):
    """Transformer block; with ``skip`` it first fuses a long-skip input: Linear(cat[x, skip]); with ``kv`` its
    attention also reads those keys and values (from :meth:`context_kv`)."""

    def __init__(self, cfg: UViTConfig, skip: bool = False) -> None:
        super().__init__()
        D = cfg.dim
        hidden = int(D * cfg.mlp_ratio)
        self.skip_linear = nn.Linear(2 * D, D) if skip else None
        self.norm1 = nn.LayerNorm(D)
        self.attn = Attention(D, cfg.heads, cfg.qkv_bias, cfg.attn_dropout, cfg.dropout)
        self.norm2 = nn.LayerNorm(D)
        self.mlp = nn.Sequential(nn.Linear(D, hidden), nn.GELU(), nn.Dropout(cfg.dropout), nn.Linear(hidden, D), nn.Dropout(cfg.dropout))
        self.pre_norm = cfg.norm == "pre"

    def context_kv(self, c: torch.Tensor) -> KV:
        """Keys and values of context tokens c as this block's attention sees them (normed first if pre-norm)."""
        return self.attn.kv(self.norm1(c) if self.pre_norm else c)

    def forward(self, x: torch.Tensor, skip: torch.Tensor | None = None, kv: KV | None = None) -> torch.Tensor:
        if self.skip_linear is not None:
            x = self.skip_linear(torch.cat([x, skip], dim=-1))
        if self.pre_norm:
            x = x + self.attn(self.norm1(x), kv)
            return x + self.mlp(self.norm2(x))
        x = self.norm1(x + self.attn(x, kv))
        return self.norm2(x + self.mlp(x))


def run_block(blk: Block, x: torch.Tensor, skip: torch.Tensor | None = None, kv: KV | None = None,
              checkpoint: bool = False) -> torch.Tensor:
    """blk(x, skip, kv), under activation checkpointing when asked and gradients are being recorded."""
    if checkpoint and torch.is_grad_enabled() and blk.training:
        return recompute(blk, x, skip, kv, use_reentrant=False)
    return blk(x, skip, kv)


class TokenInputs(nn.Module):
    """The U-ViTs' input projections, type embeddings and output heads (shared by :class:`UViT` and the cached
    variant): a subclass builds its blocks between :meth:`__init__` and :meth:`finish`."""

    def __init__(self, cfg: UViTConfig, latent_dim: int, object_global_dim: int, object_local_dim: int,
                 num_anchors: int = 5, num_outputs: int = 1) -> None:
        super().__init__()
        if object_local_dim < 3:
            raise ValueError("object_local_dim counts the xyz channels: it must be at least 3")
        self.cfg = cfg
        self.latent_dim, self.num_anchors, self.num_outputs = latent_dim, num_anchors, num_outputs
        self.object_global_dim, self.object_local_dim = object_global_dim, object_local_dim
        D = cfg.dim
        self.time_embed = nn.Sequential(nn.Linear(D, 4 * D), nn.SiLU(), nn.Linear(4 * D, D))
        self.hand_in = nn.Linear(latent_dim, D)
        self.global_in = nn.Linear(object_global_dim, D)
        self.local_in = nn.Linear(object_local_dim, D)
        self.anchor_in = nn.Linear(3, D)
        self.type_embed = nn.Parameter(torch.zeros(len(TOKEN_TYPES), D))

    def finish(self) -> None:
        """Final norm and heads, then the weight initialisation (after the subclass's blocks)."""
        self.norm = nn.LayerNorm(self.cfg.dim)
        self.heads = nn.ModuleList(nn.Linear(self.cfg.dim, self.latent_dim) for _ in range(self.num_outputs))
        self.apply(_init_weights)
        nn.init.trunc_normal_(self.type_embed, std=0.02)

    def step_tokens(self, t: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """The step-dependent tokens [time, hand] (B, 2, D)."""
        t = batch_times(t, z.shape[0], z.device)
        te = self.time_embed(sinusoidal_embedding(t * self.cfg.time_scale, self.cfg.dim).to(z.dtype))
        return torch.stack([te + self.type_embed[0], self.hand_in(z) + self.type_embed[1]], dim=1)

    def condition_tokens(self, cond: BridgeCondition) -> torch.Tensor:
        """The condition tokens [global object, M local object, k anchors] (B, 1 + M + k, D)."""
        return torch.cat([self.object_tokens(cond.object_global, cond.object_local), self.anchor_tokens(cond.anchors)], 1)

    def object_tokens(self, object_global: torch.Tensor, object_local: torch.Tensor) -> torch.Tensor:
        """[global object, M local object] tokens (B, 1 + M, D) of (B, Dg) and (B, M, Dl) object features."""
        s = self.cfg.xyz_scale
        local = torch.cat([object_local[..., :3] * s, object_local[..., 3:]], dim=-1)
        return torch.cat([self.global_in(object_global)[:, None] + self.type_embed[2],
                          self.local_in(local) + self.type_embed[3]], dim=1)

    def anchor_tokens(self, anchors: torch.Tensor) -> torch.Tensor:
        """Contact-anchor tokens (B, k, D) of (B, k, 3) anchors (metres)."""
        if anchors.shape[1:] != (self.num_anchors, 3):
            raise ValueError(f"U-ViT built for {self.num_anchors} anchors (B, k, 3), got {tuple(anchors.shape)}")
        return self.anchor_in(anchors * self.cfg.xyz_scale) + self.type_embed[4]

    def readout(self, hand_token: torch.Tensor) -> torch.Tensor:
        """(B, D) final hand token -> (B, num_outputs, Z)."""
        h = self.norm(hand_token)
        return torch.stack([head(h) for head in self.heads], dim=1)


@register("bridge_net", "uvit", config=UViTConfig)
class UViT(TokenInputs):
    """U-ViT over [time, hand latent, global object, local object tokens, anchors]: forward(t, z, cond) -> (B, num_outputs, Z)."""

    def __init__(self, cfg: UViTConfig, latent_dim: int, object_global_dim: int, object_local_dim: int,
                 num_anchors: int = 5, num_outputs: int = 1) -> None:
        super().__init__(cfg, latent_dim, object_global_dim, object_local_dim, num_anchors, num_outputs)
        self.in_blocks = nn.ModuleList(Block(cfg) for _ in range(cfg.depth // 2))
        self.mid_block = Block(cfg)
        self.out_blocks = nn.ModuleList(Block(cfg, skip=cfg.skips) for _ in range(cfg.depth // 2))
        self.finish()

    def num_tokens(self, num_local: int) -> int:
        """Sequence length for ``num_local`` local object tokens: 1 + 1 + 1 + M + k."""
        return 3 + num_local + self.num_anchors

    def tokens(self, t: torch.Tensor, z: torch.Tensor, cond: BridgeCondition) -> torch.Tensor:
        """The embedded input sequence (B, num_tokens(M), D)."""
        return torch.cat([self.step_tokens(t, z), self.condition_tokens(cond)], dim=1)

    def forward(self, t: torch.Tensor, z: torch.Tensor, cond: BridgeCondition) -> torch.Tensor:
        """t (B,) in [0, 1] (or a scalar), z (B, Z), cond -> (B, num_outputs, Z) read from the hand token."""
        x = self.tokens(t, z, cond)
        ckpt = self.cfg.checkpoint
        skips = []
        for blk in self.in_blocks:
            x = run_block(blk, x, checkpoint=ckpt)
            skips.append(x)
        x = run_block(self.mid_block, x, checkpoint=ckpt)
        for blk in self.out_blocks:
            x = run_block(blk, x, skips.pop() if self.cfg.skips else None, checkpoint=ckpt)
        return self.readout(x[:, 1])


def _init_weights(m: nn.Module) -> None:
    if isinstance(m, nn.Linear):
        nn.init.trunc_normal_(m.weight, std=0.02)
        if m.bias is not None:
            nn.init.zeros_(m.bias)
    elif isinstance(m, nn.LayerNorm):
        nn.init.ones_(m.weight)
        nn.init.zeros_(m.bias)
