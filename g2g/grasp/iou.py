"""Monte-Carlo IoU of convex hulls given as halfspaces.

Two estimators:

* **Training (3-D force hulls), all pairs at once** — :func:`pairwise_iou_mc`. One set of
  scrambled-Sobol points in a common box of all hulls; a 0/1 membership matrix
  ``M (G, S)`` per side; all pairwise intersection counts are ONE matrix product
  ``I = M_a @ M_b.T``; unions from counts ``|A u B| = |A| + |B| - |A n B|``. The box
  volume cancels. Torch, on the device (and float dtype) of the inputs.
* **Metric (6-D hulls), one pair at a time** — :func:`iou_uniform`. Box sampling is
  hopeless in 6-D (hulls fill a tiny fraction of their box), so points are drawn
  uniformly INSIDE each hull (fan of simplices from an interior point to the
  triangulated facets, chosen by volume, with Dirichlet(1..1) barycentric weights) and
  ``|A n B| ~ vol(A) P[x in B | x ~ U(A)]``, using Qhull's exact volumes; the
  estimates from both sides are combined by inverse variance and
  ``IoU = I / (vol A + vol B - I)`` with a delta-method standard error.

Padded halfspaces (:func:`halfspaces_to_padded`): a (G, F, D+1) tensor of rows
``[a, b]`` meaning ``a . x <= b``. Padding rows are all zero with ``b = 1`` (always
true). A degenerate hull is stored as one row ``[0, ..., 0, -1]`` (never true): empty.

:func:`pairwise_iou_loop` is the straightforward reference (the authors' way: for each
pair its own box, uniform samples, membership, ``inter = frac * vol(box)``, exact
volumes for the union); it exists for tests and the benchmark.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from functools import lru_cache
from typing import Sequence

import numpy as np
import torch

from g2g.grasp.hull import WrenchHull

__all__ = [
    "halfspaces_to_padded",
    "hull_bounds",
    "halfspace_bounds",
    "sobol_points",
    "membership",
    "pairwise_iou_mc",
    "pairwise_iou_loop",
    "IoUEstimate",
    "sample_in_hull",
    "count_inside",
    "iou_uniform",
    "paired_iou_uniform",
]

_EMPTY_ROW_B = -1.0
_PAD_ROW_B = 1.0
# elements of one (chunk, F, S) comparison block
_BLOCK = 1 << 22


# ----------------------------------------------------------------------------- padding and boxes


def halfspaces_to_padded(
    hulls: Sequence[WrenchHull | np.ndarray | None],
    dim: int,
    dtype: torch.dtype = torch.float32,
    device: torch.device | str = "cpu",
) -> torch.Tensor:
    """List of hulls (or (F_i, dim+1) halfspace arrays; None = degenerate) -> (G, Fmax, dim+1).

    Padding rows are [0, ..., 0, 1]; a degenerate/empty hull is the single row [0, ..., 0, -1].
    """
    rows: list[np.ndarray] = []
    for h in hulls:
        if h is None or (isinstance(h, WrenchHull) and (h.degenerate or h.num_facets == 0)):
            r = np.zeros((1, dim + 1))
            r[0, dim] = _EMPTY_ROW_B
        elif isinstance(h, WrenchHull):
            if h.dim != dim:
                raise ValueError(f"hull of dimension {h.dim} given where dim={dim}")
            r = h.halfspaces
        else:
            r = np.asarray(h, dtype=np.float64)
            if r.ndim != 2 or r.shape[1] != dim + 1:
                raise ValueError(f"halfspaces must be (F, {dim + 1}), got {r.shape}")
            if len(r) == 0:
                r = np.zeros((1, dim + 1))
                r[0, dim] = _EMPTY_ROW_B
        rows.append(r)
    fmax = max((len(r) for r in rows), default=1)
    out = np.zeros((len(rows), fmax, dim + 1))
    out[:, :, dim] = _PAD_ROW_B
    for i, r in enumerate(rows):
        out[i, : len(r)] = r
    return torch.as_tensor(out, dtype=dtype, device=device)


def hull_bounds(hulls: Sequence[WrenchHull | None]) -> tuple[torch.Tensor, torch.Tensor]:
    """(lo, hi) float64 (dim,) box of all non-degenerate hulls, from their vertices."""
    good = [h for h in hulls if h is not None and not h.degenerate]
    if not good:
        dim = next((h.dim for h in hulls if h is not None), 3)
        return torch.zeros(dim, dtype=torch.float64), torch.ones(dim, dtype=torch.float64)
    lo = np.min([h.lo for h in good], axis=0)
    hi = np.max([h.hi for h in good], axis=0)
    return torch.as_tensor(lo), torch.as_tensor(hi)


def _is_empty(hs: torch.Tensor) -> torch.Tensor:
    """(G, F, D+1) -> (G,) bool: the hull has a row 0 . x <= b < 0 (the degenerate marker)."""
    a, b = hs[..., :-1], hs[..., -1]
    return ((a.abs().sum(-1) == 0) & (b < 0)).any(-1)


def halfspace_bounds(halfspaces: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(lo, hi) box of all non-empty bounded hulls in a padded (G, F, D+1) tensor, by linear programs.

    Slow-ish fallback (2*D small LPs per hull with HiGHS); pass ``lo``/``hi`` from
    :func:`hull_bounds` when you have the hulls.
    """
    from scipy.optimize import linprog

    hs = halfspaces.detach().cpu().double().numpy()
    G, _, D1 = hs.shape
    D = D1 - 1
    empty = _is_empty(torch.as_tensor(hs)).numpy()
    lo = np.full(D, np.inf)
    hi = np.full(D, -np.inf)
    for g in range(G):
        if empty[g]:
            continue
        rows = hs[g]
        keep = np.abs(rows[:, :D]).sum(1) > 0
        A, b = rows[keep, :D], rows[keep, D]
        for d in range(D):
            for sign in (1.0, -1.0):
                c = np.zeros(D)
                c[d] = -sign  # maximise sign * x_d
                res = linprog(c, A_ub=A, b_ub=b, bounds=[(None, None)] * D, method="highs")
                if res.status != 0:
                    continue
                v = res.x[d]
                if sign > 0:
                    hi[d] = max(hi[d], v)
                else:
                    lo[d] = min(lo[d], v)
    if not np.all(np.isfinite(lo)) or not np.all(np.isfinite(hi)):
        lo, hi = np.zeros(D), np.ones(D)
    return torch.as_tensor(lo), torch.as_tensor(hi)


