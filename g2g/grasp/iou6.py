"""Fast 6-D hull IoU for the metric: the estimator of :func:`g2g.grasp.iou.iou_uniform`, made cheap.

Same quantity, same statistics — uniform samples INSIDE each hull (volume-weighted fan simplices,
Dirichlet weights), ``|A n B| ~ vol(A) P[x in B | x ~ U(A)]`` from both sides, combined by inverse
variance, exact Qhull volumes, delta-method standard error — with four changes to the cost:

* **Adaptive sample size.** Samples are drawn in rounds until the standard error of the IoU is at
  most ``target_stderr`` (or ``max_samples`` per hull are spent). The old fixed 200k per hull gives
  ~0.0005; the metric needs 0.002, i.e. ~16x fewer samples.
* **Cheaper side first.** After a pilot round on both sides, each round goes to the side whose
  samples buy the most information per unit of work (``1 / var`` per sample over dot products per
  sample): often the smaller hull, whose samples mostly land inside the other.
* **Only facets that matter.** A facet of B whose halfspace contains all of A's vertices holds for
  every point of A (support function ``max_v a.v <= b``); those facets are dropped before testing
  A's samples. The rest are ordered by how deep they cut into A, B's bounding box goes first, and
  on the CPU points are dropped as soon as one chunk of facets rejects them.
* **float32 with a float64 re-check.** Dot products run in float32; a point whose float32 margin to
  some facet is within ``eps`` (a bound on the float32 rounding error) is decided again in float64,
  so every verdict equals the float64 one.

Torch throughout, on any device: on CUDA the membership is dense (chunked matmuls, no per-chunk host
syncs; one sync per round for the stopping rule).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from g2g.grasp.hull import WrenchHull
from g2g.grasp.iou import IoUEstimate

__all__ = ["IoU6Config", "HullSampler", "iou6", "paired_iou6"]


@dataclass
class IoU6Config:
    """Options of the adaptive 6-D IoU estimator."""

    target_stderr: float = 0.002
    """Stop when the IoU's Monte-Carlo standard error is at most this (absolute IoU)."""
    min_samples: int = 4096
    """Pilot samples drawn inside each hull before the stopping rule is checked."""
    max_samples: int = 200_000
    """Most samples drawn inside each hull (the old estimator's fixed count)."""
    facet_chunk: int = 128
    """Facets per rejection step on the CPU (points rejected by a chunk skip the rest)."""
    point_chunk: int = 1 << 14
    """Points per dense membership block (GPU path)."""
    dense_elements: int = 1 << 26
    """Most (points x facets) float32 margins held at once on the dense path (256 MiB)."""
    point_block: int = 2048
    """Points per block on the CPU path (keeps each block x chunk product in cache)."""
    compact: str = "auto"
    """'auto' (compact survivors on the CPU, dense on GPUs), 'yes' or 'no'."""


class HullSampler:
    """Uniform sampling inside one non-degenerate hull, in torch on ``device`` (float64 points)."""

    def __init__(self, hull: WrenchHull, device: torch.device | str = "cpu"):
        if hull.degenerate:
            raise ValueError(f"cannot sample inside a degenerate hull ({hull.reason})")
        self.hull = hull
        self.device = torch.device(device)
        dt = torch.float64
        verts = torch.as_tensor(hull.vertices, dtype=dt, device=self.device)
        fac = torch.as_tensor(hull.facets, dtype=torch.long, device=self.device)
        apex = torch.as_tensor(hull.interior, dtype=dt, device=self.device)
        simp = torch.cat([apex.expand(fac.shape[0], 1, -1), verts[fac]], dim=1)  # (T, D+1, D)
        vols = torch.linalg.det(simp[:, 1:] - simp[:, :1]).abs()
        self.simplices = simp
        self.cdf = torch.cumsum(vols / vols.sum(), 0)
        self.vertices = verts

    def sample(self, n: int, gen: torch.Generator) -> torch.Tensor:
        """(n, D) float64 points uniform inside the hull."""
        u = torch.rand(n, generator=gen, device=self.device, dtype=torch.float64)
        idx = torch.searchsorted(self.cdf, u).clamp_max(self.cdf.numel() - 1)
        D1 = self.simplices.shape[1]
        w = -torch.log(torch.rand(n, D1, generator=gen, device=self.device, dtype=torch.float64).clamp_min(1e-300))
        w = w / w.sum(1, keepdim=True)  # Dirichlet(1, ..., 1)
        return torch.einsum("nk,nkd->nd", w, self.simplices[idx])


