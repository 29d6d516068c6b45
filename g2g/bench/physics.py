"""Physics-test throughput (grasps/s) for every built-in hand, on N worker processes.

    g2g bench physics [--json] [-- --grasps 96]   # = python bench/bench_physics.py
    python bench/bench_physics.py                 # 2 workers, 64 grasps per hand
    python bench/bench_physics.py --workers 2 --grasps 128 --hands allegro shadow

Grasps: a quick synthetic set per hand on four procedural objects (cylinder, box, capsule, torus;
palm-facing initialisation from random directions, then a few Adam steps pulling the hand's
contact candidates onto the surface with a penetration penalty), so the set mixes passing and
failing grasps like a real table. The grasps are made before timing; the timing covers
run_physics_test only (torch prep + simulation), with the worker pool started beforehand
(startup is reported separately).

Reports per hand: grasps/s (wall), CPU seconds per grasp in the workers' share, success rate,
mean settle steps, and the reasons.
"""

from __future__ import annotations

import argparse
import dataclasses
import collections
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
import trimesh

from g2g.bench import benchmark
from g2g.geometry import matrix_to_rot6d
from g2g.physics import PhysicsTestConfig, run_physics_test, run_physics_tests, shutdown_pool, start_pool, success_rate

RADIUS, HALF_LEN = 0.035, 0.07


class BenchCylinder:
    """Cylinder along x (COM at origin) with an analytic SDF and one convex part."""

    id = "bench_cylinder"

    def __init__(self, directory: Path):
        m = trimesh.creation.cylinder(radius=RADIUS, height=2 * HALF_LEN, sections=48)
        m.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, [0, 1, 0]))
        self.mesh = m
        self._file = directory / "bench_cylinder.obj"
        m.export(self._file)

    def convex_part_files(self):
        return [self._file]

    def sdf(self, p: torch.Tensor) -> torch.Tensor:
        dr = torch.sqrt(p[..., 1] ** 2 + p[..., 2] ** 2 + 1e-12) - RADIUS
        dx = p[..., 0].abs() - HALF_LEN
        inside = torch.clamp(torch.maximum(dr, dx), max=0)
        outside = torch.sqrt(torch.clamp(dr, min=0) ** 2 + torch.clamp(dx, min=0) ** 2 + 1e-12)
        return inside + outside * ((dr > 0) | (dx > 0))


def make_grasps(hand, obj, n: int, seed: int = 0, steps: int = 60) -> torch.Tensor:
    """Palm-facing initialisation + Adam on contact distance and penetration (bench data only)."""
    gen = torch.Generator().manual_seed(seed)
    approach = torch.nn.functional.normalize(torch.randn(n, 3, generator=gen), dim=-1)  # object -> palm
    z = -approach  # palm normal points at the object
    a = torch.nn.functional.normalize(torch.randn(n, 3, generator=gen), dim=-1)
    y = torch.nn.functional.normalize(a - (a * z).sum(-1, keepdim=True) * z, dim=-1)
    x = torch.cross(y, z, dim=-1)
    g = hand.canonical_g().reshape(1, -1).repeat(n, 1).clone()
    g[:, 3:9] = matrix_to_rot6d(torch.stack([x, y, z], -1))
    size = float(getattr(obj, "size", 2 * RADIUS))
    g[:, 0:3] = approach * (0.5 * size + 0.04)
    lim = hand.joint_limits
    g[:, 9:] = lim[:, 0] + (lim[:, 1] - lim[:, 0]) * (0.15 + 0.2 * torch.rand(n, hand.dof, generator=gen))
    g = g.requires_grad_(True)
    opt = torch.optim.Adam([g], lr=5e-3)
    for _ in range(steps):
        d = obj.sdf(hand.contact_candidates(g))
        pen = torch.relu(-obj.sdf(hand.surface_points(g)))
        loss = d.abs().sum(-1).mean() + 100 * pen.sum(-1).mean()
        opt.zero_grad()
        loss.backward()
        g.grad[:, 3:9] = 0  # keep the orientation
        opt.step()
        with torch.no_grad():
            g[:, 9:] = torch.minimum(torch.maximum(g[:, 9:], lim[:, 0]), lim[:, 1])
    return g.detach()


def bench_objects(names: list[str] | None, tmp: Path) -> list:
    """Objects of the procedural set (default: cylinder, box, capsule, torus -- analytic SDFs, so the
    grasp generation is quick; the torus has several convex parts), else a primitive cylinder."""
    try:
        from g2g.objects import load_object_set  # guarded: its except is the fallback

        objs = load_object_set("procedural")
        return [objs.get(i) for i in (names or ["cylinder_000", "box_000", "capsule_000", "torus_000"])]
    except Exception as err:  # noqa: BLE001 - the bench still runs without the object package
        print(f"(procedural object set unavailable: {err}; using a primitive cylinder)")
        return [BenchCylinder(tmp)]


def _cached_grasps(hand, obj, n: int, seed: int) -> torch.Tensor:
    """make_grasps, cached under $G2G_CACHE/bench_physics (generation is slower than the test)."""
    d = Path(os.environ.get("G2G_CACHE", Path.home() / ".cache" / "g2g")) / "bench_physics"
    f = d / f"{hand.name}-{obj.id}-{n}-{seed}-v2.pt"
    if f.exists():
        return torch.load(f, weights_only=True)  # a tensor: never unpickle code from a cache folder
    g = make_grasps(hand, obj, n, seed=seed)
    d.mkdir(parents=True, exist_ok=True)
    torch.save(g, f)
    return g