@lru_cache(maxsize=32)
def _sobol_unit(dim: int, n: int, seed: int) -> np.ndarray:
    from scipy.stats import qmc

    m = max(0, math.ceil(math.log2(max(n, 1))))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pts = qmc.Sobol(d=dim, scramble=True, seed=seed).random_base2(m)
    out = pts[:n].copy()
    out.setflags(write=False)
    return out


def sobol_points(
    n: int, lo: torch.Tensor, hi: torch.Tensor, seed: int = 0, dtype: torch.dtype = torch.float32,
    device: torch.device | str = "cpu",
) -> torch.Tensor:
    """(n, D) scrambled-Sobol points in the box [lo, hi] (cached per (D, n, seed))."""
    lo = torch.as_tensor(lo, dtype=torch.float64).cpu()
    hi = torch.as_tensor(hi, dtype=torch.float64).cpu()
    u = torch.from_numpy(np.array(_sobol_unit(int(lo.numel()), int(n), int(seed))))
    return (lo + (hi - lo) * u).to(dtype=dtype, device=device)


# ----------------------------------------------------------------------------- membership


def membership(points: torch.Tensor, halfspaces: torch.Tensor, tol: float = 0.0, block: int = _BLOCK) -> torch.Tensor:
    """(S, D) points x (G, F, D+1) halfspaces -> (G, S) bool (inside all of a hull's halfspaces).

    Computed as max over facets of ``[a, b] . [x, -1]`` in blocks of about ``block``
    elements (homogeneous coordinates, one matmul per block), so memory stays bounded.
    """
    G, F, D1 = halfspaces.shape
    S = points.shape[0]
    dtype = halfspaces.dtype
    xh = torch.cat([points.to(dtype), -torch.ones(S, 1, dtype=dtype, device=points.device)], dim=1)
    xh = xh.to(halfspaces.device).T.contiguous()  # (D+1, S)
    out = torch.empty((G, S), dtype=torch.bool, device=halfspaces.device)
    gc = max(1, block // max(1, F * S))
    sc = S if gc > 1 else min(S, max(1, block // max(1, F)))
    for g0 in range(0, G, gc):
        hs = halfspaces[g0 : g0 + gc]
        ng = hs.shape[0]
        a = hs.reshape(ng * F, D1)
        for s0 in range(0, S, sc):
            v = a @ xh[:, s0 : s0 + sc]  # (ng*F, s)
            out[g0 : g0 + ng, s0 : s0 + sc] = v.view(ng, F, -1).amax(dim=1) <= tol
    return out


def _iou_from_counts(inter: torch.Tensor, na: torch.Tensor, nb: torch.Tensor) -> torch.Tensor:
    union = na[:, None] + nb[None, :] - inter
    return torch.where(union > 0, inter / union.clamp_min(1e-30), torch.zeros_like(inter))


def pairwise_iou_mc(
    halfspaces_a: torch.Tensor,
    halfspaces_b: torch.Tensor,
    num_samples: int = 10000,
    seed: int = 0,
    lo: torch.Tensor | None = None,
    hi: torch.Tensor | None = None,
) -> torch.Tensor:
    """IoU of every hull in A with every hull in B, (Na, F, D+1) x (Nb, F', D+1) -> (Na, Nb).

    One set of ``num_samples`` scrambled-Sobol points (``seed``) in the box [lo, hi]
    (default: the box of all hulls of A and B, found by LPs — pass it when you can, e.g.
    ``hull_bounds(hulls_a + hulls_b)``). Membership matrices (float 0/1) multiply into all
    intersection counts at once. Pairs where both hulls are empty get IoU 0. Runs on the
    inputs' device in their float dtype; the result is in that dtype.
    """
    if halfspaces_a.shape[-1] != halfspaces_b.shape[-1]:
        raise ValueError(f"dimension mismatch: {halfspaces_a.shape} vs {halfspaces_b.shape}")
    device = halfspaces_a.device
    dtype = halfspaces_a.dtype if halfspaces_a.dtype.is_floating_point else torch.float32
    hb = halfspaces_b.to(device=device, dtype=dtype)
    ha = halfspaces_a.to(dtype=dtype)
    if lo is None or hi is None:
        blo, bhi = halfspace_bounds(torch.cat([_pad_to(ha, hb.shape[1]), _pad_to(hb, ha.shape[1])], 0))
        lo = blo if lo is None else lo
        hi = bhi if hi is None else hi
    x = sobol_points(num_samples, lo, hi, seed=seed, dtype=dtype, device=device)
    ma = membership(x, ha).to(dtype)
    mb = membership(x, hb).to(dtype)
    inter = ma @ mb.T
    return _iou_from_counts(inter, ma.sum(1), mb.sum(1))


def _pad_to(hs: torch.Tensor, f: int) -> torch.Tensor:
    if hs.shape[1] >= f:
        return hs
    pad = torch.zeros(hs.shape[0], f - hs.shape[1], hs.shape[2], dtype=hs.dtype, device=hs.device)
    pad[..., -1] = _PAD_ROW_B
    return torch.cat([hs, pad], dim=1)


def pairwise_iou_loop(
    hulls_a: Sequence[WrenchHull],
    hulls_b: Sequence[WrenchHull],
    num_samples: int = 10000,
    seed: int = 0,
    device: torch.device | str = "cpu",
    dtype: torch.dtype = torch.float32,
) -> torch.Tensor:
    """Reference: for each pair, uniform samples in the pair's own box -> (Na, Nb) IoU.

    ``inter = (#in both / S) * vol(box)``; ``union = vol A + vol B - inter`` with the exact
    Qhull volumes (as the authors' 6-D evaluation does). Slow by design.
    """
    gen = torch.Generator(device="cpu").manual_seed(seed)
    out = torch.zeros(len(hulls_a), len(hulls_b), dtype=torch.float64)
    for i, ha in enumerate(hulls_a):
        for j, hb in enumerate(hulls_b):
            if ha.degenerate or hb.degenerate:
                continue
            lo = np.minimum(ha.lo, hb.lo)
            hi = np.maximum(ha.hi, hb.hi)
            box = float(np.prod(hi - lo))
            u = torch.rand(num_samples, ha.dim, generator=gen, dtype=torch.float64)
            x = (torch.as_tensor(lo) + torch.as_tensor(hi - lo) * u).to(device=device, dtype=dtype)
            hs = halfspaces_to_padded([ha, hb], ha.dim, dtype=dtype, device=device)
            m = membership(x, hs)
            inter = float((m[0] & m[1]).sum()) / num_samples * box
            union = ha.volume + hb.volume - inter
            out[i, j] = inter / union if union > 0 else 0.0
    return out.to(dtype)


# ----------------------------------------------------------------------------- 6-D: sampling inside hulls


@dataclass
class IoUEstimate:
    """One pair's IoU with its Monte-Carlo standard error (volumes exact, intersection estimated)."""

    iou: float
    """Estimated intersection over union (0..1)."""
    stderr: float
    """Monte-Carlo standard error of ``iou`` (delta method)."""
    intersection: float
    """Estimated |A n B| (inverse-variance combination of both sides)."""
    volume_a: float
    """Exact volume of A."""
    volume_b: float
    """Exact volume of B."""
    frac_a_in_b: float
    """Fraction of the uniform samples of A that fell in B."""
    frac_b_in_a: float
    """Fraction of the uniform samples of B that fell in A."""
    num_samples: int
    """Samples drawn inside EACH hull."""
    degenerate: bool = False
    """True if either hull is degenerate (then iou = stderr = 0)."""
    reason: str = ""
    """Why degenerate ('' otherwise)."""
    num_samples_b: int = -1
    """Samples drawn inside B when it differs from ``num_samples`` (adaptive estimators); -1 = the same."""


def _fan_simplices(h: WrenchHull) -> tuple[np.ndarray, np.ndarray]:
    """(T, D+1, D) simplices (interior point + facet) and their volumes (T,)."""
    D = h.dim
    verts = h.vertices[h.facets]  # (T, D, D)
    apex = np.broadcast_to(h.interior, (len(verts), 1, D))
    simp = np.concatenate([apex, verts], axis=1)  # (T, D+1, D)
    edges = simp[:, 1:] - simp[:, :1]
    vols = np.abs(np.linalg.det(edges)) / math.factorial(D)
    return simp, vols


def sample_in_hull(h: WrenchHull, n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, D) points uniform inside a non-degenerate hull (volume-weighted simplices, Dirichlet weights)."""
    if h.degenerate:
        raise ValueError(f"cannot sample inside a degenerate hull ({h.reason})")
    simp, vols = _fan_simplices(h)
    p = vols / vols.sum()
    idx = rng.choice(len(p), size=n, p=p)
    w = rng.exponential(size=(n, h.dim + 1))
    w /= w.sum(axis=1, keepdims=True)  # Dirichlet(1, ..., 1)
    return np.einsum("nk,nkd->nd", w, simp[idx])


def count_inside(
    points: np.ndarray | torch.Tensor,
    hull: WrenchHull,
    device: torch.device | str = "cpu",
    dtype: torch.dtype = torch.float64,
    tol: float = 0.0,
    facet_chunk: int = 256,
    block: int = 1 << 24,
) -> int:
    """How many of (S, D) points lie in ``hull``, with early rejection.

    Facets are visited in chunks, nearest to the hull's interior point first (the
    tightest planes reject the most); points that violate a chunk are dropped before
    the next one. Points outside the hull are almost all gone after the first chunk,
    so the cost is about ``S * facet_chunk + S_inside * F`` dot products instead of
    ``S * F`` — what makes 6-D hulls with tens of thousands of facets affordable.
    """
    if hull.degenerate:
        return 0
    x = torch.as_tensor(points, dtype=dtype).to(device)
    F = hull.num_facets
    order = np.argsort(hull.b - hull.A @ hull.interior, kind="stable")
    ab = torch.as_tensor(hull.halfspaces[order], dtype=dtype, device=device)  # (F, D+1)
    a, b = ab[:, :-1].T.contiguous(), ab[:, -1]
    chunk = max(1, min(facet_chunk, F))
    sblock = max(1, block // chunk)
    total = 0
    for s0 in range(0, x.shape[0], sblock):
        alive = x[s0 : s0 + sblock]
        for f0 in range(0, F, chunk):
            keep = (alive @ a[:, f0 : f0 + chunk] - b[f0 : f0 + chunk]).amax(dim=1) <= tol
            alive = alive[keep]
            if alive.shape[0] == 0:
                break
        total += int(alive.shape[0])
    return total


def iou_uniform(
    hull_a: WrenchHull,
    hull_b: WrenchHull,
    num_samples: int = 200_000,
    seed: int = 0,
    device: torch.device | str = "cpu",
    dtype: torch.dtype = torch.float64,
    tol: float = 0.0,
) -> IoUEstimate:
    """IoU of two hulls (any dim) by uniform sampling inside each, with its standard error.

    ``I_A = vol(A) k_A / n`` and ``I_B = vol(B) k_B / n`` are both unbiased for |A n B|;
    they are combined with inverse-variance weights (variances from
    ``(k + 1/2) / (n + 1)`` so 0 or n hits still get a finite weight).
    ``se(IoU) = (vA + vB) / (vA + vB - I)^2 * se(I)``.
    """
    if hull_a.degenerate or hull_b.degenerate:
        why = "; ".join(f"{name}: {h.reason}" for name, h in (("A", hull_a), ("B", hull_b)) if h.degenerate)
        return IoUEstimate(0.0, 0.0, 0.0, hull_a.volume, hull_b.volume, 0.0, 0.0, num_samples, True, why)
    rng = np.random.default_rng(seed)
    n = int(num_samples)
    va, vb = hull_a.volume, hull_b.volume
    ka = count_inside(sample_in_hull(hull_a, n, rng), hull_b, device, dtype, tol)
    kb = count_inside(sample_in_hull(hull_b, n, rng), hull_a, device, dtype, tol)
    pa, pb = ka / n, kb / n
    ia, ib = va * pa, vb * pb
    qa, qb = (ka + 0.5) / (n + 1), (kb + 0.5) / (n + 1)
    var_a = va * va * qa * (1 - qa) / n
    var_b = vb * vb * qb * (1 - qb) / n
    wa = 1.0 / var_a
    wb = 1.0 / var_b
    inter = (wa * ia + wb * ib) / (wa + wb)
    inter = min(max(inter, 0.0), min(va, vb))
    se_i = math.sqrt(1.0 / (wa + wb))
    union = va + vb - inter
    iou = inter / union if union > 0 else 0.0
    se = (va + vb) / union**2 * se_i if union > 0 else 0.0
    return IoUEstimate(iou, se, inter, va, vb, pa, pb, n)


def paired_iou_uniform(
    hulls_a: Sequence[WrenchHull],
    hulls_b: Sequence[WrenchHull],
    num_samples: int = 200_000,
    seed: int = 0,
    device: torch.device | str = "cpu",
    dtype: torch.dtype = torch.float64,
) -> list[IoUEstimate]:
    """:func:`iou_uniform` for each pair (hulls_a[i], hulls_b[i]); pair i uses seed + i."""
    if len(hulls_a) != len(hulls_b):
        raise ValueError(f"need equal-length lists, got {len(hulls_a)} and {len(hulls_b)}")
    return [
        iou_uniform(a, b, num_samples=num_samples, seed=seed + i, device=device, dtype=dtype)
        for i, (a, b) in enumerate(zip(hulls_a, hulls_b))
    ]
