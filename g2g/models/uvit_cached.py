"""Cached-context U-ViT: the paper's tokens, but the object and anchor tokens never see the step.

Why: in the paper's U-ViT every token attends to every other, so the 518 condition tokens (global object,
512 local object tokens, 5 anchors) are recomputed at each of the 100 sampling steps although they do not
change. Here they run through their own stack of blocks once per sampling call (the *context stream*), and
only the two step-dependent tokens (time, hand latent) go through the per-step *query stream*. Query block
l attends over [its own 2 tokens; context tokens of layer l], the context's keys and values projected once
and cached. Per step that is 2 tokens through the MLPs instead of 520, and 2 x 520 attention scores
instead of 520 x 520.

Training calls ``forward`` (context recomputed every call, gradients through both streams); samplers call
``bind(cond)``, which runs the context stream once and returns ``f(t, z)`` that reuses its keys and values.
Same constructor and output as :class:`g2g.models.uvit.UViT` (``backbone = {name = "uvit_cached", ...}``),
same config fields.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import torch
from torch import nn

from g2g.models.condition import BridgeCondition
from g2g.models.uvit import KV, Block, TokenInputs, UViTConfig, run_block
from g2g.registry import register


@dataclass
class CachedUViTConfig(UViTConfig):
    """U-ViT sizes for both streams (defaults: the paper's 12 x 512, 8 heads)."""


@register("bridge_net", "uvit_cached", config=CachedUViTConfig)
class CachedUViT(TokenInputs):
    """U-ViT whose condition tokens form a step-independent context stream: forward(t, z, cond) -> (B, num_outputs, Z)."""

    def __init__(self, cfg: UViTConfig, latent_dim: int, object_global_dim: int, object_local_dim: int,
                 num_anchors: int = 5, num_outputs: int = 1) -> None:
        super().__init__(cfg, latent_dim, object_global_dim, object_local_dim, num_anchors, num_outputs)
        half = cfg.depth // 2
        # context stream: a plain stack (no step input), one output per query block
        self.context_blocks = nn.ModuleList(Block(cfg) for _ in range(2 * half + 1))
        # query stream: the same blocks, whose attention also reads the context's cached keys/values
        self.in_blocks = nn.ModuleList(Block(cfg) for _ in range(half))
        self.mid_block = Block(cfg)
        self.out_blocks = nn.ModuleList(Block(cfg, skip=cfg.skips) for _ in range(half))
        self.finish()

    def _query_blocks(self) -> list[Block]:
        return [*self.in_blocks, self.mid_block, *self.out_blocks]

    def context(self, cond: BridgeCondition) -> list[KV]:
        """Per query block, the context's cached (keys, values): the whole cost that does not depend on the step."""
        c = self.condition_tokens(cond)
        kvs = []
        for ctx_block, q_block in zip(self.context_blocks, self._query_blocks()):
            c = run_block(ctx_block, c, checkpoint=self.cfg.checkpoint)
            kvs.append(q_block.context_kv(c))
        return kvs

    def query(self, t: torch.Tensor, z: torch.Tensor, kvs: list[KV]) -> torch.Tensor:
        """The per-step part: time and hand tokens through the query stream -> (B, num_outputs, Z)."""
        return self.run_query(self.step_tokens(t, z), kvs)

    def run_query(self, x: torch.Tensor, kvs: list[KV]) -> torch.Tensor:
        """Query tokens x (B, T_q, D; the hand token second) through the query stream -> (B, num_outputs, Z)."""
        half, ckpt = len(self.in_blocks), self.cfg.checkpoint
        skips = []
        for i, blk in enumerate(self.in_blocks):
            x = run_block(blk, x, kv=kvs[i], checkpoint=ckpt)
            skips.append(x)
        x = run_block(self.mid_block, x, kv=kvs[half], checkpoint=ckpt)
        for i, blk in enumerate(self.out_blocks):
            x = run_block(blk, x, skips.pop() if self.cfg.skips else None, kv=kvs[half + 1 + i], checkpoint=ckpt)
        return self.readout(x[:, 1])

    def forward(self, t: torch.Tensor, z: torch.Tensor, cond: BridgeCondition) -> torch.Tensor:
        """t (B,) in [0, 1] (or a scalar), z (B, Z), cond -> (B, num_outputs, Z) read from the hand token."""
        return self.query(t, z, self.context(cond))

    def bind(self, cond: BridgeCondition) -> Callable[[torch.Tensor, torch.Tensor], torch.Tensor]:
        """f(t, z) = forward(t, z, cond), with the context stream run once, here."""
        kvs = self.context(cond)
        return lambda t, z: self.query(t, z, kvs)
