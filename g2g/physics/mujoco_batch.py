"""The MuJoCo judge's protocol over a batch of worlds: settle many grasps at once, then branch six pushes each.

Every world is a copy of one hand-frame scene (g2g.physics.hand_frame) differing only in state and push
force. A batch settles up to ``nworld`` runs (grasp x ensemble run) together; each settled state is kept
(``snapshot``) and its six push trials become tasks that refill the worlds as they free up: a trial ends
when its object is past the threshold at a 10-step check (``early_stop``, as mujoco_engine does) or after
``push_steps``; with ``early_stop`` a trial whose grasp already failed an earlier direction is not started
(its displacement is NaN, as the sequential engine leaves it). The run dicts are those of
``mujoco_engine._run_one``, so records follow through ``runner.record_from_run`` / ``majority`` unchanged.

The stepping sits behind :class:`Worlds`: :class:`CpuWorlds` (one ``MjData`` per world, CPU MuJoCo: the
reference, tested in CI) and ``mujoco_warp_engine.WarpWorlds`` (MuJoCo Warp, one GPU launch for all worlds).
A contact or constraint buffer overflow raises :class:`BufferOverflow`: it never becomes a verdict.
"""

from __future__ import annotations

import math
import time
from typing import Any, Callable, Protocol

import numpy as np

from g2g.physics.config import PhysicsTestConfig
from g2g.physics.hand_frame import HandFrameScene, build_scene, relative_angle
from g2g.physics.mujoco_engine import finish_reason, push_outcome
from g2g.physics.record import PhysicsRecord

__all__ = ["Worlds", "CpuWorlds", "BufferOverflow", "run_batch", "judge_batched", "simulate_prepared"]

CHECK_EVERY = 10
"""Control steps between the early-stop checks of a push (mujoco_engine._run_one's ``s % 10``)."""


class BufferOverflow(RuntimeError):
    """A world's contact or constraint buffer overflowed: its contacts were dropped, so no verdict holds."""


class Worlds(Protocol):
    """``nworld`` copies of one hand-frame scene, stepped together; slots index worlds."""

    nworld: int

    def reset(self, slots: np.ndarray, qpos: np.ndarray, ctrl: np.ndarray) -> None:
        """Fresh state in the worlds ``slots``: qpos (n, nq), drive targets ctrl (n, nu), at rest, no push."""

    def set_push(self, slots: np.ndarray, force: np.ndarray) -> None:
        """The push force (n, 3) on the object in the worlds ``slots`` (zeros: none)."""

    def step(self, n: int, live: np.ndarray) -> None:
        """``n`` control steps (substeps physics steps each, object damping + push as generalised forces).
        ``live`` (nworld,) bool: the worlds whose result is read (a backend may step the others or not)."""

    def object_pose(self) -> np.ndarray:
        """(nworld, 7) the object's free-joint pose [p, q_wxyz]; NaN rows where a world blew up."""

    def contacts(self) -> np.ndarray:
        """(nworld,) number of contacts in each world now."""

    def snapshot(self) -> Any:
        """The full integration state of every world (kept where the worlds live)."""

    def restore(self, slots: np.ndarray, snap: Any, rows: np.ndarray) -> None:
        """Worlds ``slots[i]`` take the state of world ``rows[i]`` of ``snap``."""

    def overflow(self) -> str:
        """'' or which buffers overflowed since the last reset of the whole batch."""


