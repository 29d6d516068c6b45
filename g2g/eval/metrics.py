"""Evaluation metrics of grasp translation (registry kind "metric").

Each metric is a class built from its Config (``g2g.registry.build("metric", cfg)``) and
called with its own keyword inputs; it returns a :class:`MetricResult`:

=================  ===========================================================  ======
name               inputs                                                        unit
=================  ===========================================================  ======
success_rate       records: physics records (dicts or objects with ``success``)  %
diversity          joints (N, dof); revolute (dof,) bool; groups (N,) optional    rad
gwh_iou_6d         source_hulls, target_hulls: paired 6-D WrenchHull lists        %
contact_alignment  source_maps, target_maps: paired (n_i, 3) contact maps (m)     cm^2
seconds_per_grasp  seconds: float or list; num_grasps: int or list                s
=================  ===========================================================  ======

Conventions (the paper's, with the authors' code where the paper is silent):

* diversity: std of each revolute joint over the generated grasps (ddof 0, pooled over
  objects as in the authors' ``sample.py``), averaged over joints;
* 6-D GWH IoU: :func:`g2g.grasp.iou.iou_uniform` per (source, translation) pair; pairs
  where either hull is degenerate are left out (the authors drop grasps without a hull)
  unless ``degenerate = "zero"``; ``stderr`` is the Monte-Carlo error of the mean;
* contact alignment: mean over pairs of the squared-distance Chamfer between the two
  contact maps, ``mean_x min_y |x-y|^2 + mean_y min_x |x-y|^2`` (the authors' eval;
  ``reduction = "sum"`` gives the paper's summed form), in cm^2; pairs where either
  map is empty are left out and counted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Iterable, Literal, Sequence

import numpy as np
import torch

from g2g.config import ComponentConfig
from g2g.registry import register

__all__ = [
    "MetricResult",
    "Metric",
    "SuccessRateConfig",
    "SuccessRate",
    "DiversityConfig",
    "Diversity",
    "GWHIoU6DConfig",
    "GWHIoU6D",
    "ContactAlignmentConfig",
    "ContactAlignment",
    "SecondsPerGraspConfig",
    "SecondsPerGrasp",
    "chamfer_squared",
]


@dataclass
class MetricResult:
    """One metric value with its uncertainty and bookkeeping."""

    name: str
    """Registered metric name."""
    value: float
    """The metric (in ``unit``); NaN when nothing could be measured."""
    unit: str
    """Unit of ``value`` and ``stderr``."""
    stderr: float = float("nan")
    """Standard error of ``value`` (metric-specific; NaN if not defined)."""
    count: int = 0
    """Number of items that entered the value."""
    skipped: int = 0
    """Items left out (e.g. pairs with a degenerate hull or an empty contact map)."""
    per_item: list[float] = field(default_factory=list)
    """Per-item values (same unit), where the metric has them."""

    def as_dict(self) -> dict[str, Any]:
        """Flat dict for logs and tables (per-item values left out)."""
        return {"name": self.name, "value": self.value, "unit": self.unit, "stderr": self.stderr,
                "count": self.count, "skipped": self.skipped}


class Metric:
    """Base of the metric classes: ``Metric(config)(**inputs) -> MetricResult``."""

    name = ""
    unit = ""

    def __init__(self, config: ComponentConfig | None = None) -> None:
        self.config = config if config is not None else self.Config()  # type: ignore[attr-defined]

    def __call__(self, **inputs: Any) -> MetricResult:
        return self.compute(**inputs)

    def compute(self, **inputs: Any) -> MetricResult:  # pragma: no cover - interface
        raise NotImplementedError


def _nan_result(name: str, unit: str, skipped: int = 0) -> MetricResult:
    return MetricResult(name, float("nan"), unit, float("nan"), 0, skipped)


# ----------------------------------------------------------------------------- success rate


@dataclass
class SuccessRateConfig(ComponentConfig):
    """Success rate of the physics test."""


def _success_of(record: Any) -> bool:
    if isinstance(record, dict):
        return bool(record["success"])
    return bool(getattr(record, "success"))


@register("metric", "success_rate", config=SuccessRateConfig)
class SuccessRate(Metric):
    """Percentage of grasps that passed the physics test (binomial standard error)."""

    Config = SuccessRateConfig
    name = "success_rate"
    unit = "%"

    def compute(self, records: Iterable[Any]) -> MetricResult:  # type: ignore[override]
        ok = [_success_of(r) for r in records]
        n = len(ok)
        if n == 0:
            return _nan_result(self.name, self.unit)
        p = sum(ok) / n
        return MetricResult(self.name, 100.0 * p, self.unit, 100.0 * math.sqrt(p * (1 - p) / n), n, 0,
                            [100.0 * float(v) for v in ok])


# ----------------------------------------------------------------------------- diversity


@dataclass
class DiversityConfig(ComponentConfig):
    """Diversity: mean over revolute joints of their standard deviation."""

    ddof: int = 0
    """Delta degrees of freedom of the std (0 = numpy's default, as the authors)."""
    per_group: bool = False
    """If groups are given: std within each group (object), then the mean over groups (False: pooled)."""


def _as_numpy(x: Any) -> np.ndarray:
    if isinstance(x, torch.Tensor):
        return x.detach().cpu().double().numpy()
    return np.asarray(x, dtype=np.float64)


@register("metric", "diversity", config=DiversityConfig)
class Diversity(Metric):
    """Mean over revolute joints of the joint-angle standard deviation (rad)."""

    Config = DiversityConfig
    name = "diversity"
    unit = "rad"

    def compute(  # type: ignore[override]
        self, joints: Any, revolute: Sequence[bool] | None = None, groups: Sequence[Any] | None = None
    ) -> MetricResult:
        q = _as_numpy(joints)
        if q.ndim != 2:
            raise ValueError(f"joints must be (N, dof), got shape {q.shape}")
        sel = np.ones(q.shape[1], dtype=bool) if revolute is None else np.asarray(revolute, dtype=bool)
        if sel.shape != (q.shape[1],):
            raise ValueError(f"revolute mask must have {q.shape[1]} entries, got {sel.shape}")
        q = q[:, sel]
        if q.shape[1] == 0 or q.shape[0] <= self.config.ddof:
            return _nan_result(self.name, self.unit)
        if groups is not None and self.config.per_group:
            g = np.asarray(list(groups))
            vals = [float(q[g == k].std(axis=0, ddof=self.config.ddof).mean())
                    for k in dict.fromkeys(g.tolist()) if (g == k).sum() > self.config.ddof]
            if not vals:
                return _nan_result(self.name, self.unit)
            v = np.asarray(vals)
            se = float(v.std(ddof=1) / math.sqrt(len(v))) if len(v) > 1 else float("nan")
            return MetricResult(self.name, float(v.mean()), self.unit, se, len(v), 0, vals)
        per_joint = q.std(axis=0, ddof=self.config.ddof)
        return MetricResult(self.name, float(per_joint.mean()), self.unit, float("nan"), int(q.shape[0]), 0,
                            [float(s) for s in per_joint])


# ----------------------------------------------------------------------------- 6-D GWH IoU


@dataclass
class GWHIoU6DConfig(ComponentConfig):
    """6-D grasp-wrench-hull IoU between each source grasp and its translation."""

    num_samples: int = 200_000
    """Uniform samples drawn inside EACH hull of a pair ('uniform'); the most per hull ('adaptive')."""
    seed: int = 0
    """Seed of pair 0 (pair i uses seed + i)."""
    method: Literal["adaptive", "uniform"] = "adaptive"
    """'adaptive' (g2g.grasp.iou6: same estimator, stops at target_stderr, pruned facets, float32) or 'uniform' (fixed num_samples)."""
    target_stderr: float = 0.002
    """'adaptive': per-pair standard error (absolute IoU) at which sampling stops."""
    degenerate: Literal["exclude", "zero"] = "exclude"
    """Pairs with a degenerate hull: left out (the authors) or counted as IoU 0."""
    device: str = "cpu"
    """Torch device of the membership tests."""


@register("metric", "gwh_iou_6d", config=GWHIoU6DConfig)
class GWHIoU6D(Metric):
    """Mean 6-D GWH IoU (%) of (source, translated) pairs, with its Monte-Carlo standard error."""

    Config = GWHIoU6DConfig
    name = "gwh_iou_6d"
    unit = "%"

    def compute(self, source_hulls: Sequence[Any], target_hulls: Sequence[Any]) -> MetricResult:  # type: ignore[override]
        from g2g.grasp.iou import iou_uniform  # light: the config tree (g2g.experiment) imports this module
        from g2g.grasp.iou6 import IoU6Config, iou6

        cfg = self.config
        if len(source_hulls) != len(target_hulls):
            raise ValueError(f"need paired hull lists, got {len(source_hulls)} and {len(target_hulls)}")
        vals, ses, skipped = [], [], 0
        for i, (a, b) in enumerate(zip(source_hulls, target_hulls)):
            if a is None or b is None or a.degenerate or b.degenerate:
                if cfg.degenerate == "zero":
                    vals.append(0.0)
                    ses.append(0.0)
                else:
                    skipped += 1
                continue
            if cfg.method == "adaptive":
                est = iou6(a, b, IoU6Config(target_stderr=cfg.target_stderr, max_samples=cfg.num_samples),
                           seed=cfg.seed + i, device=cfg.device)
            else:
                est = iou_uniform(a, b, num_samples=cfg.num_samples, seed=cfg.seed + i, device=cfg.device)
            vals.append(est.iou)
            ses.append(est.stderr)
        if not vals:
            return _nan_result(self.name, self.unit, skipped)
        n = len(vals)
        mean = 100.0 * float(np.mean(vals))
        mc_se = 100.0 * math.sqrt(float(np.sum(np.square(ses)))) / n
        return MetricResult(self.name, mean, self.unit, mc_se, n, skipped, [100.0 * v for v in vals])


# ----------------------------------------------------------------------------- contact alignment


def chamfer_squared(a: torch.Tensor, b: torch.Tensor, reduction: str = "mean") -> float:
    """Squared-distance Chamfer between point sets (n, 3) and (m, 3) (their units squared).

    ``mean``: mean_x min_y |x-y|^2 + mean_y min_x |x-y|^2; ``sum``: the same with sums.
    """
    a = torch.as_tensor(a, dtype=torch.float64)
    b = torch.as_tensor(b, dtype=torch.float64)
    d2 = ((a[:, None, :] - b[None, :, :]) ** 2).sum(-1)  # exact (cdist's matmul form is not, near 0)
    ab, ba = d2.min(dim=1).values, d2.min(dim=0).values
    if reduction == "mean":
        return float(ab.mean() + ba.mean())
    if reduction == "sum":
        return float(ab.sum() + ba.sum())
    raise ValueError(f"unknown reduction {reduction!r}; allowed: 'mean', 'sum'")


@dataclass
class ContactAlignmentConfig(ComponentConfig):
    """Contact alignment: squared Chamfer distance between source and target contact maps."""

    reduction: Literal["mean", "sum"] = "mean"
    """Per-direction reduction of the squared nearest distances (mean: the authors' eval; sum: the paper's formula)."""
    scale: float = 1.0e4
    """Factor from the maps' squared unit to the reported one (m^2 -> cm^2)."""


@register("metric", "contact_alignment", config=ContactAlignmentConfig)
class ContactAlignment(Metric):
    """Mean squared Chamfer distance (cm^2) between paired source/target contact maps."""

    Config = ContactAlignmentConfig
    name = "contact_alignment"
    unit = "cm^2"

    def compute(self, source_maps: Sequence[Any], target_maps: Sequence[Any]) -> MetricResult:  # type: ignore[override]
        if len(source_maps) != len(target_maps):
            raise ValueError(f"need paired contact maps, got {len(source_maps)} and {len(target_maps)}")
        vals, skipped = [], 0
        for a, b in zip(source_maps, target_maps):
            a = torch.as_tensor(a).reshape(-1, 3)
            b = torch.as_tensor(b).reshape(-1, 3)
            if a.shape[0] == 0 or b.shape[0] == 0:
                skipped += 1
                continue
            vals.append(self.config.scale * chamfer_squared(a, b, self.config.reduction))
        if not vals:
            return _nan_result(self.name, self.unit, skipped)
        v = np.asarray(vals)
        se = float(v.std(ddof=1) / math.sqrt(len(v))) if len(v) > 1 else float("nan")
        return MetricResult(self.name, float(v.mean()), self.unit, se, len(v), skipped, vals)


# ----------------------------------------------------------------------------- time


@dataclass
class SecondsPerGraspConfig(ComponentConfig):
    """Amortised wall-clock seconds per generated grasp."""


@register("metric", "seconds_per_grasp", config=SecondsPerGraspConfig)
class SecondsPerGrasp(Metric):
    """Total seconds divided by the number of grasps produced (amortised)."""

    Config = SecondsPerGraspConfig
    name = "seconds_per_grasp"
    unit = "s"

    def compute(self, seconds: float | Sequence[float], num_grasps: int | Sequence[int]) -> MetricResult:  # type: ignore[override]
        s = np.atleast_1d(np.asarray(seconds, dtype=np.float64))
        n = np.atleast_1d(np.asarray(num_grasps, dtype=np.float64))
        if s.shape != n.shape:
            raise ValueError(f"seconds and num_grasps must pair up, got {s.shape} and {n.shape}")
        total = float(n.sum())
        if total <= 0:
            return _nan_result(self.name, self.unit)
        per_batch = [float(a / b) for a, b in zip(s, n) if b > 0]
        return MetricResult(self.name, float(s.sum()) / total, self.unit, float("nan"), int(total), 0, per_batch)
