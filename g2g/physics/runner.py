"""run_physics_test: grasps -> PhysicsRecords, in batches over a process pool.

The torch side (root poses, squeeze targets, penetration) runs here, batched, with the HandModel and
the object's SDF. Workers only get picklable specs (URDF path, convex part files, mass properties)
and numpy arrays; each grasp gets a fresh scene there (cheap: the parsed URDF is cached per
worker), which makes every record depend only on its grasp and the config.

Squeeze (documented choice, after GenDexGrasp's "normal force pose"): hand surface points whose
object SDF is below ``cfg.squeeze_distance`` count as touching; E = sum of their SDF values; each
joint j with dE/dq_j != 0 gets its drive target moved by ``cfg.squeeze`` (rad) in the direction
that lowers E (toward the object): q_target = clamp(q - squeeze * sign(dE/dq)). GenDexGrasp takes
one Adam step of lr 0.5 on the same kind of loss, which is the same sign rule with 0.5 rad; we
default to 0.1 rad. Joints that touch nothing keep their grasp value as target.
"""

from __future__ import annotations

import atexit
import concurrent.futures
import dataclasses
import hashlib
import math
import os
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch

from g2g.physics.config import ENSEMBLE_DIRECTIONS, PhysicsTestConfig
from g2g.runtime import cache_dir, cpu_count
from g2g.physics.record import PhysicsRecord, majority_verdict, run_letter, strict_verdict
from g2g.physics.sim import HandSpec, ObjectSpec, run_chunk, worker_init

# ---------------------------------------------------------------------- specs from models


def hand_spec(hand: Any) -> HandSpec:
    """Picklable spec of a HandModel (name, collision URDF, joint order)."""
    return HandSpec(name=str(getattr(hand, "name", "hand")), urdf_path=str(hand.urdf_path),
                    joint_names=tuple(hand.joint_names))


def _cache_dir() -> Path:
    return cache_dir()


def object_spec(obj: Any, cfg: PhysicsTestConfig) -> ObjectSpec:
    """Picklable spec of a GraspObject: convex part files and mass properties at cfg.density."""
    oid = str(getattr(obj, "id", "object"))
    if hasattr(obj, "convex_part_files"):
        files = tuple(str(f) for f in obj.convex_part_files())
    else:  # write the parts as collision-only files
        parts = obj.convex_parts()
        h = hashlib.sha1()
        for p in parts:
            h.update(np.ascontiguousarray(p.vertices, dtype=np.float64).tobytes())
        d = _cache_dir() / "physics_parts" / f"{oid}-{h.hexdigest()[:12]}"
        d.mkdir(parents=True, exist_ok=True)
        files = []
        for i, p in enumerate(parts):
            f = d / f"part{i:03d}.obj"
            if not f.exists():
                tmp = d / f".part{i:03d}.{os.getpid()}.obj"
                p.export(tmp)
                os.replace(tmp, f)
            files.append(str(f))
        files = tuple(files)
    if not files:
        raise ValueError(f"object {oid!r} has no convex collision parts")
    if hasattr(obj, "mass_properties"):
        mp = obj.mass_properties(cfg.density)
        mass, com, inertia = float(mp["mass"]), np.asarray(mp["com"], float), np.asarray(mp["inertia"], float)
    else:
        m = obj.mesh.copy()
        m.density = cfg.density
        mass, com, inertia = float(m.mass), np.asarray(m.center_mass, float), np.asarray(m.moment_inertia, float)
    if not (mass > 0 and math.isfinite(mass)):
        raise ValueError(f"object {oid!r}: bad mass {mass} (is its mesh watertight?)")
    return ObjectSpec(key=oid, part_files=files, mass=mass, inertia=tuple(inertia.reshape(-1).tolist()),
                      com=tuple(com.reshape(3).tolist()))


# ---------------------------------------------------------------------- torch side


