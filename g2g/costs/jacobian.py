"""Jacobian manipulability cost: ||m_s - m_t||^2 on m = max_j |J_j| (paper Sec. 3.3, appendix).

Normalisation (two independent knobs):

* ``descriptor_scale`` rescales each component of m before the distance: ``"batch_max"`` divides it by its
  largest |m_k| over the source and target rows of this matrix (translation and rotation components then
  weigh alike); ``"fixed"`` divides by ``fixed_scale`` (a per-dataset scale, e.g. from
  :meth:`JacobianCost.fit_scale`); ``"none"`` leaves m as is.
* ``normalise`` (common to all costs) divides the resulting matrix; its default here is ``"max"``, which is
  what the authors do (``M = cdist(m_s, m_t)**2; M /= M.max()``, on the first 3 entries).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, Sequence

import torch

from g2g.costs.base import CostConfig, OTCost, sq_dists
from g2g.costs.batch import Descriptor, GraspBatch
from g2g.registry import register


@dataclass
class JacobianCostConfig(CostConfig):
    """Squared distance between (rescaled) manipulability descriptors m (6,)."""

    normalise: Literal["none", "max", "mean"] = "max"
    """Divide the cost matrix by its largest ('max', the authors' choice) or mean finite entry, or not."""
    components: list[int] = field(default_factory=lambda: [0, 1, 2, 3, 4, 5])
    """Which entries of m enter the distance (paper: all 6; the authors' code: the first 3, translation)."""
    descriptor_scale: Literal["none", "batch_max", "fixed"] = "none"
    """Per-component rescaling of m: by its max over this matrix's rows ('batch_max'), by fixed_scale, or none."""
    fixed_scale: list[float] = field(default_factory=list)
    """Per-component divisors for descriptor_scale='fixed' (one per entry of components)."""


@register("cost", "jacobian", config=JacobianCostConfig)
class JacobianCost(OTCost):
    """Squared distance between Jacobian manipulability descriptors m = max_j |J_j|."""

    Config = JacobianCostConfig

    def descriptor(self, grasps: GraspBatch) -> Descriptor:
        """{'m': (B, 6)} from GraspBatch.manipulability, else g2g.grasp.jacobian.manipulability (warp; uses
        GraspBatch.contacts when given)."""
        m = grasps.manipulability
        if m is None:
            m = _compute_manipulability(grasps)
        return {"m": m.reshape(m.shape[0], -1)}

    def _select(self, m: torch.Tensor) -> torch.Tensor:
        return m[:, torch.as_tensor(self.cfg.components, dtype=torch.long, device=m.device)]

    def pairwise(self, src: Descriptor, tgt: Descriptor) -> torch.Tensor:
        ms = self._select(src["m"])
        mt = self._select(tgt["m"].to(ms.device, ms.dtype))
        how = self.cfg.descriptor_scale
        if how == "batch_max":
            scale = torch.cat([ms, mt], 0).abs().amax(0).clamp_min(1e-12)
            ms, mt = ms / scale, mt / scale
        elif how == "fixed":
            if len(self.cfg.fixed_scale) != ms.shape[1]:
                raise ValueError(f"jacobian cost: fixed_scale needs {ms.shape[1]} entries, got {len(self.cfg.fixed_scale)}")
            scale = torch.as_tensor(self.cfg.fixed_scale, dtype=ms.dtype, device=ms.device)
            ms, mt = ms / scale, mt / scale
        return sq_dists(ms, mt)

    def fit_scale(self, descs: Sequence[Descriptor]) -> list[float]:
        """Per-component max |m| over whole descriptor sets (source and target), for descriptor_scale='fixed'."""
        allm = torch.cat([self._select(d["m"].cpu().double()) for d in descs], 0)
        return [float(v) for v in allm.abs().amax(0).clamp_min(1e-12)]


def _compute_manipulability(grasps: GraspBatch) -> torch.Tensor:
    try:
        from g2g.grasp import jacobian as jac  # noqa: PLC0415  (guarded: its except names what is missing)
    except ImportError as err:
        raise ValueError("the jacobian cost needs GraspBatch.manipulability (g2g.grasp.jacobian is not available: "
                         f"{err})") from None
    if grasps.hand is None or grasps.obj is None or grasps.g is None:
        raise ValueError("the jacobian cost needs GraspBatch.manipulability, or hand + obj + g to compute it")
    m = jac.manipulability(grasps.hand, grasps.obj, grasps.g, contacts=grasps.contacts)
    return torch.as_tensor(m, dtype=torch.float32)