class _Tester:
    """Membership of points of hull P in hull Q, with Q's facets restricted to those cutting P."""

    def __init__(self, p: HullSampler, q: WrenchHull, cfg: IoU6Config):
        dev = p.device
        A = torch.as_tensor(q.A, dtype=torch.float64, device=dev)
        b = torch.as_tensor(q.b, dtype=torch.float64, device=dev)
        scale = float(b.abs().max()) + float(p.vertices.abs().max()) * math.sqrt(A.shape[1]) + 1e-30
        depth = (p.vertices @ A.T).amax(0) - b  # > 0: the facet cuts into P
        keep = depth > -1e-9 * scale
        order = torch.argsort(depth[keep], descending=True)
        self.A64, self.b64 = A[keep][order], b[keep][order]
        self.A32 = self.A64.T.float().contiguous()
        self.b32 = self.b64.float()
        self.b32n = -self.b32
        self.lo = torch.as_tensor(q.lo, dtype=torch.float64, device=dev)
        self.hi = torch.as_tensor(q.hi, dtype=torch.float64, device=dev)
        # float32 error of x.a - b: well above (D+2) ulps of the largest terms
        self.eps = 64 * (A.shape[1] + 2) * 2.0**-24 * scale
        self.num_facets = int(self.A64.shape[0])
        self.cfg = cfg
        self.compact = cfg.compact == "yes" or (cfg.compact == "auto" and dev.type == "cpu")
        self.work = 0  # dot products spent (for the allocation rule)

    def count(self, x: torch.Tensor) -> int:
        """How many of the (n, D) float64 points lie in Q (float64 verdicts)."""
        if self.num_facets == 0:  # Q contains P: every point of P is inside
            return int(x.shape[0])
        return self._count_compact(x) if self.compact else self._count_dense(x)

    def _recheck(self, x: torch.Tensor) -> torch.Tensor:
        return (x @ self.A64.T - self.b64).amax(1) <= 0

    def _count_compact(self, x: torch.Tensor) -> int:
        inbox = ((x >= self.lo) & (x <= self.hi)).all(1)
        x = x[inbox]
        total = 0
        pb = max(1, self.cfg.point_block)  # points per block: the (block, chunk) products stay in cache
        for s0 in range(0, x.shape[0], pb):
            total += self._count_block(x[s0:s0 + pb])
        return total

    def _count_block(self, x: torch.Tensor) -> int:
        x32 = x.float()
        runmax = torch.full((x.shape[0],), -math.inf, device=x.device)
        alive = torch.arange(x.shape[0], device=x.device)
        ch = max(1, self.cfg.facet_chunk)
        for f0 in range(0, self.num_facets, ch):
            if alive.numel() == 0:
                break
            v = torch.addmm(self.b32n[f0:f0 + ch], x32[alive], self.A32[:, f0:f0 + ch]).amax(1)
            self.work += int(alive.numel()) * min(ch, self.num_facets - f0)
            ok = v <= self.eps
            if not bool(ok.all()):
                alive, v = alive[ok], v[ok]
            runmax[alive] = torch.maximum(runmax[alive], v)
        near = runmax[alive] > -self.eps
        sure = int((~near).sum())
        amb = alive[near]
        if amb.numel():
            self.work += int(amb.numel()) * self.num_facets
            sure += int(self._recheck(x[amb]).sum())
        return sure

    def _count_dense(self, x: torch.Tensor) -> int:
        total = torch.zeros((), dtype=torch.long, device=x.device)
        pc = max(1, min(self.cfg.point_chunk, self.cfg.dense_elements // max(1, self.num_facets)))
        for s0 in range(0, x.shape[0], pc):
            xc = x[s0:s0 + pc]
            v = (xc.float() @ self.A32 - self.b32).amax(1)
            inbox = ((xc >= self.lo) & (xc <= self.hi)).all(1)
            near = inbox & (v.abs() <= self.eps)
            total = total + (inbox & (v < -self.eps)).sum() + self._recheck(xc[near]).sum()
        self.work += int(x.shape[0]) * self.num_facets
        return int(total)


def _combine(va: float, vb: float, ka: int, na: int, kb: int, nb: int) -> tuple[float, float, float]:
    """(intersection, its standard error, IoU standard error) from both sides' hit counts."""
    qa, qb = (ka + 0.5) / (na + 1), (kb + 0.5) / (nb + 1)
    wa = na / (va * va * qa * (1 - qa))
    wb = nb / (vb * vb * qb * (1 - qb))
    inter = (wa * va * ka / na + wb * vb * kb / nb) / (wa + wb)
    inter = min(max(inter, 0.0), min(va, vb))
    se_i = math.sqrt(1.0 / (wa + wb))
    union = va + vb - inter
    se = (va + vb) / union**2 * se_i if union > 0 else 0.0
    return inter, se_i, se


def iou6(
    hull_a: WrenchHull,
    hull_b: WrenchHull,
    cfg: IoU6Config | None = None,
    seed: int = 0,
    device: torch.device | str = "cpu",
) -> IoUEstimate:
    """IoU of two hulls (any dim; built for 6-D GWHs) to a target standard error; see the module doc.

    ``num_samples`` of the result counts the samples inside A, ``num_samples_b`` those inside B.
    """
    cfg = cfg or IoU6Config()
    va, vb = hull_a.volume, hull_b.volume
    if hull_a.degenerate or hull_b.degenerate:
        why = "; ".join(f"{name}: {h.reason}" for name, h in (("A", hull_a), ("B", hull_b)) if h.degenerate)
        return IoUEstimate(0.0, 0.0, 0.0, va, vb, 0.0, 0.0, 0, True, why)
    device = torch.device(device)
    gen = torch.Generator(device=device).manual_seed(int(seed))
    sa, sb = HullSampler(hull_a, device), HullSampler(hull_b, device)
    sides = [(sa, _Tester(sa, hull_b, cfg), va), (sb, _Tester(sb, hull_a, cfg), vb)]
    n, k = [0, 0], [0, 0]

    def draw(side: int, m: int) -> None:
        sampler, tester, _ = sides[side]
        k[side] += tester.count(sampler.sample(m, gen))
        n[side] += m

    n0 = max(16, min(cfg.min_samples, cfg.max_samples))
    draw(0, n0)
    draw(1, n0)
    while True:
        inter, se_i, se = _combine(va, vb, k[0], n[0], k[1], n[1])
        if se <= cfg.target_stderr or (n[0] >= cfg.max_samples and n[1] >= cfg.max_samples):
            break
        # information per sample (1 / variance) over work per sample, on each side that may still draw
        best, best_score = -1, -1.0
        for s in (0, 1):
            if n[s] >= cfg.max_samples:
                continue
            q = (k[s] + 0.5) / (n[s] + 1)
            v = sides[s][2]
            info = 1.0 / (v * v * q * (1 - q))
            cost = max(sides[s][1].work / n[s], 1.0) + 50.0  # + sampling overhead per point
            if info / cost > best_score:
                best, best_score = s, info / cost
        q = (k[best] + 0.5) / (n[best] + 1)
        vs = sides[best][2]
        union = va + vb - inter
        need_se_i = cfg.target_stderr * union**2 / (va + vb)
        need_info = 1.0 / need_se_i**2 - 1.0 / se_i**2
        m = int(math.ceil(1.1 * need_info * vs * vs * q * (1 - q))) + 256
        m = min(max(1024, min(m, 4 * n[best] + n0)), cfg.max_samples - n[best])
        draw(best, m)
    inter, _, se = _combine(va, vb, k[0], n[0], k[1], n[1])
    union = va + vb - inter
    iou = inter / union if union > 0 else 0.0
    return IoUEstimate(iou, se, inter, va, vb, k[0] / n[0], k[1] / n[1], n[0], num_samples_b=n[1])


def paired_iou6(hulls_a, hulls_b, cfg: IoU6Config | None = None, seed: int = 0,
                device: torch.device | str = "cpu") -> list[IoUEstimate]:
    """:func:`iou6` for each pair (hulls_a[i], hulls_b[i]); pair i uses seed + i."""
    if len(hulls_a) != len(hulls_b):
        raise ValueError(f"need equal-length lists, got {len(hulls_a)} and {len(hulls_b)}")
    return [iou6(a, b, cfg, seed + i, device) for i, (a, b) in enumerate(zip(hulls_a, hulls_b))]