@dataclass
class Prepared:
    """Per-grasp simulator inputs (valid rows only) and measurements made outside the simulator."""

    valid: np.ndarray  # (N,) bool
    detail: list[str]  # (N,) why a row is invalid
    root7: np.ndarray  # (N, 7) hand root [p, q_wxyz] in the object frame (garbage where invalid)
    q_init: np.ndarray  # (N, dof)
    q_target: np.ndarray  # (N, dof) squeezed drive targets
    penetration: np.ndarray  # (N,)
    penetration_volume: np.ndarray | None = None  # (N,) with exact penetration


def _as_tensor(grasps: Any) -> torch.Tensor:
    if isinstance(grasps, torch.Tensor):
        return grasps.detach().to("cpu", torch.float32)
    return torch.as_tensor(np.asarray(grasps, dtype=np.float32))


def _bounds(obj: Any, device: torch.device | str = "cpu") -> torch.Tensor | None:
    mesh = getattr(obj, "mesh", None)
    b = getattr(mesh, "bounds", None)
    return None if b is None else torch.tensor(np.asarray(b), dtype=torch.float32, device=device)


def _sdf_near(obj: Any, pts: torch.Tensor, bounds: torch.Tensor | None, margin: float) -> torch.Tensor:
    """obj.sdf on the points within ``margin`` of the object's bounding box; a large value elsewhere.

    Exact for what is used here (penetration, and sdf < margin): a point outside the box grown by
    margin is farther than margin from the object. Saves most of the cost of mesh SDFs.
    """
    if bounds is None:
        return obj.sdf(pts)
    lo, hi = bounds[0].to(pts) - margin, bounds[1].to(pts) + margin
    mask = ((pts >= lo) & (pts <= hi)).all(-1)
    out = torch.full(pts.shape[:-1], 1.0, dtype=pts.dtype, device=pts.device)  # 1 m: "far"
    if bool(mask.any()):
        out = out.masked_scatter(mask, obj.sdf(pts[mask]))
    return out


CPU_CHUNK, DEVICE_CHUNK = 256, 2048
"""Grasps prepared at once: on the CPU, and on another device (where fewer, larger launches pay)."""


def prepare(hand: Any, obj: Any, grasps: Any, cfg: PhysicsTestConfig, chunk: int = 0,
            device: torch.device | str | None = None) -> Prepared:
    """Root poses, squeezed joint targets and penetration depth for every grasp (torch, batched).

    ``device`` (default: the CPU) is where the torch work runs: a copy of the hand there (the caller's hand is
    never moved), the grasps, the SDFs; the results come back as numpy. ``chunk`` grasps at a time (0: 256 on the
    CPU, 2048 elsewhere; the result does not depend on it). Runs with one torch thread: these are many small ops,
    and with the worker processes busy on every core, torch's intra-op threads spin against them (measured 50x
    slower on 2 cores).
    """
    dev = torch.device("cpu") if device is None else torch.device(device)
    if dev.type == "cuda" and dev.index is None:  # the current GPU, by number: a hand there is used as it is
        dev = torch.device("cuda", torch.cuda.current_device())
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return _prepare(_hand_on(hand, dev), obj, grasps, cfg, chunk or (CPU_CHUNK if dev.type == "cpu" else DEVICE_CHUNK), dev)
    finally:
        torch.set_num_threads(threads)
        if dev.type == "cuda":
            torch.cuda.empty_cache()  # the simulator after it (MuJoCo Warp) allocates on the same GPU outside torch's cache


def _hand_on(hand: Any, dev: torch.device) -> Any:
    """The hand on ``dev``: itself when it is there, else a copy (float32 when brought back to the CPU)."""
    here = getattr(hand, "device", None)
    if here is None or not hasattr(hand, "to"):
        return hand
    if torch.device(here) == dev:
        return hand
    if dev.type != "cpu":
        from g2g.hands.device import hand_on_device  # heavy: the hands package (pytorch_kinematics, trimesh)

        return hand_on_device(hand, dev)
    if hasattr(hand, "cpu_copy"):  # the SDFs and the simulator side are CPU; HandModel.to moves in place, so copy
        return hand.cpu_copy(torch.float32)
    import copy

    return copy.deepcopy(hand).to("cpu", torch.float32)


def _host(x: torch.Tensor) -> np.ndarray:
    return x.detach().double().cpu().numpy()


