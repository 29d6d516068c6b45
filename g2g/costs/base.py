"""OTCost: the base class of OT ground costs (registry kind "cost").

A cost splits into two steps so that expensive per-grasp work happens once per dataset grasp:

* ``descriptor(grasps: GraspBatch) -> dict[str, Tensor]`` — per-grasp features (leading dim = number of
  grasps, variable-size things padded). Cache it; cut minibatches with ``index_descriptor``.
* ``matrix(src_desc, tgt_desc) -> Tensor (Bs, Bt)`` — pairwise costs, batched on the device of its inputs.
  ``matrix`` = ``pairwise`` (the raw cost, what a subclass implements) followed by the configured
  normalisation (``normalise = "none" | "max" | "mean"``, over the finite entries).

A subclass implements ``descriptor`` and ``pairwise`` and registers itself::

    @register("cost", "mycost", config=MyCostConfig)
    class MyCost(OTCost):
        ...
"""

from __future__ import annotations

import math

import hashlib
import json
from dataclasses import dataclass
from typing import Any, Literal

import torch

from g2g.config import ComponentConfig, to_dict
from g2g.costs.batch import Descriptor, GraspBatch, concat_descriptors

__all__ = ["OTCost", "CostConfig", "normalise_matrix", "sq_dists"]


@dataclass
class CostConfig(ComponentConfig):
    """Fields every built-in cost has."""

    normalise: Literal["none", "max", "mean"] = "none"
    """Divide the cost matrix by its largest ('max') or mean ('mean') finite entry, or not ('none')."""


def normalise_matrix(M: torch.Tensor, how: str) -> torch.Tensor:
    """``M`` divided by the max or mean of its finite entries ('none', an empty or all-zero M: unchanged)."""
    if how not in ("none", "max", "mean"):
        raise ValueError(f"normalise must be 'none', 'max' or 'mean', got {how!r}")
    if how == "none" or M.numel() == 0:
        return M
    # without host reads (no sync on CUDA): masked reductions and a select instead of branches
    finite = torch.isfinite(M)
    if how == "max":
        scale = torch.where(finite, M, torch.full_like(M, -math.inf)).amax()
    else:
        scale = torch.where(finite, M, torch.zeros_like(M)).sum() / finite.sum().clamp_min(1)
    ok = finite.any() & (scale > 0)
    return torch.where(ok, M / torch.where(ok, scale, torch.ones_like(scale)), M)


def sq_dists(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Squared Euclidean distances (..., N, D), (..., M, D) -> (..., N, M), by matrix product.

    Both sets are centred on their joint mean first (less cancellation); results are clamped at 0.
    """
    c = torch.cat([x.reshape(-1, x.shape[-1]), y.reshape(-1, y.shape[-1])], 0).mean(0)
    x = x - c
    y = y - c
    xx = (x * x).sum(-1, keepdim=True)
    yy = (y * y).sum(-1, keepdim=True).transpose(-1, -2)
    return (xx + yy - 2.0 * (x @ y.transpose(-1, -2))).clamp_min_(0)


class OTCost:
    """Base of OT ground costs: per-grasp ``descriptor`` (cached) and batched ``matrix`` (per minibatch)."""

    Config: type = CostConfig

    def __init__(self, cfg: Any = None, **kwargs: Any) -> None:
        self.cfg = cfg if cfg is not None else self.Config()

    # ------------------------------------------------------------------ to implement
    def descriptor(self, grasps: GraspBatch) -> Descriptor:
        """Per-grasp features of ``grasps`` as a dict of tensors with leading dim len(grasps)."""
        raise NotImplementedError

    def pairwise(self, src: Descriptor, tgt: Descriptor) -> torch.Tensor:
        """Raw (Bs, Bt) costs between two descriptor dicts (before normalisation)."""
        raise NotImplementedError

    # ------------------------------------------------------------------ provided
    def matrix(self, src: Descriptor, tgt: Descriptor) -> torch.Tensor:
        """(Bs, Bt) cost matrix on the inputs' device: ``pairwise`` then the configured normalisation."""
        M = self.pairwise(src, tgt)
        return normalise_matrix(M, getattr(self.cfg, "normalise", "none"))

    def describe_all(self, grasps: GraspBatch, chunk_size: int = 1024) -> Descriptor:
        """``descriptor`` over a large grasp set, ``chunk_size`` grasps at a time, concatenated."""
        n = len(grasps)
        if n <= chunk_size:
            return self.descriptor(grasps)
        parts = [self.descriptor(grasps.subset(slice(s, min(n, s + chunk_size)))) for s in range(0, n, chunk_size)]
        return concat_descriptors(parts)

    def descriptor_key(self) -> str:
        """A short hash of the cost's name and config: a cache key for stored descriptors."""
        try:
            data = to_dict(self.cfg)
        except TypeError:
            data = repr(self.cfg)
        text = json.dumps([type(self).__module__, type(self).__qualname__, data], sort_keys=True, default=str)
        return hashlib.sha1(text.encode()).hexdigest()[:16]

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.cfg!r})"
