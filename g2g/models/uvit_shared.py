"""Object-shared U-ViT: the object's tokens are encoded once per distinct object in a batch, not once per
sample (nor once per step).

Why: the condition of the cached U-ViT (:mod:`g2g.models.uvit_cached`) is [global object, 512 local object
tokens, 5 anchors], and the anchors come from each source grasp, so its context stream still runs once per
*sample*: a training batch of 512 grasps of 8 objects pays for 512 copies of 518 tokens, as the paper's U-ViT
does. Here the context stream holds only the object's 1 + M tokens, identical for every grasp of an object:
it runs once per distinct object (8 in that batch, 1 when sampling one object), and the per-sample query
stream carries [time, hand, k anchors] (7 tokens), attending to themselves and to their object's keys and
values. Per sample that is 7 tokens through 13 blocks instead of 520 (training and sampling alike).

Samples share an object when their object rows (global and local features) are bitwise equal to the
previous row's: what :func:`g2g.method.coupling.object_condition` produces (one object's tokens expanded over
its grasps, objects one after another). Rows that differ (one cloud per sample, e.g. depth views) each get
their own context: the same result, no saving. Gradients are the same as without sharing (the shared rows
are copies of one computation). Same constructor, config and outputs as the other U-ViTs
(``backbone = {name = "uvit_shared", ...}``); a different network from both, so it is trained as its own.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import torch

from g2g.models.condition import BridgeCondition
from g2g.models.uvit import KV, UViTConfig, run_block
from g2g.models.uvit_cached import CachedUViT
from g2g.registry import register


@dataclass
class SharedUViTConfig(UViTConfig):
    """U-ViT sizes for both streams (defaults: the paper's 12 x 512, 8 heads)."""


def distinct_objects(object_global: torch.Tensor, object_local: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(first, which): the first row of each run of identical object rows, and per row the index of its run.

    A row joins the previous row's run when its global and local object features are bitwise equal to it."""
    B = object_global.shape[0]
    if B == 0:
        empty = torch.zeros(0, dtype=torch.long, device=object_global.device)
        return empty, empty
    same = (object_global[1:] == object_global[:-1]).all(-1) & (object_local[1:] == object_local[:-1]).flatten(1).all(-1)
    which = torch.cat([same.new_zeros(1, dtype=torch.long), (~same).long().cumsum(0)])
    first = torch.cat([same.new_ones(1), ~same]).nonzero().flatten()
    return first, which


@dataclass
class GroupKV:
    """Keys and values (U, H, C, d) of U objects, each shared by ``group`` consecutive rows of the batch.

    ``attend`` computes softmax attention of every row's queries over [its own keys; its object's keys] without a
    per-row copy of the object's keys and values (the copy is what bounds the training step: 2 x B x H x C x d
    per block): the object part is one batched product per object, and the two parts are joined through
    one softmax over both."""

    k: torch.Tensor
    v: torch.Tensor
    group: int

    def attend(self, q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, dropout_p: float = 0.0) -> torch.Tensor:
        """q, k, v (B, H, T, d) of the rows' own tokens -> (B, H, T, d)."""
        B, H, T, d = q.shape
        U, n = self.k.shape[0], self.group
        scale = d ** -0.5
        qg = q.reshape(U, n, H, T, d)
        s_obj = torch.einsum("unhtd,uhcd->unhtc", qg, self.k).reshape(B, H, T, -1) * scale
        s_own = (q @ k.transpose(-1, -2)) * scale
        w = torch.softmax(torch.cat([s_own, s_obj], dim=-1), dim=-1)
        if dropout_p > 0:
            w = torch.nn.functional.dropout(w, dropout_p)
        w_own, w_obj = w[..., :T], w[..., T:]
        out_obj = torch.einsum("unhtc,uhcd->unhtd", w_obj.reshape(U, n, H, T, -1), self.v).reshape(B, H, T, d)
        return w_own @ v + out_obj


def _group_size(first: torch.Tensor, which: torch.Tensor) -> int:
    """Rows per object when every object has the same number of consecutive rows (training batches, one object
    per sampling call), else 0."""
    B, U = which.shape[0], first.shape[0]
    if U and B % U == 0 and torch.equal(first, torch.arange(0, B, B // U, device=first.device)):
        return B // U
    return 0


def _per_row(kv: KV, which: torch.Tensor, group: int) -> KV | GroupKV:
    """Per-object keys and values (U, H, C, d) as the query blocks read them: a GroupKV for equal groups, else a
    copy per row."""
    if group:
        return GroupKV(kv[0], kv[1], group)
    return kv[0][which], kv[1][which]


@register("bridge_net", "uvit_shared", config=SharedUViTConfig)
class SharedUViT(CachedUViT):
    """U-ViT whose object tokens form a context stream run once per distinct object: forward(t, z, cond) ->
    (B, num_outputs, Z). The blocks are the cached U-ViT's; only what goes into each stream differs."""

    def context(self, cond: BridgeCondition) -> list[KV]:
        """Per query block, the keys and values (B, H, 1 + M, d) of each sample's object, computed per object."""
        first, which = distinct_objects(cond.object_global, cond.object_local)
        group = _group_size(first, which)
        c = self.object_tokens(cond.object_global[first], cond.object_local[first])
        kvs = []
        for ctx_block, q_block in zip(self.context_blocks, self._query_blocks()):
            c = run_block(ctx_block, c, checkpoint=self.cfg.checkpoint)
            kvs.append(_per_row(q_block.context_kv(c), which, group))
        return kvs

    def forward(self, t: torch.Tensor, z: torch.Tensor, cond: BridgeCondition) -> torch.Tensor:
        """t (B,) in [0, 1] (or a scalar), z (B, Z), cond -> (B, num_outputs, Z) read from the hand token."""
        return self.bind(cond)(t, z)

    def bind(self, cond: BridgeCondition) -> Callable[[torch.Tensor, torch.Tensor], torch.Tensor]:
        """f(t, z) = forward(t, z, cond), with the object stream and the anchor tokens computed once, here."""
        kvs, anchors = self.context(cond), self.anchor_tokens(cond.anchors)
        return lambda t, z: self.run_query(torch.cat([self.step_tokens(t, z), anchors], dim=1), kvs)