def _prepare(hand: Any, obj: Any, grasps: Any, cfg: PhysicsTestConfig, chunk: int, dev: torch.device) -> Prepared:
    from g2g.geometry import matrix_to_quat_wxyz

    g = _as_tensor(grasps)
    dof = len(hand.joint_names)
    pdim = 9 + dof
    if g.ndim == 1:
        g = g[None]
    if g.ndim != 2 or g.shape[1] != pdim:
        raise ValueError(f"grasps must have shape (N, {pdim}) for hand {getattr(hand, 'name', '?')!r}, got {tuple(g.shape)}")
    n = g.shape[0]
    valid = torch.isfinite(g).all(dim=1).numpy()
    detail = ["" if v else "non-finite grasp parameters" for v in valid]
    r6 = g[:, 3:9]
    degenerate = (r6[:, 0:3].norm(dim=1) < 1e-6) | (r6[:, 3:6].norm(dim=1) < 1e-6)
    for i in np.nonzero(valid & degenerate.numpy())[0]:
        valid[i] = False
        detail[i] = "degenerate rotation (zero 6D column)"
    root7 = np.zeros((n, 7))
    root7[:, 3] = 1.0
    q_init = np.zeros((n, dof))
    q_target = np.zeros((n, dof))
    pen = np.full(n, math.nan)
    idx = np.nonzero(valid)[0]
    lim = getattr(hand, "joint_limits", None)
    lim = None if lim is None else torch.as_tensor(lim).to(dev, torch.float32)
    bounds = _bounds(obj, dev)
    exact = cfg.exact_penetration and hasattr(hand, "link_geometry") and hasattr(hand, "link_pose_tensor")
    vol = np.full(n, math.nan) if exact and len(idx) else None
    for s in range(0, len(idx), chunk):
        rows = idx[s:s + chunk]
        gb = g[torch.as_tensor(rows)].to(dev).requires_grad_(True)
        with torch.enable_grad():
            pts = hand.surface_points(gb)
            sdf = _sdf_near(obj, pts, bounds, cfg.squeeze_distance)
            near = (sdf < cfg.squeeze_distance).to(sdf.dtype)
            energy = (sdf * near).sum()
            grad = torch.autograd.grad(energy, gb, allow_unused=True)[0] if energy.requires_grad else None
        with torch.no_grad():
            q = gb[:, 9:].detach()
            if grad is None:
                grad = torch.zeros_like(gb)
            gq = grad[:, 9:]
            dq = -cfg.squeeze * torch.sign(gq) * (gq.abs() > 1e-9)
            qt = q + dq
            if lim is not None:
                qt = torch.minimum(torch.maximum(qt, lim[:, 0]), lim[:, 1])
            T = hand.root_pose(gb.detach()).detach().to(torch.float64)
            root7[rows, :3] = _host(T[:, :3, 3])
            root7[rows, 3:] = _host(matrix_to_quat_wxyz(T[:, :3, :3]))
            q_init[rows] = _host(q)
            q_target[rows] = _host(qt)
            pen[rows] = _host(torch.clamp(-sdf.detach(), min=0).amax(dim=1))
        if vol is not None:
            from g2g.physics.penetration import hand_penetration

            depth, volume = hand_penetration(hand, obj, gb.detach())
            pen[rows] = np.maximum(pen[rows], _host(depth))  # the surface sample is a lower bound of it
            vol[rows] = _host(volume)
    return Prepared(valid=valid, detail=detail, root7=root7, q_init=q_init, q_target=q_target, penetration=pen,
                    penetration_volume=vol)


# ---------------------------------------------------------------------- pool

_POOL: ProcessPoolExecutor | None = None
_POOL_SIZE = 0
_POOL_PID = 0


def _num_workers(workers: int) -> int:
    if workers and workers > 0:
        return workers
    return cpu_count()


