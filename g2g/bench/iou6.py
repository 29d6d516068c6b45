"""Benchmark of the 6-D GWH IoU metric on real 64-contact hulls: ``g2g bench iou6 [--json] [ARGS]``.

Pairs: for each object, source-hand grasp i with target-hand grasp i (successful grasps of a data root;
heuristic poses when there is none), 6-D hulls as the gwh cost builds them (64 contacts, 4 edges,
mu 0.9). Times the adaptive estimator (:func:`g2g.grasp.iou6.iou6`, the metric's default) per pair, and
with ``--old`` the fixed-sample estimator (:func:`g2g.grasp.iou.iou_uniform`, 200k samples per hull) on
the same pairs, with their agreement in units of the combined standard error.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import torch

from g2g.bench import benchmark
from g2g.bench._data import DEFAULT_ROOT, dataset_or_heuristic_grasps
from g2g.costs import GraspBatch
from g2g.grasp.iou import iou_uniform


def _sync(device) -> None:
    if torch.device(device).type == "cuda":
        torch.cuda.synchronize()


@benchmark("iou6", "6-D GWH IoU metric: seconds per real hull pair, adaptive estimator (and --old for the fixed one)")
def run(argv: list[str] | None = None) -> dict:
    """Per-pair figures and their summary (see the module docstring)."""
    from g2g.costs.gwh import GWHCost, GWHCostConfig  # light: g2g bench imports every benchmark module to list them
    from g2g.grasp.iou6 import IoU6Config, iou6

    ap = argparse.ArgumentParser(prog="g2g bench iou6", description=__doc__.splitlines()[0])
    ap.add_argument("--root", default=DEFAULT_ROOT, help="data root with grasps (default: data/g2g-default)")
    ap.add_argument("--hands", default="human,allegro", help="source,target hands")
    ap.add_argument("--objects", nargs="*", default=["box_000", "cylinder_000", "sphere_000"])
    ap.add_argument("--pairs", type=int, default=6, help="pairs per object")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--target-stderr", type=float, default=0.002)
    ap.add_argument("--old", action="store_true", help="also run the fixed-sample estimator (slow: 3-200 s a pair)")
    ap.add_argument("--old-samples", type=int, default=200_000)
    ap.add_argument("--threads", type=int, default=0, help="torch CPU threads (0 = leave)")
    args = ap.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    hs, ht = args.hands.split(",")
    cost = GWHCost(GWHCostConfig(dims=6))
    cfg = IoU6Config(target_stderr=args.target_stderr)
    rows, sources = [], set()
    t_hull = 0.0
    for oid in args.objects:
        hulls = {}
        for h in (hs, ht):
            hand, obj, g, src = dataset_or_heuristic_grasps(h, oid, args.pairs, args.root)
            sources.add(src.split(" (")[0] if "(" in src else src)
            t = time.process_time()
            hulls[h] = cost.hulls(GraspBatch(hand=hand, obj=obj, g=g))
            t_hull += time.process_time() - t
        for i, (a, b) in enumerate(zip(hulls[hs], hulls[ht])):
            if a.degenerate or b.degenerate:
                continue
            seed = len(rows)
            iou6(a, b, cfg, seed, args.device) if not rows else None  # warm-up (first call: allocations, kernels)
            _sync(args.device)
            c, w = time.process_time(), time.perf_counter()
            e = iou6(a, b, cfg, seed, args.device)
            _sync(args.device)
            row = {"object": oid, "pair": i, "facets": [a.num_facets, b.num_facets], "iou": e.iou, "stderr": e.stderr,
                   "samples": [e.num_samples, e.num_samples_b], "cpu_s": time.process_time() - c,
                   "wall_s": time.perf_counter() - w}
            if args.old:
                c = time.process_time()
                o = iou_uniform(a, b, num_samples=args.old_samples, seed=seed + 1000, device=args.device)
                row.update(old_iou=o.iou, old_stderr=o.stderr, old_cpu_s=time.process_time() - c,
                           z=(e.iou - o.iou) / max(1e-12, math.hypot(e.stderr, o.stderr)))
            rows.append(row)
            print(f"{oid:14s} {i:2d} facets {a.num_facets:6d} {b.num_facets:6d}  iou {e.iou:.4f} +- {e.stderr:.4f}  "
                  f"n {e.num_samples:6d} {e.num_samples_b:6d}  {row['cpu_s']:.3f} CPU s {row['wall_s']:.3f} s"
                  + (f" | old {row['old_iou']:.4f} +- {row['old_stderr']:.4f} {row['old_cpu_s']:.1f} CPU s z {row['z']:+.2f}"
                     if args.old else ""), flush=True)
    if not rows:
        return {"pairs": 0, "note": "no non-degenerate pairs"}
    cpu = [r["cpu_s"] for r in rows]
    wall = [r["wall_s"] for r in rows]
    out = {"pairs": len(rows), "device": args.device, "data": sorted(sources), "target_stderr": args.target_stderr,
           "hull_build_cpu_s_per_hull": t_hull / (2 * args.pairs * len(args.objects)),
           "facets_mean": statistics.mean(f for r in rows for f in r["facets"]),
           "cpu_s_mean": statistics.mean(cpu), "cpu_s_max": max(cpu), "wall_s_mean": statistics.mean(wall),
           "wall_s_max": max(wall), "stderr_max": max(r["stderr"] for r in rows), "rows": rows}
    if args.old:
        z = [r["z"] for r in rows]
        out.update(old_cpu_s_mean=statistics.mean(r["old_cpu_s"] for r in rows),
                   old_cpu_s_max=max(r["old_cpu_s"] for r in rows),
                   speedup_cpu=statistics.mean(r["old_cpu_s"] for r in rows) / statistics.mean(cpu),
                   z_mean=statistics.mean(z), z_rms=math.sqrt(statistics.mean(v * v for v in z)),
                   max_abs_iou_diff=max(abs(r["iou"] - r["old_iou"]) for r in rows))
    print(f"{len(rows)} pairs: {out['cpu_s_mean']:.3f} CPU s a pair on average (max {out['cpu_s_max']:.3f}), "
          f"max stderr {out['stderr_max']:.4f}")
    return out
