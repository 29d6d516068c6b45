"""Dataset statistics per hand: valid-grasp yield, success rate, penetration, diversity."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from g2g.data.storage import GraspRecordSet, grasp_path, load_grasps, read_manifest
from g2g.geometry import rot6d_to_matrix


def diversity(g: np.ndarray) -> dict[str, float]:
    """Spread of a grasp set: mean pairwise palm distance (m), mean pairwise palm rotation (deg),
    mean per-joint std (rad). NaN for fewer than 2 grasps."""
    if len(g) < 2:
        return {"pair_translation_m": float("nan"), "pair_rotation_deg": float("nan"), "joint_std_rad": float("nan")}
    gt = torch.as_tensor(g, dtype=torch.float64)
    t = gt[:, :3]
    R = rot6d_to_matrix(gt[:, 3:9])
    dt = torch.cdist(t, t)
    tr = torch.einsum("aij,bij->ab", R, R)  # trace(R_a^T R_b)
    ang = torch.rad2deg(torch.arccos(((tr - 1) / 2).clamp(-1, 1)))
    off = ~torch.eye(len(g), dtype=torch.bool)
    return {
        "pair_translation_m": float(dt[off].mean()),
        "pair_rotation_deg": float(ang[off].mean()),
        "joint_std_rad": float(gt[:, 9:].std(0).mean()),
    }


def judge_counts(rs: GraspRecordSet) -> dict[str, Any]:
    """Both verdicts of a file: the paper's success (record reason 'ok') and the strict success
    (g2g.physics strict_success; None for files judged before it existed: `g2g physics rejudge`)."""
    rec = rs.records
    paper = rec["reason"] == "ok" if "reason" in rec else np.asarray(rs.success, bool)
    strict = np.asarray(rec["strict_success"], bool) if "strict_success" in rec else None
    return {"num_paper_success": int(np.sum(paper)),
            "num_strict_success": None if strict is None else int(strict.sum())}


def pair_stats(rs: GraspRecordSet) -> dict[str, Any]:
    """Statistics of one (hand, object) file."""
    ok = rs.success
    pen = rs.penetration
    div = diversity(rs.g[ok])
    return {
        "num_grasps": len(rs),
        "num_success": int(ok.sum()),
        "success_rate": float(ok.mean()) if len(rs) else float("nan"),
        "mean_penetration_success_m": float(np.nanmean(pen[ok])) if ok.any() and np.isfinite(pen[ok]).any() else float("nan"),
        **judge_counts(rs),
        "time_s": rs.meta.get("time_s"),
        "cpu_s": rs.meta.get("cpu_s"),
        **div,
    }


def dataset_stats(root: str | Path, num_valid: int | None = None) -> dict[str, dict[str, Any]]:
    """Per hand: pairs, grasps, success rate, valid grasps per pair (min/mean), pairs reaching
    ``num_valid``, mean penetration of successful grasps, diversity (means over objects), time."""
    root = Path(root)
    manifest = read_manifest(root)
    out: dict[str, dict[str, Any]] = {}
    for hand, objs in manifest["hands"].items():
        rows = [pair_stats(load_grasps(grasp_path(root, hand, o))) for o in sorted(objs)]
        if not rows:
            continue
        valid = np.array([r["num_success"] for r in rows])
        total = np.array([r["num_grasps"] for r in rows])
        nanmean = lambda k: float(np.nanmean([r[k] for r in rows if r[k] is not None])) if any(  # noqa: E731
            r[k] is not None and np.isfinite(r[k]) for r in rows) else float("nan")
        strict = [r["num_strict_success"] for r in rows]
        out[hand] = {
            "paper_success_rate": float(sum(r["num_paper_success"] for r in rows) / max(1, total.sum())),
            "strict_success_rate": float(sum(strict) / max(1, total.sum())) if None not in strict else float("nan"),
            "pairs": len(rows),
            "grasps": int(total.sum()),
            "valid": int(valid.sum()),
            "success_rate": float(valid.sum() / max(1, total.sum())),
            "valid_per_pair_min": int(valid.min()),
            "valid_per_pair_mean": float(valid.mean()),
            "pairs_at_target": int((valid >= num_valid).sum()) if num_valid else None,
            "mean_penetration_success_m": nanmean("mean_penetration_success_m"),
            "pair_translation_m": nanmean("pair_translation_m"),
            "pair_rotation_deg": nanmean("pair_rotation_deg"),
            "joint_std_rad": nanmean("joint_std_rad"),
            "time_s_total": float(sum(r["time_s"] or 0 for r in rows)),
            "cpu_s_per_pair": float(np.mean([r["cpu_s"] or 0 for r in rows])),
        }
    return out


def format_stats(stats: dict[str, dict[str, Any]]) -> str:
    """A plain-text table of dataset_stats."""
    head = f"{'hand':10s} {'pairs':>5s} {'grasps':>7s} {'valid':>6s} {'succ%':>6s} {'paper%':>6s} {'strict%':>7s} {'min/mean valid':>15s} {'pen(mm)':>8s} {'dt(cm)':>7s} {'dR(deg)':>8s} {'qstd':>6s} {'wall(s)':>8s} {'cpu/pair':>8s}"
    lines = [head]
    for h, s in stats.items():
        strict = s.get("strict_success_rate", float("nan"))
        lines.append(
            f"{h:10s} {s['pairs']:5d} {s['grasps']:7d} {s['valid']:6d} {100 * s['success_rate']:6.1f} "
            f"{100 * s.get('paper_success_rate', s['success_rate']):6.1f} {'-' if strict != strict else f'{100 * strict:.1f}':>7s} "
            f"{s['valid_per_pair_min']:6d}/{s['valid_per_pair_mean']:8.1f} {1000 * s['mean_penetration_success_m']:8.2f} "
            f"{100 * s['pair_translation_m']:7.2f} {s['pair_rotation_deg']:8.1f} {s['joint_std_rad']:6.3f} {s['time_s_total']:8.0f} {s['cpu_s_per_pair']:8.1f}"
        )
    lines.append("succ% = share of grasps marked valid; paper% = the paper's six-push success; strict% = also "
                 "penetration and settle drift within bounds (g2g.physics; '-' = judged before it existed: g2g physics rejudge)")
    return "\n".join(lines)


def object_stats(root: str | Path) -> list[dict[str, Any]]:
    """Per object of a data root, lowest yield first (where a bad mesh shows): split, grasps, valid and the
    yield (valid / grasps) over every hand, and each hand's (valid, grasps). From the manifest's entries."""
    manifest = read_manifest(Path(root))
    per: dict[str, dict[str, Any]] = {}
    for hand, objs in manifest["hands"].items():
        for oid, entry in objs.items():
            row = per.setdefault(oid, {"object": oid, "split": entry.get("split", ""), "grasps": 0, "valid": 0, "hands": {}})
            n, ok = int(entry.get("num_grasps", 0)), int(entry.get("num_success", 0))
            row["grasps"] += n
            row["valid"] += ok
            row["hands"][hand] = (ok, n)
    for row in per.values():
        row["yield"] = row["valid"] / row["grasps"] if row["grasps"] else float("nan")
    return sorted(per.values(), key=lambda r: (r["yield"] if r["yield"] == r["yield"] else -1.0, r["object"]))


def format_object_stats(rows: list[dict[str, Any]]) -> str:
    """A plain-text table of object_stats: one line per object, each hand's valid/grasps."""
    hands = sorted({h for r in rows for h in r["hands"]})
    width = max([len("object"), *(len(r["object"]) for r in rows)])
    head = f"{'object':{width}s} {'split':5s} {'grasps':>7s} {'valid':>6s} {'yield%':>6s}" + "".join(f" {h:>12s}" for h in hands)
    lines = [head]
    for r in rows:
        cells = "".join(f" {'%d/%d' % r['hands'][h] if h in r['hands'] else '-':>12s}" for h in hands)
        y = "-" if r["yield"] != r["yield"] else f"{100 * r['yield']:.1f}"
        lines.append(f"{r['object']:{width}s} {r['split'] or '-':5s} {r['grasps']:7d} {r['valid']:6d} {y:>6s}{cells}")
    lines.append("per object, lowest yield first (valid/grasps per hand): a low yield on every hand points at the mesh")
    return "\n".join(lines)
