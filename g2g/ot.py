"""Minibatch optimal transport: plans between cost-matrix rows and columns, and pairs drawn from them.

The code path training uses is :class:`OTPlanner`::

    planner = OTPlanner.from_config(cfg.bridge.cost, cfg.bridge.ot)
    desc_s = planner.cost.descriptor(source_grasps)      # once per grasp set; cache it
    desc_t = planner.cost.descriptor(target_grasps)
    i, j, info = planner.pairs(index_descriptor(desc_s, rows), index_descriptor(desc_t, cols))
    # couple source row i[k] with target row j[k]; log planner.stats.as_dict() with the metrics

Solving (:func:`ot_plan`):

* the cost matrix goes to float64 on the CPU (POT's solvers); non-finite entries are counted, then
  replaced by ``nonfinite_factor`` x the largest finite entry (after normalisation), so such pairs are
  (almost) never drawn; a matrix with no finite entry gives the uniform plan;
* it is normalised (``normalise = "max" | "mean" | "none"``) over its finite entries, so ``reg`` is
  relative to the cost's own scale;
* ``method = "exact"``: ``ot.emd`` (network simplex);
  ``method = "sinkhorn"``: ``ot.sinkhorn`` (Sinkhorn-Knopp) when ``reg / max(cost) >= log_domain_below``,
  else the log-domain solver ``method="sinkhorn_log"``. Sinkhorn-Knopp works on K = exp(-C/reg); in float64
  exp underflows below e^-745 and the scalings u, v grow like e^(max C / reg), so with
  ``log_domain_below = 3e-3`` (max C / reg <= 333) it stays far from both limits. A Sinkhorn-Knopp result
  that is non-finite or misses the marginals by more than ``marginal_tol`` is re-solved in the log domain;
* a plan that is still unusable (non-finite, zero mass, marginals off by more than ``marginal_tol``) is
  replaced by the uniform plan, and that is counted in :class:`OTStats`. Nothing here raises for bad numbers.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import torch

from g2g import registry

__all__ = ["OTConfig", "OTStats", "OTPlanner", "ot_plan", "sample_pairs", "sample_rowwise", "uniform_plan"]


@dataclass
class OTConfig:
    """Minibatch OT between source and target grasps (solver, regularisation, normalisation, pair draws)."""

    method: Literal["exact", "sinkhorn"] = "exact"
    """'exact' = POT emd (the authors' setting, ot_method='exact'); 'sinkhorn' = entropic OT with regulariser reg."""
    reg: float = 0.05
    """Entropic regulariser epsilon for 'sinkhorn', relative to the normalised cost (unused by 'exact')."""
    normalise: Literal["max", "mean", "none"] = "max"
    """Divide the cost matrix by its largest ('max') or mean ('mean') finite entry before solving, or not ('none')."""
    replace: bool = True
    """Draw pairs from the plan with replacement (torchcfm default); False draws distinct plan cells."""
    sampling: Literal["plan", "rows"] = "plan"
    """'plan': draw (i, j) cells from the plan; 'rows': one target j ~ plan[i] for every source row i, in order."""
    num_iter_max: int = 1000
    """Iteration limit of the Sinkhorn solvers."""
    emd_num_iter_max: int = 1_000_000
    """Iteration limit of the exact (network simplex) solver."""
    stop_threshold: float = 1e-6
    """Sinkhorn stopping threshold on the marginal error (keep >= 1e-6: smaller gains nothing for pair sampling)."""
    log_domain_below: float = 3e-3
    """Use the log-domain Sinkhorn solver when reg / max(normalised cost) is below this."""
    marginal_tol: float = 0.1
    """A plan whose marginals miss by more than this fraction of a row's mass counts as degenerate."""
    nonfinite_factor: float = 2.0
    """Non-finite costs are replaced by this times the largest finite (normalised) cost."""
    warn: bool = True
    """Emit a Python warning when costs are non-finite or the plan falls back to uniform."""

    def __post_init__(self) -> None:
        if self.method not in ("exact", "sinkhorn"):
            raise ValueError(f"method must be 'exact' or 'sinkhorn', got {self.method!r}")
        if self.normalise not in ("max", "mean", "none"):
            raise ValueError(f"normalise must be 'max', 'mean' or 'none', got {self.normalise!r}")
        if self.sampling not in ("plan", "rows"):
            raise ValueError(f"sampling must be 'plan' or 'rows', got {self.sampling!r}")
        if not self.reg > 0:
            raise ValueError(f"reg must be > 0, got {self.reg}")
        if not self.stop_threshold > 0:
            raise ValueError(f"stop_threshold must be > 0, got {self.stop_threshold}")
        if self.num_iter_max < 1 or self.emd_num_iter_max < 1:
            raise ValueError("iteration limits must be >= 1")
        if not self.nonfinite_factor >= 1:
            raise ValueError(f"nonfinite_factor must be >= 1, got {self.nonfinite_factor}")


@dataclass
class OTStats:
    """Running counts of what the OT step had to repair; log :meth:`as_dict` with the training metrics."""

    plans: int = 0
    """Plans solved."""
    nonfinite_entries: int = 0
    """Cost-matrix entries that were NaN or +-inf."""
    nonfinite_matrices: int = 0
    """Cost matrices with at least one non-finite entry."""
    log_domain: int = 0
    """Sinkhorn plans solved in the log domain (small reg, or Sinkhorn-Knopp failed)."""
    solver_warnings: int = 0
    """Plans whose solver warned (not converged within the iteration limit)."""
    fallback_uniform: int = 0
    """Plans replaced by the uniform plan (all costs non-finite, or every solver gave a degenerate plan)."""
    invalid_rows: int = 0
    """Source/target grasps flagged invalid by their descriptor ('valid' False, e.g. no contacts)."""
    max_marginal_error: float = 0.0
    """Largest relative marginal error of an accepted plan."""

    def update(self, info: dict[str, Any]) -> None:
        """Add one :func:`ot_plan` info dict."""
        self.plans += 1
        self.nonfinite_entries += int(info.get("nonfinite", 0))
        self.nonfinite_matrices += int(info.get("nonfinite", 0) > 0)
        self.log_domain += int(info.get("solver") == "sinkhorn_log")
        self.solver_warnings += int(bool(info.get("solver_warning")))
        self.fallback_uniform += int(bool(info.get("fallback_uniform")))
        self.invalid_rows += int(info.get("invalid_rows", 0))
        if not info.get("fallback_uniform"):
            self.max_marginal_error = max(self.max_marginal_error, float(info.get("marginal_error", 0.0)))

    def as_dict(self, prefix: str = "ot/") -> dict[str, float]:
        """Flat {name: number} for metric loggers."""
        return {prefix + f.name: float(getattr(self, f.name)) for f in dataclasses.fields(self)}

    def reset(self) -> None:
        """Zero every count."""
        for f in dataclasses.fields(self):
            setattr(self, f.name, f.default)


def uniform_plan(n_src: int, n_tgt: int) -> torch.Tensor:
    """The independent coupling: every cell 1 / (n_src n_tgt), float64."""
    return torch.full((n_src, n_tgt), 1.0 / (n_src * n_tgt), dtype=torch.float64)


def _normalise(M: np.ndarray, finite: np.ndarray, how: str) -> tuple[np.ndarray, float]:
    vals = M[finite]
    if how == "none" or vals.size == 0:
        return M, 1.0
    scale = float(vals.max()) if how == "max" else float(vals.mean())
    if not (scale > 0 and math.isfinite(scale)):  # all zeros (or negative): leave as is
        return M, 1.0
    return M / scale, scale


def _marginal_error(P: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    if not np.all(np.isfinite(P)):
        return math.inf
    er = np.abs(P.sum(1) - a).max() / a.max()
    ec = np.abs(P.sum(0) - b).max() / b.max()
    return float(max(er, ec))


def ot_plan(
    cost_matrix: torch.Tensor | np.ndarray,
    cfg: OTConfig | None = None,
    stats: OTStats | None = None,
    a: torch.Tensor | np.ndarray | None = None,
    b: torch.Tensor | np.ndarray | None = None,
) -> tuple[torch.Tensor, dict[str, Any]]:
    """Solve OT for a (Bs, Bt) cost matrix with uniform (or given) marginals; never raises for bad numbers.

    Returns ``(plan, info)``: ``plan`` is (Bs, Bt) float64 on the cost matrix's device, summing to 1;
    ``info`` has ``solver`` ('emd' | 'sinkhorn' | 'sinkhorn_log' | 'uniform'), ``nonfinite`` (count),
    ``fallback_uniform`` (bool), ``marginal_error`` (relative), ``scale`` (the normalisation divisor),
    ``solver_warning`` (str or ''), ``cost_mean`` / ``cost_max`` (normalised, finite entries).
    ``stats``, if given, is updated with ``info``.
    """
    import ot as pot

    cfg = cfg or OTConfig()
    device = cost_matrix.device if isinstance(cost_matrix, torch.Tensor) else torch.device("cpu")
    if isinstance(cost_matrix, torch.Tensor):
        M = cost_matrix.detach().to("cpu", torch.float64).numpy()
    else:
        M = np.asarray(cost_matrix, dtype=np.float64)
    if M.ndim != 2 or M.shape[0] == 0 or M.shape[1] == 0:
        raise ValueError(f"ot_plan needs a non-empty (Bs, Bt) cost matrix, got shape {tuple(M.shape)}")
    ns, nt = M.shape
    a_ = np.full(ns, 1.0 / ns) if a is None else np.asarray(torch.as_tensor(a, dtype=torch.float64).cpu(), dtype=np.float64)
    b_ = np.full(nt, 1.0 / nt) if b is None else np.asarray(torch.as_tensor(b, dtype=torch.float64).cpu(), dtype=np.float64)
    a_, b_ = a_ / a_.sum(), b_ / b_.sum()

    info: dict[str, Any] = {"solver": "", "nonfinite": 0, "fallback_uniform": False, "marginal_error": 0.0,
                            "scale": 1.0, "solver_warning": "", "cost_mean": math.nan, "cost_max": math.nan}
    finite = np.isfinite(M)
    n_bad = int(finite.size - finite.sum())
    info["nonfinite"] = n_bad

    def finish(P: np.ndarray) -> tuple[torch.Tensor, dict[str, Any]]:
        plan = torch.from_numpy(np.ascontiguousarray(P)).to(device)
        if stats is not None:
            stats.update(info)
        return plan, info

    def uniform(reason: str) -> tuple[torch.Tensor, dict[str, Any]]:
        info["solver"] = "uniform"
        info["fallback_uniform"] = True
        info["fallback_reason"] = reason
        if cfg.warn:
            warnings.warn(f"OT plan fell back to the uniform plan: {reason}", RuntimeWarning, stacklevel=3)
        return finish(np.outer(a_, b_))

    if n_bad == finite.size:
        return uniform(f"all {n_bad} cost entries are non-finite")
    M, scale = _normalise(M, finite, cfg.normalise)
    info["scale"] = scale
    if n_bad:
        fill = cfg.nonfinite_factor * max(float(M[finite].max()), 1e-12)
        M = np.where(finite, M, fill)
        if cfg.warn:
            warnings.warn(f"{n_bad} of {M.size} OT cost entries are non-finite; replaced by {fill:.3g}",
                          RuntimeWarning, stacklevel=2)
    M = M - min(0.0, float(M.min()))  # the solvers want non-negative costs; a constant shift keeps the plan
    info["cost_mean"] = float(M[finite].mean())
    info["cost_max"] = float(M.max())

    attempts: list[str]
    if cfg.method == "exact":
        attempts = ["emd"]
    else:
        attempts = ["sinkhorn", "sinkhorn_log"]
        if cfg.reg < cfg.log_domain_below * max(float(M.max()), 1e-300):
            attempts = ["sinkhorn_log"]
    last_err = ""
    for solver in attempts:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                if solver == "emd":
                    P = pot.emd(a_, b_, M, numItermax=cfg.emd_num_iter_max)
                else:
                    P = pot.sinkhorn(a_, b_, M, cfg.reg, method=solver, numItermax=cfg.num_iter_max,
                                     stopThr=cfg.stop_threshold, warn=True)
            except Exception as err:  # a solver error is a degenerate plan, not a crash
                last_err = f"{solver} raised {type(err).__name__}: {err}"
                continue
        P = np.asarray(P, dtype=np.float64)
        msgs = "; ".join(str(w.message) for w in caught)
        err = _marginal_error(P, a_, b_)
        total = float(P.sum()) if np.all(np.isfinite(P)) else math.nan
        if np.all(np.isfinite(P)) and total > 1e-12 and np.all(P >= -1e-12) and err <= cfg.marginal_tol:
            info["solver"] = solver
            info["solver_warning"] = msgs
            info["marginal_error"] = err
            P = np.clip(P, 0.0, None)
            return finish(P / P.sum())
        last_err = f"{solver}: marginal error {err:.3g}, mass {total:.3g}" + (f" ({msgs})" if msgs else "")
    return uniform(last_err)


def _check_generator(generator: torch.Generator | None) -> torch.device:
    return generator.device if generator is not None else torch.device("cpu")


def sample_pairs(
    plan: torch.Tensor,
    n: int,
    replace: bool = True,
    generator: torch.Generator | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Draw ``n`` cells (i, j) of the plan with probability proportional to their mass.

    ``replace=True``: n independent draws (torchcfm's ``sample_map``). ``replace=False``: n *distinct*
    cells, drawn one after another proportionally to the mass that is left (``torch.multinomial``
    without replacement); for an exact plan between equal batches and n = B this returns the matching
    itself. If the plan has fewer than n non-zero cells, all of them are taken and the rest are drawn
    uniformly from the remaining cells (with a warning). Returns long tensors on the plan's device.
    """
    ns, nt = plan.shape
    dev = _check_generator(generator)
    p = plan.detach().to(dev, torch.float64).reshape(-1).clamp_min(0)
    if not torch.isfinite(p).all() or p.sum() <= 0:
        p = torch.ones_like(p)
    if replace:
        flat = torch.multinomial(p, n, replacement=True, generator=generator)
    else:
        if n > p.numel():
            raise ValueError(f"cannot draw {n} distinct cells from a {ns}x{nt} plan")
        nnz = int((p > 0).sum())
        if n > nnz:
            warnings.warn(f"plan has {nnz} non-zero cells < {n} draws without replacement; "
                          "the rest are drawn uniformly from the empty cells", RuntimeWarning, stacklevel=2)
            first = torch.nonzero(p > 0).reshape(-1)
            rest_pool = torch.nonzero(p <= 0).reshape(-1)
            pick = torch.randperm(rest_pool.numel(), generator=generator, device=dev)[: n - nnz]
            flat = torch.cat([first, rest_pool[pick]])
        else:
            flat = torch.multinomial(p, n, replacement=False, generator=generator)
    i, j = flat // nt, flat % nt
    return i.to(plan.device), j.to(plan.device)


def sample_rowwise(plan: torch.Tensor, generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Row-wise matching: for every source row i (in order) one target j ~ plan[i] / plan[i].sum().

    Rows with no mass draw j uniformly. Returns (arange(Bs), j) on the plan's device.
    """
    dev = _check_generator(generator)
    p = plan.detach().to(dev, torch.float64).clamp_min(0)
    p = torch.where(torch.isfinite(p), p, torch.zeros_like(p))
    empty = p.sum(1) <= 0
    p[empty] = 1.0
    j = torch.multinomial(p, 1, replacement=True, generator=generator).reshape(-1)
    i = torch.arange(plan.shape[0], device=dev)
    return i.to(plan.device), j.to(plan.device)


class OTPlanner:
    """Cost + OT config + running stats: the coupling step of bridge training.

    ``pairs(src_desc, tgt_desc)`` builds the (Bs, Bt) cost matrix from two descriptor dicts (see
    :mod:`g2g.costs`), solves the plan and draws index pairs into the two minibatches.
    """

    def __init__(self, cost: Any, cfg: OTConfig | None = None, generator: torch.Generator | None = None) -> None:
        self.cost = cost
        self.cfg = cfg or OTConfig()
        self.stats = OTStats()
        self.generator = generator

    @classmethod
    def from_config(cls, cost_cfg: Any, ot_cfg: OTConfig | None = None, generator: torch.Generator | None = None,
                    **cost_kwargs: Any) -> "OTPlanner":
        """Build the registered cost named by ``cost_cfg`` (``g2g.registry.build('cost', cost_cfg)``)."""
        return cls(registry.build("cost", cost_cfg, **cost_kwargs), ot_cfg, generator)

    def descriptor(self, grasps: Any) -> dict[str, torch.Tensor]:
        """The cost's per-grasp descriptor dict (compute once per grasp set and cache)."""
        return self.cost.descriptor(grasps)

    def plan(self, src_desc: dict[str, torch.Tensor], tgt_desc: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, Any]]:
        """Cost matrix and OT plan of two descriptor minibatches; ``info`` also carries 'cost_matrix'."""
        M = self.cost.matrix(src_desc, tgt_desc)
        invalid = 0
        for d in (src_desc, tgt_desc):
            v = d.get("valid") if isinstance(d, dict) else None
            if isinstance(v, torch.Tensor):
                invalid += int((~v.bool()).sum())
        plan, info = ot_plan(M, self.cfg, stats=None)
        info["invalid_rows"] = invalid
        self.stats.update(info)
        info["cost_matrix"] = M
        return plan, info

    def pairs(self, src_desc: dict[str, torch.Tensor], tgt_desc: dict[str, torch.Tensor],
              n: int | None = None) -> tuple[torch.Tensor, torch.Tensor, dict[str, Any]]:
        """(i, j, info): ``n`` (default Bs) index pairs into the source / target minibatches, drawn from the plan."""
        plan, info = self.plan(src_desc, tgt_desc)
        if self.cfg.sampling == "rows":
            i, j = sample_rowwise(plan, self.generator)
        else:
            i, j = sample_pairs(plan, n if n is not None else plan.shape[0], self.cfg.replace, self.generator)
        info["plan"] = plan
        return i, j, info
