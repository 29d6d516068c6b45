"""Run a sweep: resolve every run, share equal stages, skip finished ones, write each run's folder.

Layout under the output root (default ``runs``)::

    stages/<kind>-<hash>/            one folder per distinct stage (shared by every run and sweep using it)
        done.json                    written atomically once the stage function returned: its result dict
        log.txt                      what the stage printed
    <sweep>/<run>/                   one folder per run (row, or row.column)
        config.toml                  the fully resolved config
        stages.json                  role -> stage id and folder
        metrics.json                 the terminal stage's metrics plus table bookkeeping (see g2g.eval.evaluate)

A stage whose ``done.json`` exists is never run again; one without is called again and resumes from its
own checkpoints. A stage runs under an exclusive lock of its folder (``.lock``), so two sweeps sharing a store
never train one stage at once: the second waits, then takes the first's result. With ``workers > 1``
independent stages run in forked worker processes that die with the runner (PR_SET_PDEATHSIG), so killing the
sweep kills its workers.
"""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import json
import multiprocessing
import multiprocessing as mp
import os
import signal
import sys
import threading
import time
import traceback
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator

import torch

from g2g.atomic import atomic_write_text
from g2g.config import save_config, to_dict
from g2g.experiments.stages import STAGES, StageFn, StageNode, load_stage_modules, run_graph
from g2g.experiments.sweep import Run, Sweep, SweepError, resolve_run
from g2g.runtime import cpu_count, die_with_parent
from g2g.train.trainer import TrainingInterrupted

__all__ = ["PlannedRun", "plan_sweep", "run_sweep", "format_plan", "DONE", "sweep_dir"]

DONE = "done.json"


@dataclass
class PlannedRun:
    """A run with its resolved config and stage nodes."""

    run: Run
    cfg: Any
    nodes: list[StageNode]
    folder: Path

    @property
    def roles(self) -> dict[str, StageNode]:
        return {n.label: n for n in self.nodes}


def sweep_dir(sweep: Sweep, root: Path) -> Path:
    """The sweep's folder of run folders: root/<out or file stem>[-smoke]."""
    name = sweep.out or sweep.path.stem
    return Path(root) / (f"{name}-smoke" if sweep.smoke else name)


def plan_sweep(sweep: Sweep, runs: list[Run], root: Path) -> list[PlannedRun]:
    """Resolve each run's config (output_dir = its run folder) and build its stage nodes."""
    out = []
    base = sweep_dir(sweep, root)
    for run in runs:
        folder = base / run.name
        run2 = Run(**{**run.__dict__, "overrides": run.overrides + [f'output_dir="{folder.as_posix()}"']})
        cfg = resolve_run(run2, sweep.path)
        out.append(PlannedRun(run, cfg, run_graph(cfg, sweep.target), folder))
    return out


def _flat(tree: Any, prefix: str = "") -> dict[str, Any]:
    if not isinstance(tree, dict):
        return {prefix: tree}
    out: dict[str, Any] = {}
    for k, v in tree.items():
        key = f"{prefix}.{k}" if prefix else k
        out.update(_flat(v, key) if isinstance(v, dict) else {key: v})
    return out


