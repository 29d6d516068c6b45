"""Benchmark grasp synthesis: time per (hand, object) of the optimiser and the physics test, and yield.

    g2g bench synth [--json] [-- --objects 2]    # = python bench/bench_synth.py
    python bench/bench_synth.py --hands human allegro shadow --objects 4 --candidates 96 --iterations 200
    python bench/bench_synth.py --threads 2 --json out.json      # what the 2-core budget sees

Prints per pair: optimiser s, physics s, grasps/s of physics, pass count, and the projected time of
the default dataset (3 hands x 48 objects) at the measured mean per-pair time.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np
import torch

from g2g.bench import benchmark
from g2g.config import load_config


@benchmark("synth", "grasp synthesis per (hand, object): optimiser and physics seconds, yield, dataset projection")
def run(argv: list[str] | None = None) -> dict:
    """The figures as a dict: per-pair rows and the mean per-pair time."""
    ap = argparse.ArgumentParser(prog="g2g bench synth", description=__doc__.splitlines()[0])
    ap.add_argument("--hands", nargs="+", default=["human", "allegro", "shadow"])
    ap.add_argument("--objects", type=int, default=3, help="first N objects (spread over shape types)")
    ap.add_argument("--object-ids", nargs="*", default=None)
    ap.add_argument("--candidates", type=int, default=None)
    ap.add_argument("--iterations", type=int, default=None)
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--workers", type=int, default=None, help="physics worker processes (default: config)")
    ap.add_argument("--set", dest="overrides", action="append", default=[], help="experiment override KEY=VALUE (data.*, objects.*, physics.*)")
    ap.add_argument("--pairs-total", type=int, default=144, help="pairs of the full dataset, for the projection")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)

    from g2g.data.stats import pair_stats  # light: g2g bench imports every benchmark module to list them
    from g2g.experiment import ExperimentConfig
    from g2g.data.synth import synthesize_pair
    from g2g.hands import load_hand
    from g2g.objects import load_object_set

    over = [f"data.rounds={args.rounds}"]
    if args.candidates:
        over.append(f"data.candidates={args.candidates}")
    if args.iterations is not None:
        over.append(f"data.iterations={args.iterations}")
    if args.workers is not None:
        over.append(f"physics.workers={args.workers}")
    exp = load_config(ExperimentConfig, None, over + list(args.overrides))
    cfg = exp.data
    if args.threads:
        torch.set_num_threads(args.threads)
    objset = load_object_set(exp.objects)
    ids = args.object_ids or objset.ids()[: args.objects]
    rows = []
    for h in args.hands:
        hand = load_hand(h)
        for o in ids:
            obj = objset.get(o)
            rs = synthesize_pair(hand, obj, cfg, split=objset.split(o), physics_config=exp.physics)
            st = pair_stats(rs)
            m = rs.meta
            row = {"hand": h, "object": o, "n": len(rs), "pass": st["num_success"], "optimise_s": m["optimise_s"],
                   "physics_s": m["physics_s"], "total_s": m["time_s"], "accept": m["accept_rate"],
                   "pen_mm": 1000 * st["mean_penetration_success_m"],
                   "energy": {k: float(np.median(v)) for k, v in rs.energy.items()}}
            rows.append(row)
            print(f"{h:8s} {o:14s} n={row['n']:4d} pass={row['pass']:4d} opt={row['optimise_s']:6.1f}s "
                  f"phys={row['physics_s']:6.1f}s ({row['n'] / max(1e-9, row['physics_s']):5.1f} g/s) "
                  f"acc={row['accept']:.2f} pen={row['pen_mm']:.2f}mm E~{ {k: round(v, 3) for k, v in row['energy'].items()} }",
                  flush=True)
    mean_t = float(np.mean([r["total_s"] for r in rows]))
    print(f"mean per pair {mean_t:.1f}s -> {args.pairs_total} pairs ~ {mean_t * args.pairs_total / 60:.1f} min; "
          f"pass/pair mean {np.mean([r['pass'] for r in rows]):.1f} min {min(r['pass'] for r in rows)}")
    res = {"config": cfg.toml(), "rows": rows, "mean_pair_s": mean_t,
           "projected_dataset_min": mean_t * args.pairs_total / 60}
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(res, fh, indent=1)
    return res


def main(argv: list[str] | None = None) -> int:
    run(argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())