class CpuWorlds:
    """Worlds on CPU MuJoCo, one MjData each: the operations of mujoco_engine._run_one, world by world."""

    def __init__(self, scene: HandFrameScene, nworld: int, cfg: PhysicsTestConfig):
        import mujoco

        self.mj = mujoco
        self.model = mujoco.MjModel.from_xml_string(scene.xml)
        self.data = [mujoco.MjData(self.model) for _ in range(nworld)]
        self.nworld, self.scene, self.cfg = nworld, scene, cfg
        self.push = np.zeros((nworld, 3))
        self.spec = mujoco.mjtState.mjSTATE_INTEGRATION

    def reset(self, slots: np.ndarray, qpos: np.ndarray, ctrl: np.ndarray) -> None:
        for s, q, c in zip(slots, qpos, ctrl):
            d = self.data[s]
            self.mj.mj_resetData(self.model, d)
            d.qpos[:] = q
            d.ctrl[:] = c
            self.mj.mj_forward(self.model, d)
            self.push[s] = 0.0

    def set_push(self, slots: np.ndarray, force: np.ndarray) -> None:
        self.push[slots] = force

    def step(self, n: int, live: np.ndarray) -> None:
        sc, cfg = self.scene, self.cfg
        va = sc.obj_dofadr
        lin, ang = cfg.object_linear_damping * sc.mass, cfg.object_angular_damping * sc.inertia_diag
        for w in np.nonzero(live)[0]:
            d, f = self.data[w], self.push[w]
            for _ in range(n * cfg.substeps):
                v = d.qvel[va:va + 6]
                d.qfrc_applied[va:va + 3] = -lin * v[:3] + f
                d.qfrc_applied[va + 3:va + 6] = -ang * v[3:]
                self.mj.mj_step(self.model, d)

    def object_pose(self) -> np.ndarray:
        a = self.scene.obj_qadr
        out = np.array([d.qpos[a:a + 7] for d in self.data])
        bad = ~np.array([np.all(np.isfinite(d.qpos)) for d in self.data])
        out[bad] = np.nan
        return out

    def contacts(self) -> np.ndarray:
        return np.array([d.ncon for d in self.data])

    def snapshot(self) -> np.ndarray:
        out = np.zeros((self.nworld, self.mj.mj_stateSize(self.model, self.spec)))
        for w, d in enumerate(self.data):
            self.mj.mj_getState(self.model, d, out[w], self.spec)
        return out

    def restore(self, slots: np.ndarray, snap: np.ndarray, rows: np.ndarray) -> None:
        for s, r in zip(slots, rows):
            self.mj.mj_setState(self.model, self.data[s], snap[r], self.spec)
            self.mj.mj_forward(self.model, self.data[s])

    def overflow(self) -> str:
        return ""  # CPU MuJoCo grows its arena as needed


def run_batch(worlds: Worlds, scene: HandFrameScene, qpos: np.ndarray, ctrl: np.ndarray, push: np.ndarray,
              cfg: PhysicsTestConfig, timings: dict | None = None) -> list[dict]:
    """The protocol for n <= worlds.nworld runs: qpos (n, nq), ctrl (n, nu), push forces (n, 6, 3) in the hand
    frame. Returns one run dict per run, as mujoco_engine._run_one's. Raises BufferOverflow."""
    n, W = len(qpos), worlds.nworld
    if n > W:
        raise ValueError(f"run_batch: {n} runs for {W} worlds")
    a = scene.obj_qadr
    slots = np.arange(n)
    start = qpos[:, a:a + 7]
    t = time.perf_counter()
    worlds.reset(slots, qpos, ctrl)
    live = np.zeros(W, bool)
    live[:n] = True
    worlds.step(cfg.settle_steps, live)
    _check(worlds)
    pose = worlds.object_pose()[:n]
    ncon = worlds.contacts()[:n]
    snap = worlds.snapshot()
    _add(timings, "settle_s", t)
    t = time.perf_counter()
    finite = np.all(np.isfinite(pose), axis=1)
    drift = np.linalg.norm(pose[:, :3] - start[:, :3], axis=1)
    turn = relative_angle(start[:, 3:], pose[:, 3:])
    pushed = finite & (drift <= cfg.flung_distance)
    disp = np.full((n, 6), np.nan)
    failed_at = np.full(n, 6)  # the first direction seen to fail, per run (6: none yet)
    _pushes(worlds, np.nonzero(pushed)[0], snap, pose[:, :3], push, cfg, disp, failed_at)
    _add(timings, "push_s", t)
    runs = []
    for i in range(n):
        r = dict(reason="", displacement=[math.nan] * 6, settle_displacement=math.nan, settle_rotation=math.nan,
                 num_contacts=0)
        runs.append(r)
        if not finite[i]:
            r["reason"] = "unstable_nan"
            continue
        r.update(settle_displacement=float(drift[i]), settle_rotation=float(turn[i]), num_contacts=int(ncon[i]))
        if not pushed[i]:
            r["reason"] = "flung"
            continue
        for k in range(6):
            if push_outcome(r, k, float(disp[i, k]), cfg):
                break
        finish_reason(r)
    return runs


