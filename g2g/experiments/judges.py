"""A sweep's evaluated translations judged again by a second physics engine, and each run's verdict agreement.

Issue 31: "a sweep can judge one table with two engines and report their agreement per row". The first judge is
the one the sweep's eval stages ran with (``[physics] engine``, SAPIEN in the tables). Its records hold every
translated grasp (``g``), so the second judge reads them and needs neither the translator nor the translations
again: the grasps of each object go to :func:`g2g.physics.judging.judge_many` with the run's own protocol and
only ``engine`` (and any ``--set physics.*`` override) changed. Setting ``physics.engine`` on the sweep itself
would not do: the data stages hash the physics table too, so the sweep would synthesise its dataset again.

The second engine's records are kept per eval stage and protocol (``ROOT/judges/<engine>/<eval id>-<digest>.jsonl``,
written atomically), so a stopped call resumes where it was and a second call only prints.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from g2g.atomic import atomic_write_text
from g2g.config import ConfigError, apply_overrides, from_dict, to_dict
from g2g.experiments.runner import plan_sweep, sweep_dir
from g2g.experiments.sweep import Run, Sweep, parse_sweep
from g2g.method.runs import build_hand
from g2g.objects import load_object_set
from g2g.physics.config import PhysicsTestConfig
from g2g.physics.judging import judge_many

__all__ = ["JudgeError", "RunAgreement", "second_judge", "format_agreement"]

RECORDS = "metrics.records.jsonl"
"""The eval stage's per-grasp records (g2g.eval.evaluate.write_outputs)."""


class JudgeError(ConfigError):
    """A second judge that cannot run: one line naming the argument, key or file."""


@dataclass
class RunAgreement:
    """One run's verdicts under the first and the second engine (``grasps`` = 0: its eval stage is not done)."""

    run: str
    row: str
    column: str
    first_engine: str
    """The engine the run's eval stage judged with ([physics] engine)."""
    grasps: int = 0
    success_first: float = float("nan")
    success_second: float = float("nan")
    strict_first: float = float("nan")
    strict_second: float = float("nan")
    paper_agreement: float = float("nan")
    strict_agreement: float = float("nan")


def second_physics(first: PhysicsTestConfig, engine: str, overrides: list[str]) -> PhysicsTestConfig:
    """``first`` with ``engine`` and ``overrides`` (``KEY=VALUE`` of the [physics] table) applied."""
    try:
        return from_dict(PhysicsTestConfig, apply_overrides(to_dict(first), [f'engine="{engine}"', *overrides]),
                         "--engine/--set")
    except ConfigError as err:
        raise JudgeError(str(err)) from None


def _digest(cfg: PhysicsTestConfig) -> str:
    data = {k: v for k, v in to_dict(cfg).items() if k != "workers"}  # how many processes judge is not the protocol
    return hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()[:12]


def _read_records(path: Path) -> list[dict[str, Any]]:
    try:
        recs = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise JudgeError(f"{path}: unreadable records ({type(err).__name__}: {err})") from None
    for i, r in enumerate(recs):
        if not isinstance(r, dict) or not {"object_id", "g", "success", "strict_success"} <= set(r):
            raise JudgeError(f"{path}: record {i} lacks object_id, g, success or strict_success "
                             "(made with eval.records = false?)")
    return recs


def _judge_records(cfg: Any, physics: PhysicsTestConfig, first: list[dict[str, Any]],
                   workers: int | None) -> list[dict[str, Any]]:
    """The second engine's verdicts on the grasps of ``first``, in the same order."""
    hand, objects = build_hand(cfg.target_hand), load_object_set(cfg.objects)
    order: dict[str, list[int]] = {}
    for i, r in enumerate(first):
        order.setdefault(str(r["object_id"]), []).append(i)
    jobs = []
    for oid, idx in order.items():
        g = np.array([[np.nan if v is None else v for v in first[i]["g"]] for i in idx], dtype=np.float32)
        jobs.append((objects.get(oid), g))
    second: list[dict[str, Any] | None] = [None] * len(first)
    for (oid, idx), recs in zip(order.items(), judge_many(hand, jobs, physics, workers=workers)):
        for i, rec in zip(idx, recs):
            second[i] = {"object_id": oid, "source": first[i].get("source"), "sample": first[i].get("sample"),
                         "success": bool(rec.success), "strict_success": bool(rec.strict_success),
                         "reason": rec.reason, "engine": physics.engine}
    return [s for s in second if s is not None]


