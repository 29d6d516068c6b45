"""Command functions of `g2g data ...` (the lead's g2g/cli.py parses arguments and calls these).

``g2g data synth``: ``synth_command(cfg, out_dir, hands, resume=True, objects=..., physics_config=...)``
    cfg      SynthConfig (the experiment's [data]; see `g2g.data.config.SynthConfig` field docs)
    out_dir  data root (default cfg.root); made if missing
    hands    hand names or spec paths (default cfg.hands)
    objects  the experiment's [objects] Config; physics_config its [physics] (PhysicsTestConfig)
    resume   skip (hand, object) pairs whose file exists (--no-resume redoes all)
    shard    (I, N): only the I-th of N blocks of the pairs (--shard I/N; shards fill one shared root,
             each under a lock of its share, g2g.data.lock)
    Exit 0 when done (pairs below cfg.num_valid valid grasps are listed as warnings), 1 when some
    pairs failed (listed; re-running retries them), 2 on a dataset/config error (one line naming file
    and field).

``g2g data show PATH``: ``data_show_command(path)``
    PATH is a data root (per-hand table of yield, success rate, penetration, diversity; then a per-object
    table, lowest yield first, where a bad mesh shows), one grasp
    .npz (its fields and per-file stats), or a MultiGripperGrasp .json (needs --hand; see
    ``data_show_command(path, hand=...)``).
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from g2g import registry
from g2g.data.config import SynthConfig
from g2g.data.mgg import read_mgg_file
from g2g.data.stats import dataset_stats, format_object_stats, format_stats, object_stats, pair_stats
from g2g.data.storage import DatasetError, load_grasps, npz_kind
from g2g.data.synth import synthesize
from g2g.hands import HandSpecError, load_hand
from g2g.objects import ObjectSetError


def synth_command(cfg: SynthConfig, out_dir: Path | None = None, hands: list[str] | None = None, resume: bool = True,
                  objects: Any = None, physics_config: Any = None, shard: tuple[int, int] | None = None) -> int:
    """Make or finish a synthesised dataset (or its ``shard`` = (I, N) share of the pairs); print the per-hand
    table of the whole root."""
    out_dir = Path(out_dir if out_dir is not None else cfg.root)
    try:
        summary = synthesize(cfg, out_dir, hands, resume=resume, objects=objects, physics_config=physics_config,
                             shard=shard)
        stats = dataset_stats(out_dir, cfg.num_valid)
    except (DatasetError, ObjectSetError, HandSpecError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    share = f" of {summary['pairs_total']} (shard {shard[0]}/{shard[1]})" if shard else ""
    print(f"{summary['pairs']} pairs{share} ({summary['skipped']} already done, {len(summary['made'])} made in "
          f"{summary['time_s']:.0f} s) -> {out_dir}")
    print(format_stats({h: stats[h] for h in summary["hands"] if h in stats}))
    low = [f"{m['hand']}/{m['object']} ({m['success']})" for m in summary["made"] if m["success"] < cfg.num_valid]
    if low:
        print(f"warning: {len(low)} pair(s) below num_valid={cfg.num_valid}: {', '.join(low[:20])}", file=sys.stderr)
    if summary.get("errors"):
        print(f"error: {len(summary['errors'])} pair(s) failed and were not written (re-run to retry): "
              + ", ".join(f"{e['hand']}/{e['object']}" for e in summary["errors"][:20]), file=sys.stderr)
        return 1
    return 0


def _json(info: dict[str, Any]) -> str:
    """Strict JSON: NaN and infinities (no value) become null."""
    def clean(v: Any) -> Any:
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [clean(x) for x in v]
        return v

    return json.dumps(clean(info), indent=1, default=str, allow_nan=False)


def _check_hand(rs: Any, path: Path, hand: str | None) -> None:
    """A grasp file's ``hand`` is the hand asked for (--hand), the one of its grasps/<hand>/ folder, and a known
    hand whose parameter count is the file's column count: otherwise every number shown would be about nothing."""
    if hand and rs.hand != hand:
        raise DatasetError(f"{path}: grasps of hand {rs.hand!r} (key 'hand'), not of --hand {hand!r}")
    folder = path.parent.name
    if path.parent.parent.name == "grasps" and folder != rs.hand:
        raise DatasetError(f"{path}: key 'hand' is {rs.hand!r}, but the file lies in grasps/{folder}/")
    spec = rs.hand
    if rs.hand not in registry.names("hand"):  # a hand of a spec file: its data root's manifest names the spec
        manifest = path.parent.parent.parent / "manifest.json"
        try:
            spec = json.loads(manifest.read_text()).get("hand_specs", {}).get(rs.hand, "")
        except (OSError, ValueError):
            spec = ""
        if not spec:
            raise DatasetError(f"{path}: key 'hand' names an unknown hand {rs.hand!r}"
                               f"{registry.suggest(rs.hand, registry.names('hand'))}")
    want = load_hand(spec).param_dim
    if rs.g.ndim != 2 or rs.g.shape[1] != want:
        raise DatasetError(f"{path}: key 'g' has shape {tuple(rs.g.shape)}; hand {rs.hand!r} needs (N, {want})")