def _pushes(worlds: Worlds, pushed: np.ndarray, snap: Any, settled: np.ndarray, push: np.ndarray,
            cfg: PhysicsTestConfig, disp: np.ndarray, failed_at: np.ndarray) -> None:
    """The six push trials of every run in ``pushed``, refilling each world as its trial ends; fills disp
    (n, 6) and failed_at (n,). Trials go in run-major order (a grasp's directions in order)."""
    W = worlds.nworld
    task_run = np.repeat(pushed, 6)
    task_dir = np.tile(np.arange(6), len(pushed))
    nxt = 0  # the next task not yet handed out
    run = np.full(W, -1)  # the run whose trial each world holds (-1: idle)
    dirn = np.zeros(W, int)
    done = np.zeros(W, int)  # control steps of that trial so far
    while True:
        idle = np.nonzero(run < 0)[0]
        fill_tasks = np.zeros(0, int)
        while len(fill_tasks) < len(idle) and nxt < len(task_run):
            need = len(idle) - len(fill_tasks)
            window = min(len(task_run), nxt + need + 6)
            cand = np.arange(nxt, window)
            if cfg.early_stop:  # the sequential engine never runs a trial after a failed one
                cand = cand[failed_at[task_run[cand]] >= task_dir[cand]]
            take = cand[:need]
            fill_tasks = np.concatenate([fill_tasks, take])
            nxt = int(take[-1]) + 1 if len(take) == need else window
        if len(fill_tasks):
            fill_slots = idle[:len(fill_tasks)]
            worlds.restore(fill_slots, snap, task_run[fill_tasks])
            worlds.set_push(fill_slots, push[task_run[fill_tasks], task_dir[fill_tasks]])
            run[fill_slots], dirn[fill_slots], done[fill_slots] = task_run[fill_tasks], task_dir[fill_tasks], 0
        live = run >= 0
        if not live.any():
            return
        # every live world sits at one of its checkpoints (multiples of CHECK_EVERY, and push_steps): step to
        # the nearest next one of any of them
        step = int(np.min(np.minimum((done[live] // CHECK_EVERY + 1) * CHECK_EVERY, cfg.push_steps) - done[live]))
        worlds.step(step, live)
        _check(worlds)
        pos = worlds.object_pose()[:, :3]
        done[live] += step
        d = np.full(W, np.nan)
        d[live] = np.linalg.norm(pos[live] - settled[run[live]], axis=1)
        over = ~(d <= cfg.threshold)
        end = live & ((cfg.early_stop & (done % CHECK_EVERY == 0) & over) | (done >= cfg.push_steps))
        disp[run[end], dirn[end]] = d[end]
        lost = end & over
        np.minimum.at(failed_at, run[lost], dirn[lost])
        if end.any():
            worlds.set_push(np.nonzero(end)[0], np.zeros((int(end.sum()), 3)))
        run[end] = -1


def _check(worlds: Worlds) -> None:
    msg = worlds.overflow()
    if msg:
        raise BufferOverflow(msg)


def judge_batched(hand: Any, obj: Any, grasps: Any, cfg: PhysicsTestConfig,
                  open_worlds: Callable[[HandFrameScene, int], Worlds], nworld: int,
                  on_overflow: Callable[[BufferOverflow, int], Callable[[HandFrameScene, int], Worlds]] | None = None,
                  timings: dict | None = None) -> list[PhysicsRecord]:
    """The six-push test of grasps (N, 9 + dof) on batched hand-frame worlds; records as run_mujoco_test's.

    ``open_worlds(scene, nworld)`` makes the worlds (once per call; reused by every batch). On a
    BufferOverflow, ``on_overflow(err, attempt)`` returns the opener to rerun that batch with (larger
    buffers), or raises; without it the overflow propagates. ``timings`` (optional) collects seconds:
    prepare_s, scene_s, open_s, settle_s, push_s."""
    from g2g.physics.runner import object_spec, prepare  # heavy: torch

    if isinstance(hand, str):
        from g2g.hands import load_hand  # heavy: torch, trimesh

        hand = load_hand(hand)
    t = time.perf_counter()
    prep = prepare(hand, obj, grasps, cfg)
    _add(timings, "prepare_s", t)
    ospec = object_spec(obj, cfg) if prep.valid.any() else None
    return simulate_prepared(hand, ospec, prep, cfg, open_worlds, nworld, on_overflow, timings,
                             object_id=str(getattr(obj, "id", "")))


def _add(timings: dict | None, key: str, since: float) -> None:
    if timings is not None:
        timings[key] = timings.get(key, 0.0) + time.perf_counter() - since


def simulate_prepared(hand: Any, ospec: Any, prep: Any, cfg: PhysicsTestConfig,
                      open_worlds: Callable[[HandFrameScene, int], Worlds], nworld: int,
                      on_overflow: Callable[[BufferOverflow, int], Callable[[HandFrameScene, int], Worlds]] | None = None,
                      timings: dict | None = None, object_id: str = "") -> list[PhysicsRecord]:
    """judge_batched after runner.prepare: ``prep`` (runner.Prepared) of the object ``ospec`` (runner.object_spec)."""
    from g2g.physics.runner import ensemble_roots, majority, record_from_run  # heavy: torch

    valid = np.nonzero(prep.valid)[0]
    n_runs = len(valid) * cfg.ensemble
    results: list[dict] = []
    if len(valid):
        t = time.perf_counter()
        try:
            scene = build_scene(hand, ospec, cfg)
        except Exception as err:  # noqa: BLE001 - a grasp never raises (run_mujoco_test: every grasp a sim_error)
            results = [dict(reason="sim_error", detail=f"{type(err).__name__}: {err}")] * n_runs
        else:
            _add(timings, "scene_s", t)
            # runs ensemble-major: run m of every grasp, m = 0, 1, ...
            root7 = np.concatenate([ensemble_roots(prep.root7[valid], m, cfg.ensemble_jitter) for m in range(cfg.ensemble)])
            rows = np.tile(valid, cfg.ensemble)
            qpos, ctrl = scene.initial_state(root7, prep.q_init[rows], prep.q_target[rows])
            push = scene.push_forces(prep.root7[rows], cfg)  # jitter shifts the root, never turns it
            t = time.perf_counter()
            worlds = open_worlds(scene, min(nworld, n_runs))
            _add(timings, "open_s", t)
            for s in range(0, n_runs, worlds.nworld):
                b = slice(s, min(s + worlds.nworld, n_runs))
                attempt = 0
                while True:
                    try:
                        results += run_batch(worlds, scene, qpos[b], ctrl[b], push[b], cfg, timings)
                        break
                    except BufferOverflow as err:
                        if on_overflow is None:
                            raise
                        attempt += 1
                        t = time.perf_counter()
                        worlds = on_overflow(err, attempt)(scene, worlds.nworld)
                        _add(timings, "open_s", t)
    out = []
    by_row = {int(i): [results[m * len(valid) + j] for m in range(cfg.ensemble)] for j, i in enumerate(valid)}
    for i in range(len(prep.valid)):
        rec = PhysicsRecord(success=False, reason="invalid_grasp", index=i, object_id=object_id,
                            hand=str(getattr(hand, "name", "")), penetration=float(prep.penetration[i]),
                            penetration_volume=math.nan if prep.penetration_volume is None else float(prep.penetration_volume[i]),
                            detail=prep.detail[i], strict_reason="failed")
        if prep.valid[i]:
            runs = []
            for r in by_row[i]:
                r = dict(r)
                r.setdefault("settle_steps", cfg.settle_steps)
                runs.append(record_from_run(rec, r, cfg))
            rec = majority(runs)
        out.append(rec)
    return out