def _cpu_seconds() -> float:
    """User+system CPU seconds of this process and its live children (the worker pool)."""
    import psutil

    me = psutil.Process()
    total = sum(me.cpu_times()[:2])
    for child in me.children(recursive=True):
        try:
            total += sum(child.cpu_times()[:2])
        except psutil.NoSuchProcess:
            pass
    return total


@benchmark("physics", "physics-test throughput (grasps/s, CPU ms per grasp) per built-in hand on N workers")
def run(argv: list[str] | None = None) -> dict:
    """The figures as a dict: per hand grasps/s (wall and per CPU), ms per grasp, success, settle steps."""
    ap = argparse.ArgumentParser(prog="g2g bench physics", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--hands", nargs="*", default=None, help="hands (default: every built-in hand)")
    ap.add_argument("--grasps", type=int, default=64, help="grasps per hand")
    ap.add_argument("--workers", type=int, default=2, help="worker processes")
    ap.add_argument("--objects", nargs="*", default=None, help="procedural object ids (default: 4 shapes)")
    ap.add_argument("--early-pass", action="store_true", help="also time PhysicsTestConfig(early_pass=True)")
    ap.add_argument("--before", action="store_true",
                    help="also time the judge before issue 10 (relax_steps=0, exact_penetration=False)")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)  # small ops; more threads only spin against the workers on few cores

    from g2g.hands import registered_spec_paths  # light: g2g bench imports every benchmark module to list them

    names = args.hands or sorted(registered_spec_paths())
    cfg = PhysicsTestConfig(workers=args.workers)
    with tempfile.TemporaryDirectory(prefix="g2g_bench_physics_") as tmp:  # the objects' files go with the run
        return _run(args, names, cfg, Path(tmp))


def _run(args: argparse.Namespace, names: list[str], cfg: PhysicsTestConfig, tmp: Path) -> dict:
    from g2g.hands import load_hand

    objs = bench_objects(args.objects, tmp)
    hands = {n: load_hand(n) for n in names}
    per = max(1, args.grasps // len(objs))
    data = {n: [(o, _cached_grasps(h, o, per, i)) for i, o in enumerate(objs)] for n, h in hands.items()}
    print(f"objects: {[o.id for o in objs]}, {per} grasps per (hand, object)")

    # Start the pool (spawn + imports) and let every worker parse each hand's URDF (cached per
    # process) outside the timings: one-time costs per process, reported separately. (Before
    # 2026-12, the warm-up ran 2 x workers grasps in one task, i.e. in this process, so the worker
    # start-up -- ~2 s CPU per worker with torch imported -- landed in the first hand's timing.)
    t, c0 = time.perf_counter(), _cpu_seconds()
    start_pool(args.workers)
    warm = dataclasses.replace(cfg, batch_size=1)
    for n in names:
        o0, g0 = data[n][0]
        run_physics_test(hands[n], o0, g0[: 2 * args.workers], warm)
    startup, startup_cpu = time.perf_counter() - t, _cpu_seconds() - c0
    res: dict = {"workers": args.workers, "grasps_per_hand": per * len(objs), "objects": [o.id for o in objs],
                 "startup_wall_s": startup, "startup_cpu_s": startup_cpu, "hands": {}}
    print(f"pool start + warm-up ({args.workers} workers, {2 * args.workers} grasps per hand): "
          f"{startup:.1f} s wall, {startup_cpu:.1f} CPU s")
    print("grasps/s (wall) is what you get on this machine now; grasps/s (cpu) = grasps / CPU seconds of")
    print("the run (this process + workers) x workers: the rate on `workers` otherwise idle cores.")
    print(f"{'hand':8s} {'grasps/s':>9s} {'(cpu)':>7s} {'ms/grasp':>9s} {'succ':>6s} {'settle':>7s}  reasons")
    variants = [("", cfg)] + ([("+ep", dataclasses.replace(cfg, early_pass=True))] if args.early_pass else [])
    if args.before:
        variants.append(("-old", dataclasses.replace(cfg, relax_steps=0, exact_penetration=False)))
    for n, h in hands.items():
        for tag, c in variants:
            c0 = _cpu_seconds()
            t = time.perf_counter()
            recs = [r for rs in run_physics_tests(h, data[n], c) for r in rs]
            dt = time.perf_counter() - t
            cpu = _cpu_seconds() - c0
            reasons = collections.Counter(r.reason for r in recs)
            settle = np.mean([r.settle_steps for r in recs])
            print(f"{n + tag:8s} {len(recs) / dt:9.1f} {len(recs) / cpu * args.workers:7.1f} {1000 * cpu / len(recs):9.1f} "
                  f"{success_rate(recs):6.2f} {settle:7.1f}  {dict(reasons)}")
            sys.stdout.flush()
            res["hands"][n + tag] = {"grasps": len(recs), "grasps_per_s_wall": len(recs) / dt,
                                     "grasps_per_s_cpu": len(recs) / cpu * args.workers,
                                     "cpu_ms_per_grasp": 1000 * cpu / len(recs), "success_rate": success_rate(recs),
                                     "settle_steps_mean": float(settle), "reasons": dict(reasons)}
    shutdown_pool()
    return res


def main(argv: list[str] | None = None) -> int:
    run(argv)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
