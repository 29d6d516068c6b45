"""The GPU judge (MuJoCo Warp) against CPU MuJoCo in a process pool: grasps/s and verdict agreement.

    python bench/bench_warp.py warm  --hands allegro human shadow                 # compile the kernels once
    python bench/bench_warp.py time  --hands allegro --worlds 1024 4096 16384 --out results/warp.json
    python bench/bench_warp.py probes                                             # agreement on the stored probe grasps
    python bench/bench_warp.py check                                              # hand frame = per-grasp scene (CPU)
    python bench/bench_warp.py prepare --unique 256                               # runner.prepare: CPU against the GPU
    python bench/bench_warp.py stored --data data/g2g-default --worlds 4096 --out results/warp-stored.json
    python bench/bench_warp.py ladder --data data/g2g-default --substeps 2 4 8 16                # converged protocol
    python bench/bench_warp.py profile --hands allegro --objects box_000 --worlds 16384 \
        --variants base determinism=all opt.iterations=10 contacts_per_pair=2             # where a step's time goes

Objects: the procedural set's box_000 (one convex part) and mug_000 (25 parts), ``--objects`` to change.
Grasps: ``--unique`` synthetic contact grasps per (hand, object): the probe pose of g2g.method.pretrained (palm 6-9 cm from the centre,
facing it) slid along its approach line to where the hand comes within 2 mm of the object (bisected), then
every joint set to one fraction of its range, uniform in 60-95 % per grasp (closing the fingers around it).
A mixed workload made the same way for every hand; the CPU judge's success rate on it is in the output.

``time`` for each (hand, object): the CPU pool (run_mujoco_test over ``--pool`` worker processes, 0 = all
cores) on ``--pool-grasps`` grasps, end to end; the GPU judge at each ``--worlds`` W on W grasps (the
unique ones repeated: the simulation does not care), after a 64-world warm-up run, with the time split
into prepare (root poses, squeeze, penetration, on ``--prepare-device``: "auto" = the engine's choice, the GPU that
Warp runs on; done once for the unique grasps after a 64-grasp warm-up and counted per grasp in the end-to-end
rate), opening the worlds (put_model, buffers, CUDA graph capture), settle and
pushes; verdict agreement (paper and strict) of the GPU against the CPU pool on the pool's grasps.
``prepare``: runner.prepare alone (no Warp needed), ms per grasp on the CPU (one thread, as the judge runs it) and
on ``--prepare-device``, and how far the device's Prepared fields are from the CPU's.
``stored``: the stored grasps of a data root (``--data``; its ``--split`` objects, every row, valid or not): per hand,
the CPU pool judges all of them at once (its rate over the whole set), and the GPU judge each object's grasps
tiled to each ``--worlds`` W after an untimed 64-world run that compiles or loads the scene's kernels (its rate
over the set: all grasps over all simulation time, many-part objects included), with
paper and strict verdict agreement on the stored grasps themselves.
``ladder``: the stored grasps judged by the GPU engine at each ``--substeps`` and the verdict flips between each
level and the next finer (the converged protocol: the coarsest level within ``--max-flips`` per 100 grasps).
``profile``: one (hand, object) at ``--worlds`` W, per ``--variants`` entry (``base``, or comma-joined KEY=VALUE
settings as ``--set`` takes them): the worlds reset to the contact grasps and stepped ``--warm-steps`` control steps
into contact, then ms per physics step of the captured graph, contacts and constraint rows per world, solver
iterations per world, and MuJoCo Warp's event trace of one step (its functions' GPU times).
``--set KEY=VALUE`` (any mode that judges on the GPU): ``opt.KEY`` sets a MuJoCo Warp Option field after put_model
(the GPU only: ``opt.iterations``, ``opt.ls_iterations``, ``opt.tolerance``, ``opt.broadphase``); a MujocoWarpConfig
field (``determinism``, ``contacts_per_pair``, ...) or a MujocoEngineConfig field (``iterations``, ``multiccd``, ...:
the scene both engines build) or a PhysicsTestConfig field (``substeps``) replaces it.
``probes``: the same agreement on the stored grasps of g2g/pretrained/probe-*.npz (64 human and 64 shadow
grasps on 8 test objects of the tables' object set). Prints a markdown table; ``--out`` writes the numbers
as JSON.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from g2g.physics import PhysicsTestConfig  # noqa: E402


def contact_grasps(hand, obj, n: int, seed: int) -> np.ndarray:
    """(n, 9 + dof) probe grasps slid toward the object until within 2 mm of it (see the module docstring)."""
    from g2g.method.pretrained import probe_observations
    from g2g.physics.runner import _bounds, _sdf_near

    g = probe_observations(hand, n, seed=seed)
    t0, bounds = g[:, :3].clone(), _bounds(obj)

    def touching(s: torch.Tensor) -> torch.Tensor:
        gs = g.clone()
        gs[:, :3] = t0 * s[:, None]
        return _sdf_near(obj, hand.surface_points(gs), bounds, 0.002).amin(1) < 0.002

    lo, hi = torch.full((n,), 0.05), torch.ones(n)  # bisect the scale of t0 at first contact
    with torch.no_grad():
        for _ in range(10):
            mid = (lo + hi) / 2
            hit = touching(mid)
            lo, hi = torch.where(hit, mid, lo), torch.where(hit, hi, mid)
    g[:, :3] = t0 * lo[:, None]
    lim = hand.joint_limits.float()
    frac = torch.as_tensor(np.random.default_rng(seed + 1).uniform(0.6, 0.95, size=(n, 1)), dtype=torch.float32)
    g[:, 9:] = lim[:, 0] + (lim[:, 1] - lim[:, 0]) * frac  # close the fingers around it
    return g.numpy()


def _pool_judge(args):
    hand, oid, g, cfg, objects = args
    from g2g.objects import load_object_set
    from g2g.physics.mujoco_engine import run_mujoco_test

    key = repr(objects)
    if key not in _OBJECTS:  # the procedural set's first 12, or a data root's object-set Config
        _OBJECTS[key] = load_object_set("procedural", count=12) if objects is None else load_object_set(objects)
    return run_mujoco_test(hand, _OBJECTS[key].get(oid), g, cfg)


_OBJECTS: dict = {}


def cpu_pool(hand: str, oid: str, grasps: np.ndarray, cfg: PhysicsTestConfig, workers: int, chunk: int = 8,
             objects=None):
    """(records, seconds) of run_mujoco_test over a spawn process pool, chunks of ``chunk`` grasps; ``oid`` is one
    object id, or one per grasp (a list), so that one pool judges a whole stored set."""
    import multiprocessing as mp

    oids = oid if isinstance(oid, list) else [oid] * len(grasps)
    jobs, s = [], 0
    while s < len(grasps):  # chunks never straddle two objects
        e = s + 1
        while e < len(grasps) and e - s < chunk and oids[e] == oids[s]:
            e += 1
        jobs.append((hand, oids[s], grasps[s:e], cfg, objects))
        s = e
    with concurrent.futures.ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as pool:
        list(pool.map(_pool_judge, [(hand, oids[0], grasps[:1], cfg, objects)] * workers))  # start + import
        t = time.perf_counter()
        parts = list(pool.map(_pool_judge, jobs))
        dt = time.perf_counter() - t
    return [r for p in parts for r in p], dt


def gpu_judge(hand, obj, prep, n: int, cfg: PhysicsTestConfig, ecfg, opt: dict | None = None) -> tuple[list, dict]:
    """The GPU judge on ``n`` grasps: the prepared unique grasps ``prep`` (runner.Prepared) repeated; (records of
    the first min(n, unique) grasps, timings)."""
    from g2g.physics.mujoco_batch import simulate_prepared
    from g2g.physics.mujoco_warp_engine import warp_opener
    from g2g.physics.runner import object_spec

    m = len(prep.valid)
    reps = -(-n // m)

    def tile(v):
        if v is None:
            return None
        return (v * reps)[:n] if isinstance(v, list) else np.concatenate([v] * reps)[:n]

    tiled = type(prep)(**{k: tile(v) for k, v in vars(prep).items()})
    timings: dict = {}
    opener, grow = warp_opener(cfg, ecfg, opt or OPT)
    t = time.perf_counter()
    recs = simulate_prepared(hand, object_spec(obj, cfg), tiled, cfg, opener, ecfg.worlds, grow, timings)
    timings["total_sim_s"] = time.perf_counter() - t
    return recs[:min(n, m)], timings


OPT: dict = {}
"""MuJoCo Warp Option overrides from ``--set opt.KEY=VALUE`` (main sets it; gpu_judge passes it on)."""
EKW: dict = {}
"""MujocoWarpConfig overrides from ``--set KEY=VALUE`` (main sets it; every mode's engine config takes them)."""


def apply_settings(items: list[str], cfg: PhysicsTestConfig, ecfg_kw: dict) -> tuple[PhysicsTestConfig, dict, dict]:
    """(cfg, MujocoWarpConfig keyword overrides, Option overrides) after KEY=VALUE ``items`` (see ``--set``)."""
    import dataclasses

    from g2g.physics.config import MujocoEngineConfig, MujocoWarpConfig

    def cast(field_type, text: str):
        t = str(field_type)
        if "bool" in t:
            return text.lower() in ("1", "true", "yes")
        if "int" in t:
            return int(text)
        if "float" in t:
            return float(text)
        return text

    warp = {f.name: f for f in dataclasses.fields(MujocoWarpConfig)}
    mj = {f.name: f for f in dataclasses.fields(MujocoEngineConfig)}
    top = {f.name: f for f in dataclasses.fields(PhysicsTestConfig)}
    ekw, opt = dict(ecfg_kw), {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep:
            sys.exit(f"bench_warp.py: --set {item!r}: expected KEY=VALUE")
        if key.startswith("opt."):
            opt[key[4:]] = text
        elif key in warp:
            ekw[key] = cast(warp[key].type, text)
        elif key in mj:
            cfg = dataclasses.replace(cfg, mujoco=dataclasses.replace(cfg.mujoco, **{key: cast(mj[key].type, text)}))
        elif key in top:
            cfg = dataclasses.replace(cfg, **{key: cast(top[key].type, text)})
        else:
            sys.exit(f"bench_warp.py: --set {key!r}: not opt.KEY, a MujocoWarpConfig, MujocoEngineConfig or "
                     "PhysicsTestConfig field")
    return cfg, ekw, opt


def _flat_trace(trace: dict, depth: int, prefix: str = "") -> dict[str, float]:
    """MuJoCo Warp's event trace ({name: (times, sub-trace)}) as {"a.b.c": seconds summed}, ``depth`` levels deep."""
    out = {}
    for k, (times, sub) in trace.items():
        out[prefix + k] = float(sum(times))
        if depth > 1:
            out.update(_flat_trace(sub, depth - 1, prefix + k + "."))
    return out


def _profile(args, cfg: PhysicsTestConfig, prep_dev: str, det: str) -> None:
    """The ``profile`` mode (see the module docstring)."""
    import warp as wp
    from mujoco_warp._src import warp_util

    from g2g.hands import load_hand
    from g2g.objects import load_object_set
    from g2g.physics.mujoco_batch import build_scene
    from g2g.physics.mujoco_warp_engine import MujocoWarpConfig, warp_opener
    from g2g.physics.runner import object_spec

    objs = load_object_set("procedural", count=12)
    results = []
    W = args.worlds[0]
    for h in args.hands:
        hand = load_hand(h)
        for oid in args.objects:
            obj = objs.get(oid)
            g = contact_grasps(hand, obj, args.unique, args.seed)
            for variant in args.variants:
                items = [] if variant == "base" else variant.split(",")
                vcfg, ekw, opt = apply_settings(args.set + items, cfg, dict(worlds=W, device=args.device,
                                                                           determinism=det))
                ecfg = MujocoWarpConfig(**ekw)
                prep, _ = timed_prepare(hand, obj, g, vcfg, prep_dev)
                scene = build_scene(hand, object_spec(obj, vcfg), vcfg)
                ok = np.nonzero(prep.valid)[0]
                rows = np.resize(ok, W)
                qpos, ctrl = scene.initial_state(prep.root7[rows], prep.q_init[rows], prep.q_target[rows])
                t = time.perf_counter()
                worlds = warp_opener(vcfg, ecfg, {**OPT, **opt})[0](scene, W)
                open_s = time.perf_counter() - t
                slots, live = np.arange(W), np.ones(W, bool)
                worlds.reset(slots, qpos, ctrl)
                worlds.step(args.warm_steps, live)
                wp.synchronize()
                t = time.perf_counter()
                worlds.step(args.measure_steps, live)
                wp.synchronize()
                dt = time.perf_counter() - t
                phys = args.measure_steps * vcfg.substeps
                d = worlds.d
                nefc, niter = d.nefc.numpy(), d.solver_niter.numpy()
                ncon = worlds.contacts()
                trace = {}
                if worlds.device.is_cuda:  # CUDA events time the kernels: no trace on Warp's CPU device
                    with wp.ScopedDevice(worlds.device), warp_util.EventTracer(enabled=True) as tracer:
                        with wp.ScopedCapture() as cap:
                            worlds.mjw.step(worlds.m, d)
                        wp.capture_launch(cap.graph)
                        wp.synchronize()
                        trace = tracer.trace()

                res = dict(hand=h, object=oid, worlds=W, variant=variant, settings=args.set + items,
                           ms_per_physics_step=1e3 * dt / phys, world_steps_per_s=W * phys / dt,
                           grasps_per_s_at_1120_steps=W * phys / dt / 1120, open_s=open_s,
                           nconmax=worlds.nconmax, njmax=worlds.njmax, nv=int(worlds.m.nv),
                           is_sparse=bool(getattr(worlds.m, "is_sparse", False)),
                           contacts_per_world=dict(mean=float(ncon.mean()), max=int(ncon.max())),
                           nefc=dict(mean=float(nefc.mean()), max=int(nefc.max())),
                           solver_niter=dict(mean=float(niter.mean()), p50=float(np.median(niter)),
                                             p99=float(np.percentile(niter, 99)), max=int(niter.max())),
                           overflow=worlds.overflow(), trace_ms=_flat_trace(trace, args.trace_depth))
                results.append(res)
                leaves = {k: v for k, v in res["trace_ms"].items() if not any(o.startswith(k + ".") for o in res["trace_ms"])}
                top = sorted(((v, k) for k, v in leaves.items()), reverse=True)[:8]
                print(f"{h} {oid} W={W} {variant}: {res['ms_per_physics_step']:.2f} ms/step "
                      f"({res['world_steps_per_s'] / 1e6:.2f} M world-steps/s), contacts {ncon.mean():.1f}, "
                      f"nefc {nefc.mean():.0f}/{nefc.max()}, solver iters {niter.mean():.1f} (p99 "
                      f"{res['solver_niter']['p99']:.0f}, max {niter.max()}); trace "
                      + ", ".join(f"{k} {v:.2f}" for v, k in top), flush=True)
                print(json.dumps(res), flush=True)
                if args.out:
                    args.out.parent.mkdir(parents=True, exist_ok=True)
                    args.out.write_text(json.dumps(results, indent=1))
                del worlds


def resolve_prepare_device(setting: str, warp_device: str) -> str:
    """--prepare-device: "auto" = the MuJoCo Warp engine's choice (physics.mujoco_warp.prepare_device), or CUDA when
    torch has it and Warp is not installed."""
    if setting != "auto":
        return setting
    from g2g.physics.mujoco_warp_engine import MujocoWarpConfig, available, prepare_device

    if available() == "":  # Warp imports
        return prepare_device(MujocoWarpConfig(device=warp_device))
    return "cuda" if torch.cuda.is_available() else "cpu"


def timed_prepare(hand, obj, g: np.ndarray, cfg: PhysicsTestConfig, device: str):
    """(runner.prepare of g on ``device``, seconds per grasp), after a warm-up call on 64 grasps (the hand's copy
    there, the object's grids, CUDA's start)."""
    from g2g.physics.runner import prepare

    prepare(hand, obj, g[:64], cfg, device=device)
    t = time.perf_counter()
    prep = prepare(hand, obj, g, cfg, device=device)
    return prep, (time.perf_counter() - t) / len(g)


def _prepare_rows(args, cfg: PhysicsTestConfig) -> None:
    """The ``prepare`` mode: CPU against ``--prepare-device`` on the same grasps (see the module docstring)."""
    from g2g.hands import load_hand
    from g2g.objects import load_object_set

    dev = resolve_prepare_device(args.prepare_device, args.device)
    objs = load_object_set("procedural", count=12)
    results, rows = [], []
    for h in args.hands:
        hand = load_hand(h)
        for oid in args.objects:
            obj = objs.get(oid)
            g = contact_grasps(hand, obj, args.unique, args.seed)
            cpu, t_cpu = timed_prepare(hand, obj, g, cfg, "cpu")
            res = dict(hand=h, object=oid, n=len(g), cpu_ms_per_grasp=1e3 * t_cpu, device=dev)
            if dev != "cpu":
                other, t_dev = timed_prepare(hand, obj, g, cfg, dev)
                res.update(device_ms_per_grasp=1e3 * t_dev, same_q_target=float(np.mean(np.all(cpu.q_target == other.q_target, 1))),
                           max_penetration_diff_m=float(np.nanmax(np.abs(cpu.penetration - other.penetration))),
                           max_root7_diff=float(np.nanmax(np.abs(cpu.root7 - other.root7))))
            results.append(res)
            print(json.dumps(res), flush=True)
            dev_ms = f"{res['device_ms_per_grasp']:.3f}" if "device_ms_per_grasp" in res else "-"
            rows.append(f"| {h} | {oid} | {len(g)} | {res['cpu_ms_per_grasp']:.2f} | {dev_ms} | "
                        f"{res.get('same_q_target', float('nan')):.3f} | {res.get('max_penetration_diff_m', float('nan')):.1e} |")
    dname = torch.cuda.get_device_name(torch.device(dev)) if dev.startswith("cuda") else dev
    print(f"\nrunner.prepare: CPU (1 torch thread) and {dev} ({dname})")
    print("| hand | object | grasps | CPU ms/grasp | device ms/grasp | same q_target | max penetration diff (m) |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    print("\n".join(rows))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(results, indent=1))


def _agreement(a, b) -> dict:
    sa, sb = np.array([r.success for r in a]), np.array([r.success for r in b])
    ta, tb = np.array([r.strict_success for r in a]), np.array([r.strict_success for r in b])
    return dict(n=len(a), paper=float((sa == sb).mean()), strict=float((ta == tb).mean()),
                success_cpu=float(sa.mean()), success_gpu=float(sb.mean()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("mode", choices=["warm", "time", "check", "probes", "prepare", "stored", "ladder", "profile"])
    ap.add_argument("--data", type=Path, default=None,
                    help="stored, ladder, warm: the data root (default data/g2g-default; warm uses it only when given)")
    ap.add_argument("--split", default="test", help="stored: which split's objects (train, test or all)")
    ap.add_argument("--max-objects", type=int, default=0, help="stored: at most this many objects a hand (0 = all)")
    ap.add_argument("--max-grasps", type=int, default=0, help="stored: at most this many grasps an object (0 = all)")
    ap.add_argument("--substeps", nargs="+", type=int, default=[2, 4, 8, 16], help="ladder: the substeps levels")
    ap.add_argument("--max-flips", type=float, default=2.0, help="ladder: flips per 100 grasps that count as converged")
    ap.add_argument("--engine", choices=["mujoco_warp", "mujoco"], default="mujoco_warp",
                    help="ladder: the GPU engine, or CPU MuJoCo in a --pool of processes (the same verdicts)")
    ap.add_argument("--hands", nargs="+", default=["allegro", "human", "shadow"])
    ap.add_argument("--objects", nargs="+", default=None,
                    help="object ids (default: box_000 mug_000; stored, ladder and warm --data: every one of --split)")
    ap.add_argument("--jobs", type=int, default=1,
                    help="warm: compile in this many processes at once, one (hand, object) each (NVRTC is one core)")
    ap.add_argument("--worlds", nargs="+", type=int, default=[1024, 4096, 16384])
    ap.add_argument("--unique", type=int, default=512, help="distinct synthetic grasps per (hand, object)")
    ap.add_argument("--pool-grasps", type=int, default=512)
    ap.add_argument("--pool", type=int, default=0, help="CPU pool workers (0 = all cores)")
    ap.add_argument("--device", default="", help="Warp device (MujocoWarpConfig.device)")
    ap.add_argument("--prepare-device", default="auto", help="torch device of runner.prepare (auto: the engine's choice)")
    ap.add_argument("--determinism", choices=["all", "contacts", "none"], default=None,
                    help="MujocoWarpConfig.determinism (default: the config's, \"contacts\")")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--set", nargs="+", default=[], metavar="KEY=VALUE",
                    help="settings of the GPU judge (opt.KEY: MuJoCo Warp Option; see the module docstring)")
    ap.add_argument("--variants", nargs="+", default=["base"], help="profile: base or comma-joined KEY=VALUE each")
    ap.add_argument("--warm-steps", type=int, default=100, help="profile: control steps into contact before timing")
    ap.add_argument("--measure-steps", type=int, default=50, help="profile: control steps timed")
    ap.add_argument("--trace-depth", type=int, default=3, help="profile: levels of MuJoCo Warp's event trace kept")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    args.from_data = args.mode in ("stored", "ladder") or (args.mode == "warm" and args.data is not None)
    args.data = args.data or Path("data/g2g-default")
    if args.objects is None and not args.from_data:
        args.objects = ["box_000", "mug_000"]

    from g2g.hands import load_hand
    from g2g.objects import load_object_set
    from g2g.physics.mujoco_warp_engine import MujocoWarpConfig, available

    cfg = PhysicsTestConfig(workers=1)
    if args.mode != "profile":  # profile applies --set per variant
        cfg, ekw, opt = apply_settings(args.set, cfg, {})
        EKW.update(ekw)
        OPT.update(opt)
    if args.mode == "prepare":
        return _prepare_rows(args, cfg)
    if args.mode != "check" and not (args.mode == "ladder" and args.engine == "mujoco") and available():
        sys.exit(f"bench_warp.py: {available()}")
    prep_dev = resolve_prepare_device(args.prepare_device, args.device)
    det = args.determinism or EKW.pop("determinism", None) or MujocoWarpConfig().determinism
    if args.mode == "probes":
        return _probes(cfg, MujocoWarpConfig(**{**EKW, "worlds": 1024, "device": args.device, "determinism": det}), args.out)
    workers = args.pool or (os.cpu_count() or 1)
    if args.mode == "stored":
        return _stored(args, cfg, prep_dev, det, workers)
    if args.mode == "ladder":
        if OPT:
            sys.exit("bench_warp.py: ladder judges through run_mujoco_warp_test, which takes no opt.KEY settings")
        return _ladder(args, cfg, prep_dev, det)
    if args.mode == "profile":
        return _profile(args, cfg, prep_dev, det)
    if args.mode == "warm" and args.jobs > 1:
        return _warm_parallel(args)
    if args.from_data:  # warm --data: the stored grasps of the data root's objects
        _, objs = _data_objects(args)
    else:
        objs = load_object_set("procedural", count=12)
    results, rows = [], []
    for h in args.hands:
        hand = load_hand(h)
        stored = dict(_stored_sets(args, h)) if args.from_data else {}
        for oid in (list(stored) if args.from_data else args.objects):
            obj = objs.get(oid)
            g = (np.resize(stored[oid], (64, stored[oid].shape[1])) if args.from_data
                 else contact_grasps(hand, obj, 64 if args.mode == "warm" else args.unique, args.seed))
            if args.mode == "check":
                results.append(_check(hand, obj, g[:args.pool_grasps], cfg))
                print(json.dumps(results[-1]), flush=True)
                continue
            prep, prep_per_grasp = timed_prepare(hand, obj, g, cfg, prep_dev)
            t = time.perf_counter()  # compiles the kernels of this (hand, object) unless ~/.cache/warp has them
            gpu_judge(hand, obj, prep, 64, cfg, MujocoWarpConfig(**{**EKW, "worlds": 64, "device": args.device, "determinism": det}))
            warm_s = time.perf_counter() - t
            print(f"warm {h} {oid}: {warm_s:.1f} s (64 worlds, compile included)", flush=True)
            if args.mode == "warm":
                continue
            cpu, t_pool = cpu_pool(h, oid, g[:args.pool_grasps], cfg, workers)
            pool_rate = len(cpu) / t_pool
            for W in args.worlds:
                ecfg = MujocoWarpConfig(**{**EKW, "worlds": W, "device": args.device, "determinism": det})
                recs, tm = gpu_judge(hand, obj, prep, W, cfg, ecfg)
                tm["prepare_s_per_grasp"], tm["prepare_device"], tm["warm_s"] = prep_per_grasp, prep_dev, warm_s
                sim_rate = W / tm["total_sim_s"]
                e2e = 1.0 / (1.0 / sim_rate + prep_per_grasp)
                k = min(len(cpu), len(recs))
                agree = _agreement(cpu[:k], recs[:k])
                res = dict(hand=h, object=oid, worlds=W, sim_grasps_per_s=sim_rate, end_to_end_grasps_per_s=e2e,
                           cpu_pool_grasps_per_s=pool_rate, cpu_pool_workers=workers, timings=tm, agreement=agree,
                           determinism=det, settings=args.set)
                results.append(res)
                print(json.dumps(res), flush=True)
                if args.out:  # after every row: a call stopped at its time limit keeps what it measured
                    args.out.parent.mkdir(parents=True, exist_ok=True)
                    args.out.write_text(json.dumps(results, indent=1))
                rows.append(f"| {h} | {oid} | {W} | {sim_rate:.0f} | {e2e:.0f} | {1e3 * prep_per_grasp:.3f} | {pool_rate:.0f} ({workers}) | "
                            f"{sim_rate / pool_rate:.1f}x | {100 * agree['paper']:.1f} / {100 * agree['strict']:.1f} % "
                            f"(n {agree['n']}) | {tm.get('settle_s', 0):.2f} / {tm.get('push_s', 0):.2f} / "
                            f"{tm.get('open_s', 0):.2f} s |")
    if rows:
        import torch as _t

        dev = _t.cuda.get_device_name(0) if _t.cuda.is_available() else "no CUDA"
        print(f"\n{dev}; CPU pool: run_mujoco_test in {workers} processes; prepare on {prep_dev}")
        print("| hand | object | worlds | GPU sim grasps/s | GPU end to end | prepare ms/grasp | CPU pool grasps/s (workers) "
              "| sim / pool | agreement paper / strict | settle / push / open |")
        print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
        print("\n".join(rows))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(results, indent=1))


def _warm_parallel(args) -> None:
    """``warm --jobs N``: one process per (hand, object), N at once. MuJoCo Warp compiles a scene's kernels with
    NVRTC on one core, kernel after kernel, and a GPU machine has 16: in parallel the first use of a test set takes
    minutes instead of tens of them. They share ~/.cache/warp (Warp writes each module to a temporary folder and
    renames it into place, so two processes making the same module both finish). Children end with this process."""
    import subprocess

    jobs = []
    for h in args.hands:
        oids = [o for o, _ in _stored_sets(args, h)] if args.from_data else args.objects
        jobs += [[sys.executable, __file__, "warm", "--hands", h, "--objects", o, "--seed", str(args.seed)]
                 + (["--data", str(args.data), "--split", args.split] if args.from_data else [])
                 + (["--device", args.device] if args.device else []) for o in oids]
    running: list[subprocess.Popen] = []
    t0, failed = time.perf_counter(), 0
    try:
        while jobs or running:
            while jobs and len(running) < args.jobs:
                running.append(subprocess.Popen(jobs.pop(0)))
            time.sleep(0.5)
            for p in [p for p in running if p.poll() is not None]:
                running.remove(p)
                failed += p.returncode != 0
    finally:
        for p in running:
            p.kill()
    print(f"warm: {failed} failed; {time.perf_counter() - t0:.0f} s in {args.jobs} processes", flush=True)
    if failed:
        sys.exit(1)


def _data_objects(args):
    """(object-set Config, object set) of the data root ``--data``; exits with one line if it is none."""
    from g2g.data.loader import manifest_objects
    from g2g.data.storage import read_manifest
    from g2g.objects import load_object_set

    if not (args.data / "manifest.json").is_file():
        sys.exit(f"bench_warp.py: --data {args.data}: no data root (manifest.json) there")
    ocfg = manifest_objects(args.data, read_manifest(args.data))
    return ocfg, load_object_set(ocfg)


def _stored_sets(args, h: str) -> list[tuple[str, np.ndarray]]:
    """[(object_id, grasps)] of hand ``h`` in the data root ``--data``: its ``--split``, capped as asked."""
    from g2g.data.storage import load_grasps

    sets = []
    for f in sorted((args.data / "grasps" / h).glob("*.npz")):
        rs = load_grasps(f)
        if args.split == "all" or rs.split == args.split:
            g = np.asarray(rs.g, dtype=np.float32)
            sets.append((str(rs.object_id), g[:args.max_grasps] if args.max_grasps else g))
    if args.objects:
        sets = [s for s in sets if s[0] in args.objects]
    sets = sets[:args.max_objects] if args.max_objects else sets
    if not sets:
        sys.exit(f"bench_warp.py: --data {args.data}: no {h} grasps of split {args.split!r}")
    return sets


def _ladder(args, cfg: PhysicsTestConfig, prep_dev: str, det: str) -> None:
    """The ``ladder`` mode: the stored grasps judged by the GPU engine at each ``--substeps`` (the physics step is
    timestep / substeps; MuJoCo's solref is in physics steps, so it follows), and the verdicts that flip between
    one level and the next finer, per 100 grasps. The converged protocol is the coarsest level within
    ``--max-flips`` (issue 31: 2 per 100) of the next finer on both verdicts."""
    import dataclasses

    from g2g.hands import load_hand
    from g2g.physics.judging import judge_many
    from g2g.physics.mujoco_warp_engine import MujocoWarpConfig, run_mujoco_warp_test

    _, objs = _data_objects(args)
    dev = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "no CUDA"
    if args.engine == "mujoco":
        dev = f"CPU MuJoCo, {args.pool or os.cpu_count()} processes"
    levels = sorted(set(args.substeps))
    out: dict = dict(device=dev, data=str(args.data), split=args.split, substeps=levels, settings=args.set, hands={})
    lines = []
    for h in args.hands:
        hand, sets = load_hand(h), _stored_sets(args, h)
        verdicts, seconds = {}, {}
        for k in levels:
            c = dataclasses.replace(cfg, substeps=k)
            t, recs = time.perf_counter(), []
            if args.engine == "mujoco":  # CPU MuJoCo in a process pool: the GPU engine's verdicts, on the CPU
                c = dataclasses.replace(c, engine="mujoco", workers=args.pool or (os.cpu_count() or 1))
                recs = [r for rs in judge_many(hand, [(objs.get(o), g) for o, g in sets], c) for r in rs]
            else:
                for oid, g in sets:
                    ecfg = MujocoWarpConfig(**{**EKW, "worlds": max(64, len(g)), "device": args.device, "determinism": det},
                                            prepare_device=prep_dev)
                    recs += run_mujoco_warp_test(hand, objs.get(oid), g, c, ecfg)
            seconds[k] = time.perf_counter() - t
            verdicts[k] = (np.array([r.success for r in recs]), np.array([r.strict_success for r in recs]))
            print(f"{h} substeps {k}: success {100 * verdicts[k][0].mean():.1f} %, strict "
                  f"{100 * verdicts[k][1].mean():.1f} %, {seconds[k]:.1f} s ({len(recs)} grasps)", flush=True)
        rows = []
        for a, b in zip(levels, levels[1:]):
            n = len(verdicts[a][0])
            fp, fs = int((verdicts[a][0] != verdicts[b][0]).sum()), int((verdicts[a][1] != verdicts[b][1]).sum())
            rows.append(dict(substeps=a, finer=b, grasps=n, flips_paper_per_100=100 * fp / n,
                             flips_strict_per_100=100 * fs / n, success=float(verdicts[a][0].mean()),
                             strict=float(verdicts[a][1].mean()), seconds=seconds[a]))
            lines.append(f"| {h} | {a} -> {b} | {n} | {rows[-1]['flips_paper_per_100']:.1f} | "
                         f"{rows[-1]['flips_strict_per_100']:.1f} | {100 * rows[-1]['success']:.1f} / "
                         f"{100 * rows[-1]['strict']:.1f} % | {seconds[a]:.1f} s |")
        ok = [r["substeps"] for r in rows if max(r["flips_paper_per_100"], r["flips_strict_per_100"]) <= args.max_flips]
        out["hands"][h] = dict(rows=rows, converged_substeps=ok[0] if ok else None,
                               finest=dict(substeps=levels[-1], success=float(verdicts[levels[-1]][0].mean()),
                                           strict=float(verdicts[levels[-1]][1].mean()), seconds=seconds[levels[-1]]))
        print(h, json.dumps(out["hands"][h]), flush=True)
        if args.out:
            args.out.parent.mkdir(parents=True, exist_ok=True)
            args.out.write_text(json.dumps(out, indent=1))
    print(f"\n{dev}; {args.data} split {args.split}; engine {args.engine}, timestep {cfg.timestep:.4f} s")
    print("| hand | substeps -> finer | grasps | flips paper / 100 | flips strict / 100 | success / strict | time |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    print("\n".join(lines))


def _stored(args, cfg: PhysicsTestConfig, prep_dev: str, det: str, workers: int) -> None:
    """The ``stored`` mode (see the module docstring): rates and agreement on a data root's stored grasps."""
    from g2g.hands import load_hand
    from g2g.physics.mujoco_warp_engine import MujocoWarpConfig

    ocfg, objs = _data_objects(args)
    dev = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "no CUDA"
    summary: dict = dict(device=dev, data=str(args.data), split=args.split, cpu_pool_workers=workers, settings=args.set,
                         hands={})
    for h in args.hands:
        hand = load_hand(h)
        sets = _stored_sets(args, h)
        g_all = np.concatenate([g for _, g in sets])
        oid_all = [o for o, g in sets for _ in range(len(g))]
        cpu, t_pool = cpu_pool(h, oid_all, g_all, cfg, workers, objects=ocfg)
        per_w = {W: dict(sim_s=0.0, grasps=0) for W in args.worlds}
        gpu, t_prep, rows = [], 0.0, []
        for oid, g in sets:
            obj = objs.get(oid)
            prep, per = timed_prepare(hand, obj, g, cfg, prep_dev) if len(g) >= 64 else (None, 0.0)
            if prep is None:  # too few grasps for timed_prepare's warm-up: untimed
                from g2g.physics.runner import prepare

                prep = prepare(hand, obj, g, cfg, device=prep_dev)
            t_prep += per * len(g)
            t_obj, sim = time.perf_counter(), {}
            # untimed 64-world run first: a scene's first batch compiles (or loads) its kernels, which is no rate
            gpu_judge(hand, obj, prep, 64, cfg, MujocoWarpConfig(**{**EKW, "worlds": 64, "device": args.device,
                                                                    "determinism": det}))
            warm_s = time.perf_counter() - t_obj
            for W in args.worlds:
                recs, tm = gpu_judge(hand, obj, prep, max(W, len(g)), cfg,
                                     MujocoWarpConfig(**{**EKW, "worlds": max(W, len(g)), "device": args.device, "determinism": det}))
                per_w[W]["sim_s"] += tm["total_sim_s"]
                per_w[W]["grasps"] += max(W, len(g))
                sim[W] = max(W, len(g)) / tm["total_sim_s"]
            gpu += recs[:len(g)]
            rows.append(dict(object=oid, **_agreement(cpu[len(gpu) - len(g):len(gpu)], recs[:len(g)]),
                             sim_grasps_per_s=sim, warm_s=warm_s,
                             wall_s=time.perf_counter() - t_obj))  # wall: compiles included
            print(h, json.dumps(rows[-1]), flush=True)
            if args.out:  # after every object: a call stopped at its time limit (kernel compiles) keeps what it did
                args.out.parent.mkdir(parents=True, exist_ok=True)
                args.out.write_text(json.dumps({**summary, "partial": {h: rows}, "partial_cpu_pool": dict(
                    grasps=len(cpu), grasps_per_s=len(cpu) / t_pool, workers=workers)}, indent=1))
        agree = _agreement(cpu, gpu)
        prep_per_grasp = t_prep / len(g_all)
        res = dict(grasps=len(g_all), objects=len(sets), cpu_pool_grasps_per_s=len(cpu) / t_pool,
                   prepare_ms_per_grasp=1e3 * prep_per_grasp, prepare_device=prep_dev, agreement=agree, per_object=rows,
                   worlds={W: dict(sim_grasps_per_s=v["grasps"] / v["sim_s"],
                                   end_to_end_grasps_per_s=1.0 / (v["sim_s"] / v["grasps"] + prep_per_grasp))
                           for W, v in per_w.items()},
                   disagreements=[(a.object_id, a.index, a.reason, b.reason) for a, b in zip(cpu, gpu)
                                  if (a.success, a.strict_success) != (b.success, b.strict_success)])
        summary["hands"][h] = res
        print(h, json.dumps({k: v for k, v in res.items() if k not in ("per_object", "disagreements")}), flush=True)
        if args.out:  # after every hand: a call stopped at its time limit keeps what it measured
            args.out.parent.mkdir(parents=True, exist_ok=True)
            args.out.write_text(json.dumps(summary, indent=1))
    print(f"\n{dev}; {args.data} split {args.split}; CPU pool: run_mujoco_test in {workers} processes; prepare on {prep_dev}")
    print("| hand | objects | grasps | worlds | GPU sim grasps/s | GPU end to end | CPU pool grasps/s | sim / pool "
          "| agreement paper / strict | success CPU / GPU |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for h, r in summary["hands"].items():
        a = r["agreement"]
        for W, v in r["worlds"].items():
            print(f"| {h} | {r['objects']} | {r['grasps']} | {W} | {v['sim_grasps_per_s']:.0f} | "
                  f"{v['end_to_end_grasps_per_s']:.0f} | {r['cpu_pool_grasps_per_s']:.0f} | "
                  f"{v['sim_grasps_per_s'] / r['cpu_pool_grasps_per_s']:.1f}x | {100 * a['paper']:.1f} / "
                  f"{100 * a['strict']:.1f} % | {100 * a['success_cpu']:.1f} / {100 * a['success_gpu']:.1f} % |")


def _probes(cfg: PhysicsTestConfig, ecfg, out: Path | None) -> None:
    """GPU against CPU MuJoCo on the stored probe grasps, per hand (paper and strict verdict agreement)."""
    from g2g.hands import load_hand
    from g2g.objects import load_object_set, object_set_from_table
    from g2g.physics.mujoco_engine import run_mujoco_test
    from g2g.physics.mujoco_warp_engine import run_mujoco_warp_test

    res = {}
    for f in sorted((Path(__file__).resolve().parents[1] / "g2g/pretrained").glob("probe-*.npz")):
        d = np.load(f)
        h = str(d["source_hand"])
        if h in res:
            continue
        hand = load_hand(h)
        objs = load_object_set(object_set_from_table(json.loads(str(d["object_set"]))))
        cpu, gpu = [], []
        for oid in sorted(set(d["object_id"].tolist())):
            g, obj = d["g"][d["object_id"] == oid], objs.get(oid)
            cpu += run_mujoco_test(hand, obj, g, cfg)
            gpu += run_mujoco_warp_test(hand, obj, g, cfg, ecfg)
        res[h] = _agreement(cpu, gpu)
        res[h]["disagreements"] = [(a.object_id, a.index, a.reason, b.reason) for a, b in zip(cpu, gpu)
                                   if (a.success, a.strict_success) != (b.success, b.strict_success)]
        print(h, json.dumps(res[h]), flush=True)
    if out:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(res, indent=1))


def _check(hand, obj, g: np.ndarray, cfg: PhysicsTestConfig) -> dict:
    """Hand-frame batched CPU worlds against the per-grasp scene (run_mujoco_test): verdicts and distances."""
    from g2g.physics.mujoco_batch import CpuWorlds, judge_batched
    from g2g.physics.mujoco_engine import run_mujoco_test

    t = time.perf_counter()
    a = run_mujoco_test(hand, obj, g, cfg)
    ta = time.perf_counter() - t
    t = time.perf_counter()
    b = judge_batched(hand, obj, g, cfg, lambda sc, n: CpuWorlds(sc, n, cfg), 64)
    tb = time.perf_counter() - t
    dd, ds = [], []
    for x, y in zip(a, b):
        dx, dy = np.array(x.displacement), np.array(y.displacement)
        both = np.isfinite(dx) & np.isfinite(dy)
        dd.append(float(np.max(np.abs(dx[both] - dy[both]), initial=0.0)))
        if np.isfinite(x.settle_displacement):
            ds.append(abs(x.settle_displacement - y.settle_displacement))
    return dict(hand=hand.name, object=str(obj.id), n=len(a), same_reason=sum(x.reason == y.reason for x, y in zip(a, b)),
                same_strict=sum(x.strict_success == y.strict_success for x, y in zip(a, b)),
                max_push_diff_m=max(dd), max_settle_diff_m=max(ds, default=0.0), success=float(np.mean([x.success for x in a])),
                per_grasp_s=ta / len(a), hand_frame_s=tb / len(a))


if __name__ == "__main__":
    main()