def _get_pool(n: int) -> ProcessPoolExecutor:
    global _POOL, _POOL_SIZE, _POOL_PID
    if _POOL_PID != os.getpid():  # this process's first pool (a forked child's inherited one is not ours to use or stop)
        _POOL, _POOL_SIZE, _POOL_PID = None, 0, os.getpid()
        _stop_pool_before_multiprocessing_joins()
    if _POOL is None or _POOL_SIZE != n:
        shutdown_pool()
        import multiprocessing as mp

        _POOL = ProcessPoolExecutor(max_workers=n, mp_context=mp.get_context("spawn"), initializer=worker_init,
                                    initargs=(os.getpid(),))
        _POOL_SIZE = n
    return _POOL


def _stop_pool_before_multiprocessing_joins() -> None:
    """A process started by multiprocessing (a sweep's stage worker) ends without atexit handlers; on the way
    out it joins its live child processes, and the pool's idle workers never exit: it would hang forever.
    A multiprocessing finalizer runs before those joins; its priority (100) puts it before the finalizers that
    close multiprocessing queues (10), which the pool needs to stop. Registered once per process, with its
    first pool (a forked child starts with an empty finalizer registry)."""
    from multiprocessing import util

    util.Finalize(None, shutdown_pool, exitpriority=100)


def _result(future: Any, poll_s: float = 1.0) -> Any:
    """``future.result()``, waking up every ``poll_s``: a Ctrl-C that the kernel hands to one of the pool's
    threads runs its Python handler only when the main thread next runs (g2g.experiments.runner likewise)."""
    while True:
        try:
            return future.result(timeout=poll_s)
        except concurrent.futures.TimeoutError:  # the builtin TimeoutError from Python 3.11 on
            continue


def start_pool(workers: int = 0) -> int:
    """Start the worker processes now (spawn + SAPIEN import, ~0.5-2 s CPU each, once per process
    lifetime) instead of inside the first run_physics_test call; returns the worker count.
    0 = one per CPU core; 1 starts nothing (the test then runs in this process)."""
    n = _num_workers(workers)
    if n > 1:
        pool = _get_pool(n)
        for f in [pool.submit(worker_init) for _ in range(2 * n)]:
            f.result()
    return n


def shutdown_pool() -> None:
    """Stop the worker processes (they are otherwise kept for the next call)."""
    global _POOL, _POOL_SIZE
    if _POOL is not None and _POOL_PID == os.getpid():
        _POOL.shutdown(wait=True, cancel_futures=True)
    _POOL, _POOL_SIZE = None, 0


atexit.register(shutdown_pool)


# ---------------------------------------------------------------------- API

def run_physics_tests(hand: Any, jobs: Sequence[tuple[Any, Any]], cfg: PhysicsTestConfig,
                      workers: int | None = None) -> list[list[PhysicsRecord]]:
    """The SAPIEN engine: several objects at once (one pool for all), jobs = [(obj, grasps), ...] -> records per
    job. Callers go through g2g.physics.judging, which picks the engine [physics] names."""
    if not isinstance(cfg, PhysicsTestConfig):
        raise TypeError("run_physics_tests needs a PhysicsTestConfig (the [physics] table): no silent default")
    if isinstance(hand, str):
        from g2g.hands import load_hand

        hand = load_hand(hand)
    hspec = hand_spec(hand)
    bs = max(1, cfg.batch_size)
    nw = _num_workers(cfg.workers if workers is None else workers)
    total = sum(len(g) for _, g in jobs)
    pool = _get_pool(nw) if nw > 1 and total > bs else None
    out: list[list[PhysicsRecord]] = []
    tasks = []  # (job index, row indices, future or args)
    for j, (obj, grasps) in enumerate(jobs):
        prep = prepare(hand, obj, grasps, cfg)
        n = len(prep.valid)
        oid = str(getattr(obj, "id", ""))
        recs = [
            PhysicsRecord(success=False, reason="invalid_grasp", detail=prep.detail[i], index=i,
                          object_id=oid, hand=hspec.name, penetration=float(prep.penetration[i]),
                          penetration_volume=math.nan if prep.penetration_volume is None else float(prep.penetration_volume[i]),
                          strict_reason="failed")
            for i in range(n)
        ]
        out.append(recs)
        idx = np.nonzero(prep.valid)[0]
        if len(idx) == 0:
            continue
        ospec = object_spec(obj, cfg)
        for m in range(cfg.ensemble):
            root7 = ensemble_roots(prep.root7, m, cfg.ensemble_jitter)
            for s in range(0, len(idx), bs):
                rows = idx[s:s + bs]
                args = (hspec, ospec, cfg, root7[rows], prep.q_init[rows], prep.q_target[rows])
                # submit at once: workers simulate while the next object's torch prep runs here
                tasks.append((j, rows, pool.submit(run_chunk, *args) if pool is not None else args))

    results = []
    broken = False
    for _, rows, item in tasks:
        if pool is None:
            results.append(run_chunk(*item))
            continue
        try:
            results.append(_result(item))
        except BrokenProcessPool as err:  # a worker died (e.g. a crash inside PhysX)
            broken = True
            results.append([dict(reason="sim_error", detail=f"worker died: {err}")] * len(rows))
        except Exception as err:  # noqa: BLE001
            results.append([dict(reason="sim_error", detail=f"{type(err).__name__}: {err}")] * len(rows))
    if broken:
        shutdown_pool()

    runs: dict[tuple[int, int], list[PhysicsRecord]] = {}  # (job, row) -> its runs, in task order = run order
    for (j, rows, _), res in zip(tasks, results):
        for i, r in zip(rows, res):
            runs.setdefault((j, int(i)), []).append(record_from_run(out[j][i], r, cfg))
    for (j, i), recs in runs.items():
        out[j][i] = majority(recs)
    return out