def _other_grasp_file(path: Path) -> dict[str, Any] | None:
    """The summary of a `g2g translate --out` file or a `g2g data observe` observation, else None (a dataset file, or
    something its reader will name)."""
    kind = npz_kind(path)
    if kind not in ("translations", "observation"):
        return None
    with np.load(path, allow_pickle=False) as z:
        text = {k: str(z[k]) for k in ("hand", "source_hand", "object_id") if k in z.files and z[k].ndim == 0}
        if kind == "translations" and "g" in z.files and "source_hand" in text:
            shape = list(z["g"].shape)
            return {"file": "translations (g2g translate --out)", "hand": text.get("hand"),
                    "source_hand": text["source_hand"], "object": text.get("object_id"), "source_grasps": shape[0],
                    "samples_per_grasp": shape[1], "g": shape,
                    **({"seconds": float(z["seconds"])} if "seconds" in z.files else {}),
                    "read_by": "g2g eval --grasps, g2g physics test --grasps, g2g refine, g2g view"}
        if kind == "observation":
            return {"file": "observation (g2g data observe)", "source_hand": text.get("source_hand"),
                    "object": text.get("object_id"), "hand_points": list(z["hand_points"].shape),
                    **({"object_points": list(z["object_points"].shape)} if "object_points" in z.files else {}),
                    "read_by": "g2g translate --obs"}
    return None


def data_show_command(path: str | Path, hand: str | None = None) -> int:
    """Summarise a data root, a grasp file, or a MultiGripperGrasp JSON file."""
    path = Path(path)
    try:
        if path.is_dir():
            print(format_stats(dataset_stats(path)))
            print()
            print(format_object_stats(object_stats(path)))
        elif path.suffix == ".json":
            gripper = hand or path.stem.split("-", 1)[0]
            rs = read_mgg_file(path, load_hand(gripper))
            info = {"hand": rs.hand, "object": rs.object_id, **pair_stats(rs)}
            if not rs.meta.get("label_version", 1):  # no labels: nothing is known about success
                info.update(untested=True, num_success=None, success_rate=None)
            print(_json(info))
        elif (other := _other_grasp_file(path)) is not None:  # translate's output or an observation: say what it holds
            print(_json(other))
        else:
            rs = load_grasps(path)
            _check_hand(rs, path, hand)
            info = {
                "hand": rs.hand, "object": rs.object_id, "object_set": rs.object_set, "split": rs.split,
                "format_version": rs.format_version, "g": list(rs.g.shape),
                "records": {k: list(v.shape) for k, v in rs.records.items()},
                "energy_mean": {k: float(np.mean(v)) for k, v in rs.energy.items()},
                **pair_stats(rs),
            }
            print(_json(info))
    except DatasetError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0
