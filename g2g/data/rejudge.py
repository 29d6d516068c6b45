"""Re-judge a dataset's stored grasps with the current physics test (new records, same grasps).

``rejudge_dataset(root, out, cfg)`` reads every ``grasps/<hand>/<object>.npz`` of the data root
``root``, judges its ``g`` (:func:`g2g.physics.judge_many`, the engine [physics] names), replaces the ``rec/*`` columns
with the new records and ``success`` with the new verdict (the paper's, or the strict one with
``require_strict``; with ``require_unanimous`` only grasps whose every ensemble run passed), and
writes the file under ``out`` (atomically, one file at a time, then the manifest); ``out == root``
rewrites in place. Files already re-judged under ``out`` with the same physics config are skipped
(``meta["rejudge"]`` holds the config digest), so an interrupted run resumes. The old verdict is kept
as ``rec/success_before``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import shutil
import sys
from pathlib import Path
from typing import Any, Callable

import numpy as np

from g2g import registry
from g2g.config import to_dict
from g2g.data.storage import DatasetError, load_grasps, read_manifest, records_to_columns, save_grasps, write_manifest
from g2g.hands import load_hand
from g2g.objects import load_object_set
from g2g.physics.config import PhysicsTestConfig
from g2g.physics.judging import judge_many
from g2g.physics.record import valid_verdicts
from g2g.relevance import content_tree


def _digest(cfg: PhysicsTestConfig, require_strict: bool, require_unanimous: bool = False) -> str:
    d = content_tree(PhysicsTestConfig, to_dict(cfg))  # what decides a verdict (g2g.relevance)
    d["require_strict"] = require_strict
    if require_unanimous:  # off: the digest of re-judged files made before the option existed
        d["require_unanimous"] = True
    return hashlib.sha1(json.dumps(d, sort_keys=True).encode()).hexdigest()[:12]


def rejudge_dataset(root: Path, out: Path | None = None, cfg: PhysicsTestConfig | None = None,
                    hands: list[str] | None = None, require_strict: bool = False,
                    progress: Callable[[str], None] | None = None,
                    require_unanimous: bool = False) -> dict[str, Any]:
    """Re-judge every grasp file of ``root`` into ``out`` (default: in place). Returns per-hand counts."""
    if not isinstance(cfg, PhysicsTestConfig):
        raise TypeError("rejudge_dataset needs the physics config to judge with (a PhysicsTestConfig): no silent default")
    if require_unanimous and cfg.ensemble < 3:
        raise ValueError(f"--require-unanimous needs physics.ensemble >= 3 (got {cfg.ensemble}): a single run is always unanimous")
    root, out = Path(root), Path(out or root)
    manifest = read_manifest(root)
    unknown = [h for h in hands or [] if h not in manifest["hands"]]
    if unknown:
        have = sorted(manifest["hands"])
        raise ValueError(f"--hands {unknown[0]!r}: no grasps of that hand in the data root{registry.suggest(unknown[0], have)}; "
                         f"it holds {', '.join(have) or 'none'}")
    objset = load_object_set(manifest.get("object_set", "procedural"))
    digest = _digest(cfg, require_strict, require_unanimous)
    if out != root:
        out.mkdir(parents=True, exist_ok=True)
        for name in ("synth.toml", "config.toml"):
            if (root / name).exists() and not (out / name).exists():
                shutil.copyfile(root / name, out / name)
    summary: dict[str, Any] = {}
    for hand_name, objs in manifest["hands"].items():
        if hands and hand_name not in hands:
            continue
        hand = load_hand(hand_name)
        row = summary.setdefault(hand_name, {"files": 0, "skipped": 0, "grasps": 0, "success": 0, "strict": 0,
                                             "success_before": 0})
        for oid in sorted(objs):
            rel = Path(objs[oid]["file"]) if isinstance(objs[oid], dict) and "file" in objs[oid] else Path("grasps") / hand_name / f"{oid}.npz"
            dst = out / rel
            if dst.exists():
                try:
                    done = load_grasps(dst)
                    if done.meta.get("rejudge", {}).get("digest") == digest:
                        row["skipped"] += 1
                        _count(row, done)
                        write_manifest(out, update=done)
                        continue
                except DatasetError:
                    pass
            rs = load_grasps(root / rel)
            recs = judge_many(hand, [(objset.get(oid), rs.g)], cfg)[0]
            cols = records_to_columns(recs, len(rs))
            before = np.asarray(rs.success, bool)
            cols["success_before"] = before
            rs.success = valid_verdicts(cols, require_strict, require_unanimous)
            paper = np.asarray(cols.pop("success"), bool)
            rs.records = cols
            rs.meta = {**rs.meta, "rejudge": {"digest": digest, "require_strict": require_strict,
                                               "require_unanimous": require_unanimous,
                                               "physics_config": dataclasses.asdict(cfg)}}
            dst.parent.mkdir(parents=True, exist_ok=True)
            save_grasps(dst, rs)  # atomic
            write_manifest(out, update=rs)
            row["files"] += 1
            _count(row, rs)
            if progress is not None:
                progress(f"{hand_name}/{oid}: {int(paper.sum())}/{len(rs)} pass (before {int(before.sum())}), "
                         f"{int(np.sum(cols['strict_success']))} strict")
    return summary


def _count(row: dict[str, Any], rs: Any) -> None:
    rec = rs.records
    row["grasps"] += len(rs)
    row["success"] += int(np.sum(rec["reason"] == "ok")) if "reason" in rec else int(rs.success.sum())
    row["strict"] += int(np.sum(rec["strict_success"])) if "strict_success" in rec else 0
    row["success_before"] += int(np.sum(rec["success_before"])) if "success_before" in rec else 0


def rejudge_command(root: Path, out: Path | None, cfg: PhysicsTestConfig, hands: list[str] | None,
                    require_strict: bool, require_unanimous: bool = False) -> int:
    """CLI body of `g2g physics rejudge ROOT [--out DIR]`: prints a per-hand table; 2 on bad input."""
    try:
        summary = rejudge_dataset(root, out, cfg, hands, require_strict, progress=lambda s: print(s, flush=True),
                                  require_unanimous=require_unanimous)
    except (DatasetError, FileNotFoundError, KeyError, ValueError) as err:
        print(f"error: {root}: {err}", file=sys.stderr)
        return 2
    print(f"{'hand':10s} {'grasps':>7s} {'before%':>8s} {'success%':>9s} {'strict%':>8s}")
    for h, r in summary.items():
        n = max(1, r["grasps"])
        print(f"{h:10s} {r['grasps']:7d} {100 * r['success_before'] / n:8.1f} {100 * r['success'] / n:9.1f} {100 * r['strict'] / n:8.1f}")
    return 0