def format_plan(sweep: Sweep, planned: list[PlannedRun], root: Path, stages: dict[str, StageFn] | None = None) -> str:
    """The --dry-run text: per run, what differs from the base config and which stages it shares or reuses."""
    if stages is None:
        load_stage_modules()
        stages = STAGES
    store = Path(root) / "stages"
    lines = [f"sweep {sweep.path} ({sweep.title}): {len(planned)} runs{' [smoke]' if sweep.smoke else ''}"]
    if not planned:
        return lines[0]
    ref = _flat(to_dict(resolve_run(sweep.base_run(), sweep.path)))
    ref.pop("output_dir", None)
    users: dict[str, list[str]] = {}
    for p in planned:
        for n in p.nodes:
            users.setdefault(n.id, []).append(p.run.name)
    for p in planned:
        flat = _flat(to_dict(p.cfg))
        flat.pop("output_dir", None)
        keys = [k for k in sorted(set(flat) | set(ref)) if flat.get(k) != ref.get(k)]
        switched = [k[:-5] for k in keys if k.endswith(".name")]  # a component switch: show only its name
        keys = [k for k in keys if k.endswith(".name") or not any(k.startswith(c + ".") for c in switched)]
        diff = [f"{k}={json.dumps(flat.get(k))}" for k in keys]
        lines.append(f"\n{p.run.name}  ({p.run.row_label}{' / ' + p.run.column_label if p.run.column else ''})")
        lines.append("  vs base: " + (", ".join(diff) if diff else "(nothing)"))
        for n in p.nodes:
            done = (store / n.id / DONE).exists()
            others = [u for u in users[n.id] if u != p.run.name]
            state = "done" if done else ("missing function" if n.kind not in stages else "to run")
            share = f"shared with {', '.join(others)}" if others else "own"
            lines.append(f"  {n.label:<15} {n.id:<32} {state:<16} {share}")
    uniq = {n.id: n for p in planned for n in p.nodes}
    by_kind: dict[str, int] = {}
    for n in uniq.values():
        by_kind[n.kind] = by_kind.get(n.kind, 0) + 1
    todo = sum(1 for i in uniq if not (store / i / DONE).exists())
    lines.append(f"\n{len(uniq)} distinct stages ({', '.join(f'{k} {v}' for k, v in by_kind.items())}); "
                 f"{todo} to run, {len(uniq) - todo} done, under {store}")
    return "\n".join(lines)


# ----------------------------------------------------------------------------- execution


def _interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


def _stop_on_sigterm() -> Any:
    """SIGTERM stops a parallel sweep the way Ctrl-C does (its stages checkpoint), instead of killing the runner
    and, with it, every worker mid-step. It matters most for a sweep started in the background (`nohup g2g
    sweep ... &`), where the shell makes the runner ignore SIGINT: `kill PID` is then the way to stop it.
    Returns the handler it replaced (None off the main thread, where signals cannot be handled)."""
    if threading.current_thread() is not threading.main_thread():
        return None
    return signal.signal(signal.SIGTERM, _interrupt)


def _init_worker(parent: int | None = None, threads: int = 1) -> None:
    """Worker initializer: the kernel kills this process when the runner (pid ``parent``) dies, and a worker that
    finds its runner already gone exits at once (g2g.runtime.die_with_parent, with SIGKILL). Torch gets this
    worker's share of the CPUs, ``threads``, and so does everything that asks g2g.runtime.cpu_count (``$G2G_CPUS``:
    an eval stage's physics pool): N workers with every CPU each would oversubscribe the machine N times."""
    die_with_parent(parent, signal.SIGKILL)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # not the runner's (_stop_on_sigterm): a stage handles its own
    os.environ["G2G_CPUS"] = str(threads)
    torch.set_num_threads(threads)


SIGNAL_POLL_S = 1.0
"""How often the runner's main thread wakes up while its stages run, to act on a pending Ctrl-C / SIGINT."""

STOP_GRACE_S = 120.0
"""How long an interrupted sweep waits for its workers to stop (a training stage writes a checkpoint first)."""


def _stop_workers(pool: ProcessPoolExecutor, grace: float = STOP_GRACE_S) -> None:
    """Stop a sweep's worker processes when the sweep itself is interrupted. A signal to the runner alone (`kill -INT`)
    never reaches them, and leaving the pool normally would wait for every running stage to end: drop the queued
    stages and send each live worker SIGTERM once a second (a training stage checkpoints and stops, as under
    `g2g train`, and ignores the repeats; an idle worker or another stage ends at once), for up to ``grace``
    seconds; then kill what is left."""
    workers = multiprocessing.active_children()
    pool.shutdown(wait=False, cancel_futures=True)
    deadline = time.time() + grace
    while time.time() < deadline:
        alive = [proc for proc in workers if proc.is_alive()]
        if not alive:
            break
        for proc in alive:
            with contextlib.suppress(ProcessLookupError):
                os.kill(proc.pid, signal.SIGTERM)
        alive[0].join(1.0)
    for proc in workers:
        if proc.is_alive():
            proc.kill()
        proc.join()