def second_judge(sweep: Sweep, runs: list[Run], root: Path, engine: str, overrides: list[str] | None = None,
                 workers: int | None = None, progress: Callable[[str], None] = print) -> list[RunAgreement]:
    """Judge every finished eval stage of ``runs`` of ``sweep`` (under ``root``) again with ``engine``; one row
    per run. ``overrides``: ``KEY=VALUE`` of the second judge's [physics] table (e.g. ``mujoco.impratio=30``)."""
    root = Path(root)
    planned = plan_sweep(sweep, runs, root)
    if not any("eval" in p.roles for p in planned):
        raise JudgeError(f"{sweep.path}: no run of this sweep has an eval stage (target {sweep.target!r})")
    out: list[RunAgreement] = []
    for p in planned:
        ev = p.roles.get("eval")
        row = RunAgreement(p.run.name, p.run.row, p.run.column, p.cfg.physics.engine)
        out.append(row)
        records = root / "stages" / ev.id / RECORDS if ev is not None else None
        if records is None or not records.is_file():
            continue
        physics = second_physics(p.cfg.physics, engine, overrides or [])
        if physics.engine == p.cfg.physics.engine and _digest(physics) == _digest(p.cfg.physics):
            raise JudgeError(f"--engine {engine}: run {p.run.name!r} was judged with that engine and protocol already")
        first = _read_records(records)
        cache = root / "judges" / physics.engine / f"{ev.id}-{_digest(physics)}.jsonl"
        if cache.is_file():
            second = [json.loads(line) for line in cache.read_text().splitlines() if line.strip()]
        else:
            progress(f"judging {p.run.name}: {len(first)} grasps with {physics.engine}")
            second = _judge_records(p.cfg, physics, first, workers)
            atomic_write_text(cache, "".join(json.dumps(r) + "\n" for r in second))
        if len(second) != len(first):
            raise JudgeError(f"{cache}: {len(second)} records for {len(first)} grasps; delete it to judge again")
        a = np.array([[r["success"], r["strict_success"]] for r in first], dtype=bool)
        b = np.array([[r["success"], r["strict_success"]] for r in second], dtype=bool)
        row.grasps = len(first)
        row.success_first, row.strict_first = (float(x) for x in a.mean(0))
        row.success_second, row.strict_second = (float(x) for x in b.mean(0))
        row.paper_agreement, row.strict_agreement = (float(x) for x in (a == b).mean(0))
    return out


def format_agreement(rows: list[RunAgreement], first: str, second: str) -> str:
    """A markdown table: each run's success and strict success under both engines and their agreement."""
    lines = [f"| run | grasps | success {first} / {second} % | strict {first} / {second} % | agreement paper / strict % |",
             "| --- | --- | --- | --- | --- |"]
    for r in rows:
        if r.grasps == 0:
            lines.append(f"| {r.run} | – (not evaluated yet) | | | |")
            continue
        lines.append(f"| {r.run} | {r.grasps} | {100 * r.success_first:.1f} / {100 * r.success_second:.1f} | "
                     f"{100 * r.strict_first:.1f} / {100 * r.strict_second:.1f} | "
                     f"{100 * r.paper_agreement:.1f} / {100 * r.strict_agreement:.1f} |")
    return "\n".join(lines)


def agreement_csv(rows: list[RunAgreement], path: Path) -> None:
    """The same rows as CSV (atomically), beside the sweep's runs."""
    head = "run,row,column,grasps,success_first,success_second,strict_first,strict_second,paper_agreement,strict_agreement\n"
    body = "".join(f"{r.run},{r.row},{r.column},{r.grasps},{r.success_first},{r.success_second},{r.strict_first},"
                   f"{r.strict_second},{r.paper_agreement},{r.strict_agreement}\n" for r in rows)
    atomic_write_text(path, head + body)


def judges_command(sweep_path: Path, engine: str, root: Path, engine_sets: list[str] | None = None,
                   smoke: bool = False, only: list[str] | None = None, preset: Path | None = None,
                   sets: list[str] | None = None, workers: int | None = None) -> int:
    """``g2g judges FILE --engine E``: judge the sweep's evaluated runs again, print and write the agreement.
    ``preset``/``sets`` are the sweep's own (``g2g sweep --preset/--set``: the same stage ids), ``engine_sets``
    the second judge's [physics] overrides."""
    sweep = parse_sweep(sweep_path, smoke=smoke, base_preset=preset, extra=sets or [])
    runs = sweep.only(only or [])
    rows = second_judge(sweep, runs, root, engine, engine_sets, workers)
    done = [r for r in rows if r.grasps]
    print(format_agreement(rows, "/".join(sorted({r.first_engine for r in rows})), engine))
    if not done:
        print(f"g2g judges: none of the {len(rows)} runs is evaluated yet (run `g2g sweep {sweep_path}` first)")
        return 0
    path = sweep_dir(sweep, root) / f"judges-{engine}.csv"
    agreement_csv(rows, path)
    n = sum(r.grasps for r in done)
    paper = sum(r.paper_agreement * r.grasps for r in done) / n
    strict = sum(r.strict_agreement * r.grasps for r in done) / n
    print(f"{len(done)} of {len(rows)} runs, {n} grasps: paper verdicts agree on {100 * paper:.1f} %, strict on "
          f"{100 * strict:.1f} % -> {path}")
    return 0
