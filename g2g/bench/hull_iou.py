"""Benchmark of the hull IoU estimators on synthetic grasps: ``g2g bench hull_iou [--json] [--device cuda]``.

Synthetic grasps: 2-5 finger patches of contacts on a 10 x 8 x 6 cm ellipsoid
(outward normals), up to 64 contacts, mu = 0.9, 4 edges, torque / 0.05 m.

* 3-D, training: ``pairwise_iou_mc`` for G x G hulls at 10k Sobol samples, against
  ``pairwise_iou_loop`` timed on a few rows (extrapolated to G x G).
* 6-D, metric: ``iou_uniform`` at 200k samples per hull over several seeds (spread vs
  reported standard error), against box sampling with 2M points (the authors' way).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch

from g2g.bench import benchmark
from g2g.grasp.iou import halfspaces_to_padded, hull_bounds, iou_uniform, membership, pairwise_iou_loop, pairwise_iou_mc
from g2g.grasp.wrench import wrench_hulls, wrench_set

HALF = np.array([0.05, 0.04, 0.03])


def synthetic_contacts(rng: np.random.Generator, k: int = 64, patches: tuple[int, int] = (2, 6), spread: float = 0.15):
    """(k, 3) points on an ellipsoid (semi-axes HALF) and their outward normals, clustered in finger patches."""
    npatch = int(rng.integers(*patches))
    centers = rng.standard_normal((npatch, 3))
    centers /= np.linalg.norm(centers, axis=1, keepdims=True)
    u = centers[rng.integers(0, npatch, k)] + rng.normal(0, spread, (k, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    p = u * HALF
    n = p / HALF**2
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return p, n


def make_hulls(num: int, dim: int, seed: int = 0, k: int = 64):
    rng = np.random.default_rng(seed)
    pts, nrm = zip(*(synthetic_contacts(rng, k) for _ in range(num)))
    w = wrench_set(torch.tensor(np.stack(pts)), torch.tensor(np.stack(nrm)), 0.9, 4, 0.05)
    return wrench_hulls(w, dim=dim)


def perturbed_pair(seed: int, k: int = 64, jitter: float | None = 0.01):
    """Two 6-D hulls of similar grasps (same patches, contacts jittered by ``jitter`` m; None: unrelated)."""
    rng = np.random.default_rng(seed)
    p, n = synthetic_contacts(rng, k)
    if jitter is None:
        q, m = synthetic_contacts(rng, k)
    else:  # move each contact ~jitter along the surface
        u = p / HALF + rng.normal(0, jitter / HALF.mean(), p.shape)
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        q = u * HALF
        m = q / HALF**2
        m /= np.linalg.norm(m, axis=1, keepdims=True)
    w = wrench_set(torch.tensor(np.stack([p, q])), torch.tensor(np.stack([n, m])), 0.9, 4, 0.05)
    return wrench_hulls(w, dim=6)


def box_iou(a, b, n: int, seed: int, device, chunk: int = 200_000) -> float:
    """The authors' 6-D estimator: n uniform points in the pair's box, inter = frac * vol(box)."""
    lo, hi = np.minimum(a.lo, b.lo), np.maximum(a.hi, b.hi)
    gen = torch.Generator(device="cpu").manual_seed(seed)
    hs = halfspaces_to_padded([a, b], 6, dtype=torch.float64, device=device)
    both = 0
    for s0 in range(0, n, chunk):
        m = min(chunk, n - s0)
        x = torch.as_tensor(lo) + torch.as_tensor(hi - lo) * torch.rand(m, 6, generator=gen, dtype=torch.float64)
        mem = membership(x.to(device), hs)
        both += int((mem[0] & mem[1]).sum())
    inter = both / n * float(np.prod(hi - lo))
    return inter / (a.volume + b.volume - inter)


def _sync(device):
    if torch.device(device).type == "cuda":
        torch.cuda.synchronize()


@benchmark("hull_iou", "hull IoU estimators on synthetic grasps: 3-D pairwise MC vs loop, 6-D inside vs box sampling")
def main(argv: list[str] | None = None) -> dict:
    """The figures of the module docstring, as a dict (also printed as JSON)."""
    ap = argparse.ArgumentParser(prog="g2g bench hull_iou", description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--threads", type=int, default=2, help="torch CPU threads")
    ap.add_argument("--grasps", type=int, default=256)
    ap.add_argument("--samples", type=int, default=10000)
    ap.add_argument("--loop-rows", type=int, default=4)
    ap.add_argument("--pairs6d", type=int, default=3)
    ap.add_argument("--seeds6d", type=int, default=4)
    ap.add_argument("--box-samples", type=int, default=2_000_000)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    dev = args.device
    out: dict = {"device": dev, "threads": args.threads}
    if torch.device(dev).type == "cuda":
        out["gpu"] = torch.cuda.get_device_name()

    # ---------------- 3-D pairwise
    G = args.grasps
    t = time.perf_counter()
    hulls = make_hulls(2 * G, 3, seed=0)
    out["hull3d_build_s_per_hull"] = (time.perf_counter() - t) / (2 * G)
    ha, hb = hulls[:G], hulls[G:]
    out["hull3d_facets_mean"] = float(np.mean([h.num_facets for h in hulls]))
    A = halfspaces_to_padded(ha, 3, device=dev)
    B = halfspaces_to_padded(hb, 3, device=dev)
    lo, hi = hull_bounds(hulls)
    pairwise_iou_mc(A[:8], B[:8], args.samples, 0, lo, hi)  # warm-up
    _sync(dev)
    times = []
    for _ in range(3):
        t = time.perf_counter()
        M = pairwise_iou_mc(A, B, args.samples, 0, lo, hi)
        _sync(dev)
        times.append(time.perf_counter() - t)
    out["pairwise_mc_s"] = min(times)
    out["pairwise_shape"] = list(M.shape)
    r = args.loop_rows
    t = time.perf_counter()
    L = pairwise_iou_loop(ha[:r], hb[:r], args.samples, 0, device=dev)
    _sync(dev)
    dt = time.perf_counter() - t
    out["loop_s_per_pair"] = dt / (r * r)
    out["loop_s_extrapolated"] = dt / (r * r) * G * G
    out["speedup"] = out["loop_s_extrapolated"] / out["pairwise_mc_s"]
    out["mc_vs_loop_mean_abs_diff"] = float((M[:r, :r].cpu().double() - L.double()).abs().mean())
    out["iou3d_mean"] = float(M.mean())
    M2 = pairwise_iou_mc(A, B, args.samples, 1, lo, hi)
    out["iou3d_seed_to_seed_rms"] = float(((M - M2).double() ** 2).mean().sqrt())

    # ---------------- 6-D inside sampling vs box sampling
    rows = []
    jitters = [0.01, 0.03, None, 0.05, 0.02][: args.pairs6d]
    for i, jit in enumerate(jitters):
        a, b = perturbed_pair(100 + i, jitter=jit)
        if a.degenerate or b.degenerate:
            continue
        row = {"jitter_m": jit, "facets": [a.num_facets, b.num_facets]}
        ests, ts = [], []
        for s in range(args.seeds6d):
            t = time.perf_counter()
            ests.append(iou_uniform(a, b, 200_000, seed=s, device=dev))
            _sync(dev)
            ts.append(time.perf_counter() - t)
        v = np.array([e.iou for e in ests])
        row.update(iou=float(v.mean()), stderr_reported=float(np.mean([e.stderr for e in ests])),
                   stderr_observed=float(v.std(ddof=1)) if len(v) > 1 else float("nan"), seconds=float(np.mean(ts)))
        if args.box_samples > 0:
            t = time.perf_counter()
            row["box_iou_two_seeds"] = [box_iou(a, b, args.box_samples, s, dev) for s in (0, 1)]
            row["box_seconds"] = (time.perf_counter() - t) / 2
        rows.append(row)
    out["iou6d"] = rows
    print(json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    main()