_ACTIVE: dict[str, StageFn] = {}
"""The stage table of the running sweep; forked workers inherit it, so stage functions need not pickle."""


def _execute_in_worker(kind: str, *args: Any) -> dict[str, Any]:
    return _execute(kind, _ACTIVE[kind], *args)


def _read_done(stage_dir: Path) -> dict[str, Any] | None:
    try:
        return json.loads((stage_dir / DONE).read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None


LOCK = ".lock"


@contextlib.contextmanager
def stage_lock(stage_dir: Path, log: Callable[[str], None] = print) -> Iterator[None]:
    """Hold ``stage_dir/.lock`` exclusively for the block, waiting (and saying so once) while another process
    holds it. A ``flock``: the kernel releases it when its holder dies, so a killed sweep leaves none behind."""
    with open(Path(stage_dir) / LOCK, "a+") as fh:
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.seek(0)
            holder = fh.read().strip() or "another process"
            log(f"  wait  {Path(stage_dir).name}: another g2g sweep is running it ({holder})")
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
        fh.seek(0)
        fh.truncate()
        fh.write(f"pid {os.getpid()} since {time.strftime('%Y-%m-%dT%H:%M:%S')}")
        fh.flush()
        try:
            yield
        finally:
            fcntl.flock(fh.fileno(), fcntl.LOCK_UN)


def _execute(kind: str, fn: StageFn, cfg: Any, stage_dir: str, inputs: dict[str, dict[str, Any]],
             node_hash: str, view: dict[str, Any]) -> dict[str, Any]:
    """Run one stage function under its folder's lock, capture its prints in log.txt, write done.json
    atomically; a stage that another process finished while this one waited for the lock is not run again."""
    sdir = Path(stage_dir)
    sdir.mkdir(parents=True, exist_ok=True)
    with stage_lock(sdir, lambda line: print(line, file=sys.stderr, flush=True)):
        done = _read_done(sdir)
        if done is not None:
            return done["result"]
        return _execute_unlocked(kind, fn, cfg, sdir, inputs, node_hash, view)


def _execute_unlocked(kind: str, fn: StageFn, cfg: Any, sdir: Path, inputs: dict[str, dict[str, Any]],
                      node_hash: str, view: dict[str, Any]) -> dict[str, Any]:
    t0 = time.time()
    with open(sdir / "log.txt", "a") as log, contextlib.redirect_stdout(log), contextlib.redirect_stderr(log):
        print(f"--- {kind} {node_hash} started {time.strftime('%Y-%m-%d %H:%M:%S')}", flush=True)
        try:
            result = fn(cfg, sdir, inputs)
        except BaseException:
            traceback.print_exc(file=log)
            raise
        if not isinstance(result, dict):
            raise TypeError(f"stage function for {kind!r} returned {type(result).__name__}, expected a dict")
        print(f"--- finished in {time.time() - t0:.1f} s", flush=True)
    record = {"kind": kind, "hash": node_hash, "view": view, "result": result,
              "seconds": time.time() - t0, "finished": time.strftime("%Y-%m-%dT%H:%M:%S")}
    atomic_write_text(sdir / DONE, json.dumps(record, indent=2, default=str))
    return result


@dataclass
class SweepOutcome:
    """What a sweep did."""

    ran: list[str] = field(default_factory=list)
    """Stage ids run now."""
    reused: list[str] = field(default_factory=list)
    """Stage ids found done."""
    failed: dict[str, str] = field(default_factory=dict)
    """Stage id -> one-line error."""
    runs_done: list[str] = field(default_factory=list)
    """Runs whose metrics.json was written."""

    @property
    def ok(self) -> bool:
        return not self.failed


def run_sweep(sweep: Sweep, runs: list[Run], root: Path | str = "runs", workers: int = 1,
              stages: dict[str, StageFn] | None = None, log: Callable[[str], None] | None = None,
              data_base: Path | str | None = None) -> SweepOutcome:
    """Run every stage the runs need (each distinct one once), then write each run's folder.

    ``data_base``: a relative ``data.root`` is taken under this folder instead of the current one (``g2g run
    --out X`` keeps its dataset in X). Only where the stages run: the stage hashes, made from the configs as
    written, do not change."""
    if stages is None:
        load_stage_modules()
        stages = STAGES
    log = log or (lambda s: print(s, file=sys.stderr, flush=True))
    root = Path(root)
    store = root / "stages"
    planned = plan_sweep(sweep, runs, root)
    nodes: dict[str, StageNode] = {}
    cfg_of: dict[str, Any] = {}
    for p in planned:
        for n in p.nodes:
            if n.id not in nodes:
                nodes[n.id] = n
                cfg_of[n.id] = _under(p.cfg, data_base)
    missing = sorted({n.kind for n in nodes.values() if n.kind not in stages and not (store / n.id / DONE).exists()})
    if missing:
        raise SweepError(f"{sweep.path}: no stage function for {', '.join(map(repr, missing))} "
                         "(register it in g2g.experiments.stages.STAGES)")
    outcome = SweepOutcome()
    results: dict[str, dict[str, Any]] = {}
    for i, n in nodes.items():
        rec = _read_done(store / i)
        if rec is not None:
            results[i] = rec["result"]
            outcome.reused.append(i)
    pending = [i for i in nodes if i not in results]
    log(f"g2g sweep {sweep.path.name}: {len(planned)} runs, {len(nodes)} distinct stages, "
        f"{len(outcome.reused)} done, {len(pending)} to run")

    def inputs_of(i: str) -> dict[str, dict[str, Any]]:
        n = nodes[i]
        out = {role: {**results[c.id], "dir": str(store / c.id)} for role, c in n.inputs.items()}
        out["stage"] = {"kind": n.kind, "role": n.label, "hash": n.hash, "hand": n.view.get("hand")}
        return out

    def ready(i: str) -> bool:
        return all(c.id in results for c in nodes[i].inputs.values())

    def blocked(i: str) -> bool:
        return any(c.id in outcome.failed or blocked(c.id) for c in nodes[i].inputs.values())

    written: set[str] = set()

    def finish(i: str, err: BaseException | None, result: dict[str, Any] | None) -> None:
        if err is None:
            results[i] = result or {}
            outcome.ran.append(i)
            log(f"  done  {i}")
            for p in planned:  # a run's folder (metrics.json) as soon as all its stages are done, not at the end
                if p.run.name not in written and all(n.id in results for n in p.nodes):
                    _write_run(sweep, p, results, store, outcome)
                    written.add(p.run.name)
        else:
            outcome.failed[i] = f"{type(err).__name__}: {err}"
            log(f"  FAIL  {i}: {outcome.failed[i]} (log: {store / i / 'log.txt'})")

    def args_of(i: str) -> tuple:
        n = nodes[i]
        return (n.kind, stages[n.kind], cfg_of[i], str(store / i), inputs_of(i), n.hash, n.view)

    if workers <= 1:
        previous_term = _stop_on_sigterm()
        try:
            for i in pending:
                if blocked(i):
                    continue
                log(f"  start {i}")
                try:
                    finish(i, None, _execute(*args_of(i)))
                except TrainingInterrupted as err:  # the signal was this process's: the sweep stops, not the stage
                    finish(i, err, None)
                    raise KeyboardInterrupt(str(err)) from None
                except Exception as err:  # noqa: BLE001 - recorded (traceback in its log.txt), the other runs go on
                    finish(i, err, None)
        finally:
            if previous_term is not None:
                signal.signal(signal.SIGTERM, previous_term)
    else:
        ctx = mp.get_context("fork")
        _ACTIVE.clear()
        _ACTIVE.update(stages)
        todo = list(pending)
        running: dict[Any, str] = {}

        pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker,
                                   initargs=(os.getpid(), max(1, cpu_count() // workers)))
        previous_term = _stop_on_sigterm()
        try:
            while todo or running:
                for i in [i for i in todo if ready(i) and len(running) < workers]:
                    if len(running) >= workers:
                        break
                    todo.remove(i)
                    log(f"  start {i}")
                    kind, _, *rest = args_of(i)
                    running[pool.submit(_execute_in_worker, kind, *rest)] = i
                for i in [i for i in todo if blocked(i)]:
                    todo.remove(i)
                if not running:
                    break
                # with a timeout: a signal that the kernel hands to one of the pool's threads (any thread may
                # take a process's SIGINT) runs its Python handler only when this thread next wakes up
                done, _ = wait(list(running), timeout=SIGNAL_POLL_S, return_when=FIRST_COMPLETED)
                for fut in done:
                    i = running.pop(fut)
                    err = fut.exception()
                    finish(i, err, None if err else fut.result())
        except BaseException:  # interrupted (Ctrl-C, SIGINT, SIGTERM): stop the workers too, then re-raise
            _stop_workers(pool)
            raise
        finally:
            if previous_term is not None:
                signal.signal(signal.SIGTERM, previous_term)
        pool.shutdown()

    for p in planned:
        if p.run.name not in written:
            _write_run(sweep, p, results, store, outcome)
    return outcome


def _under(cfg: Any, data_base: Path | str | None) -> Any:
    """``cfg`` with a relative data.root taken under ``data_base`` (unchanged without one)."""
    root = Path(cfg.data.root)
    if data_base is None or root.is_absolute():
        return cfg
    return dataclasses.replace(cfg, data=dataclasses.replace(cfg.data, root=str(Path(data_base) / root)))


def _metrics_of(result: dict[str, Any]) -> dict[str, Any]:
    if "metrics_file" in result:
        return json.loads(Path(result["metrics_file"]).read_text())
    return {"metrics": result.get("metrics", {})}


def _write_run(sweep: Sweep, p: PlannedRun, results: dict[str, dict[str, Any]], store: Path, outcome: SweepOutcome) -> None:
    """Write the run folder: config, stage ids, and (when its stages are done) metrics.json."""
    p.folder.mkdir(parents=True, exist_ok=True)
    save_config(p.cfg, p.folder / "config.toml")
    roles = {n.label: {"id": n.id, "dir": str(store / n.id), "done": n.id in results} for n in p.nodes}
    atomic_write_text(p.folder / "stages.json", json.dumps(roles, indent=2))
    atomic_write_text(p.folder / "log.txt", "".join(
        f"{n.label:<15} {n.id:<34} {'done' if n.id in results else ('FAILED: ' + outcome.failed[n.id]) if n.id in outcome.failed else 'not run'}"
        f"  (log: {store / n.id / 'log.txt'})\n" for n in p.nodes))
    terminal = p.nodes[-1] if p.nodes[-1].kind != "oracle" else next(n for n in p.nodes if n.kind == "eval")
    if terminal.id not in results:
        return
    out = _metrics_of(results[terminal.id])
    oracle = next((n for n in p.nodes if n.kind == "oracle"), None)
    if oracle is not None and oracle.id in results:
        out["oracle"] = _metrics_of(results[oracle.id]).get("metrics", {})
    out.update({"table": sweep.paper or sweep.path.stem, "run": p.run.name, "row": p.run.row,
                "row_label": p.run.row_label, "column": p.run.column, "column_label": p.run.column_label})
    atomic_write_text(p.folder / "metrics.json", json.dumps(out, indent=2, default=str))
    outcome.runs_done.append(p.run.name)


def default_root() -> Path:
    """Where sweeps write: $G2G_RUNS or ./runs."""
    return Path(os.environ.get("G2G_RUNS") or "runs")