def ensemble_roots(root7: np.ndarray, run: int, jitter: float) -> np.ndarray:
    """Hand root poses of ensemble run ``run``: run 0 as stored, run m >= 1 shifted by ``jitter`` along direction m."""
    if run == 0:
        return root7
    d = np.asarray(ENSEMBLE_DIRECTIONS[run - 1], dtype=np.float64)
    shifted = root7.copy()
    shifted[:, :3] += jitter * d / np.linalg.norm(d)
    return shifted


def record_from_run(base: PhysicsRecord, r: dict, cfg: PhysicsTestConfig) -> PhysicsRecord:
    """One simulated run's record: the measurements made outside the simulator (base) plus the worker's result."""
    rec = dataclasses.replace(base)
    rec.reason = r.get("reason", "sim_error")
    rec.success = rec.reason == "ok"
    rec.detail = r.get("detail", "")
    rec.displacement = [float(x) for x in r.get("displacement", [math.nan] * 6)]
    for k in ("settle_displacement", "settle_rotation", "joint_error"):
        setattr(rec, k, float(r.get(k, math.nan)))
    rec.num_contacts = int(r.get("num_contacts", 0))
    rec.settle_steps = int(r.get("settle_steps", 0))
    rec.strict_success, rec.strict_reason = strict_verdict(
        rec.success, rec.penetration, rec.settle_displacement, rec.settle_rotation, cfg)
    rec.runs = run_letter(rec.success, rec.strict_success)
    return rec


def majority(runs: list[PhysicsRecord]) -> PhysicsRecord:
    """The ensemble's record: success and strict success by majority of the runs, the measurements and
    reasons of the first run that agrees with both verdicts (one always does: more passes than S runs
    means a P run, and so on)."""
    letters = "".join(r.runs for r in runs)
    success, strict_success = majority_verdict(letters)
    rep = next(r for r in runs if r.success == success and r.strict_success == strict_success)
    return dataclasses.replace(rep, runs=letters)


def run_physics_test(hand: Any, obj: Any, grasps: Any, cfg: PhysicsTestConfig,
                     workers: int | None = None) -> list[PhysicsRecord]:
    """Six-push success test of every grasp (N, param_dim) of ``hand`` on ``obj``; one record per row.

    ``hand`` is a HandModel or a registered hand name; ``obj`` a GraspObject. Invalid rows (NaN,
    degenerate rotation) and simulator blow-ups give failed records, never an exception; only a
    wrongly shaped array raises ValueError. ``workers`` overrides ``cfg.workers``.
    """
    return run_physics_tests(hand, [(obj, grasps)], cfg, workers)[0]
