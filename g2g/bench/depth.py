"""Benchmark of single-view depth observations: ``g2g bench depth [--json] [ARGS]``.

Times :func:`g2g.data.observe.observe` with ``kind = 'depth'`` (posed hand mesh, one 96 x 96 view, ray cast,
segmentation, resampling, anchors) per grasp for each ray engine, on a data root's successful grasps
(heuristic poses when there is none), and checks that the engines see the same number of points.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np
import torch

from g2g.bench import benchmark
from g2g.bench._data import DEFAULT_ROOT, dataset_or_heuristic_grasps


@benchmark("depth", "depth observations: ms per grasp for each ray engine (embree, pure-Python trimesh, torch)")
def run(argv: list[str] | None = None) -> dict:
    """Per (hand, engine) CPU ms per grasp (see the module docstring)."""
    from g2g.data.config import ObservationConfig  # light: g2g bench imports every benchmark module to list them
    from g2g.data.observe import depth_view, observe, posed_hand_mesh, random_camera

    ap = argparse.ArgumentParser(prog="g2g bench depth", description=__doc__.splitlines()[0])
    ap.add_argument("--root", default=DEFAULT_ROOT)
    ap.add_argument("--hands", nargs="+", default=["human", "allegro"])
    ap.add_argument("--object", default="box_000")
    ap.add_argument("--grasps", type=int, default=4)
    ap.add_argument("--engines", nargs="+", default=["embree", "triangle"],
                    help="ray engines (embree, triangle = trimesh's pure Python, torch, trimesh = its default)")
    ap.add_argument("--image-size", type=int, default=ObservationConfig.image_size)
    ap.add_argument("--threads", type=int, default=0, help="torch CPU threads (0 = leave)")
    args = ap.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    out: dict = {"object": args.object, "image_size": args.image_size, "hands": {}}
    for h in args.hands:
        hand, obj, g, src = dataset_or_heuristic_grasps(h, args.object, args.grasps, args.root)
        out["data"] = src
        row: dict = {}
        for engine in args.engines:
            cfg = dataclasses.replace(ObservationConfig(), kind="depth", ray_engine=engine, image_size=args.image_size)
            observe(hand, obj, g[:1], cfg, seed=0)  # warm-up (imports, first BVH)
            c = time.process_time()
            observe(hand, obj, g, cfg, seed=0)
            row[engine] = {"cpu_ms_per_grasp": 1000 * (time.process_time() - c) / len(g)}
            # ray cast alone, and the number of points it saw (same camera for every engine)
            rng = np.random.default_rng(1)
            c = time.process_time()
            seen = []
            for b in range(len(g)):
                cam = random_camera(rng, cfg.camera_distance)
                hp, op = depth_view(posed_hand_mesh(hand, g[b]), obj.mesh, cam, cfg.image_size, 30.0, engine)
                seen.append(len(hp) + len(op))
            row[engine]["view_cpu_ms_per_grasp"] = 1000 * (time.process_time() - c) / len(g)
            row[engine]["points_seen"] = seen
            print(f"{h:8s} {engine:9s} observe {row[engine]['cpu_ms_per_grasp']:8.1f} CPU ms/grasp, view alone "
                  f"{row[engine]['view_cpu_ms_per_grasp']:8.1f}, points seen {seen}", flush=True)
        out["hands"][h] = row
    return out
