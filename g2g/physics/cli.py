"""`g2g physics test --hand H --objects SET --grasps FILE [--out F] [--json]`.

Grasps file (``.npz``), either layout:

* flat: ``g`` float (N, 9 + dof) and ``object_id`` str (N,) -- one object id per row, or a single
  string for all rows (so a g2g dataset file, ``data/<root>/grasps/<hand>/<object>.npz``, works as is);
* per object: one key ``g/<object_id>`` float (N_i, 9 + dof) per object (``np.savez(f, **{"g/apple": a})``).

Records are written as JSON lines (one :class:`PhysicsRecord` per grasp, with ``object_id`` and
``index`` = the row in the flat array, or in that object's array), atomically, to ``out``
(default: ``<grasps file stem>.physics.jsonl`` beside the grasps file, or in the current folder when the file lies
in a data root: the dataset gets no new files). Exit codes: 0 done,
2 bad input (one message naming the file and key), 3 done but some grasps hit a simulator error.
"""

from __future__ import annotations

import json
import sys
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from g2g.atomic import atomic_write_text
from g2g.hands import load_hand
from g2g.objects import load_object_set
from g2g.physics.config import PhysicsTestConfig
from g2g.physics.judging import judge_many
from g2g.physics.record import PhysicsRecord, strict_success_rate, success_rate


class GraspFileError(ValueError):
    """A grasps file that cannot be used; the message names the file and the key."""


def read_grasps_file(path: Path, param_dim: int | None = None,
                     hand: str | None = None) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """object_id -> (grasps (n, P) float32, row indices (n,)) from either npz layout.

    A ``g`` of shape (S, K, P) (what ``g2g translate --out`` writes) is read as S * K rows in that order. With
    ``hand``, a file whose ``hand`` key names another hand (dataset and translate files have one) is refused."""
    path = Path(path)
    if not path.exists():
        raise GraspFileError(f"grasps file not found: {path}")

    if path.is_dir() or not zipfile.is_zipfile(path):
        raise GraspFileError(f"{path}: not an .npz archive; expected np.savez keys 'g' + 'object_id' or 'g/<object_id>'")
    try:
        data = np.load(path, allow_pickle=False)
    except Exception as err:  # noqa: BLE001
        raise GraspFileError(f"cannot read grasps file {path}: {err} (expected an .npz)") from None
    try:
        keys = list(data.keys())
    except Exception as err:  # noqa: BLE001 - a damaged zip directory
        raise GraspFileError(f"cannot read grasps file {path}: {type(err).__name__} (expected an .npz)") from None
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    if hand is not None and "hand" in keys:
        named = data["hand"]
        if named.ndim == 0 and named.dtype.kind in "US" and str(named) and str(named) != hand:
            raise GraspFileError(f"{path}: grasps of hand {str(named)!r} (key 'hand'), not of {hand!r}")

    def check(key: str, g: np.ndarray) -> np.ndarray:
        if g.ndim != 2 or not np.issubdtype(g.dtype, np.number):
            raise GraspFileError(f"{path}: key {key!r} must be a numeric (N, param_dim) array, got {g.dtype} {g.shape}")
        if param_dim is not None and g.shape[1] != param_dim:
            raise GraspFileError(f"{path}: key {key!r} has {g.shape[1]} columns, the hand needs param_dim = {param_dim}")
        return g.astype(np.float32)

    if "g" in keys:
        g = _read_key(path, data, "g")
        if g.ndim == 3:  # (S, K, P) translations
            g = g.reshape(-1, g.shape[-1])
        g = check("g", g)
        if "object_id" not in keys:
            raise GraspFileError(f"{path}: key 'object_id' missing (needed with 'g'; keys: {keys})")
        ids = _read_key(path, data, "object_id")
        if ids.ndim == 0 and ids.dtype.kind in "US":  # one object for every row (a g2g dataset file)
            ids = np.full(g.shape[0], str(ids))
        if ids.ndim != 1 or ids.shape[0] != g.shape[0] or ids.dtype.kind not in "US":
            raise GraspFileError(f"{path}: key 'object_id' must be N = {g.shape[0]} strings, got {ids.dtype} {ids.shape}")
        ids = ids.astype(str)
        for oid in dict.fromkeys(ids.tolist()):
            rows = np.nonzero(ids == oid)[0]
            out[oid] = (g[rows], rows)
        return _nonempty(path, out)
    per = [k for k in keys if k.startswith("g/")]
    if not per:
        raise GraspFileError(f"{path}: no grasps: expected keys 'g' + 'object_id', or 'g/<object_id>' (keys: {keys})")
    for k in per:
        g = check(k, _read_key(path, data, k))
        out[k[2:]] = (g, np.arange(g.shape[0]))
    return _nonempty(path, out)


def _read_key(path: Path, data: Any, key: str) -> np.ndarray:
    """One array of an npz; a truncated or damaged member is one line naming it."""
    try:
        return data[key]
    except Exception as err:  # noqa: BLE001 - zlib/zip/format errors of a damaged file
        raise GraspFileError(f"{path}: key {key!r} cannot be read ({type(err).__name__}); the file is damaged") from None


def _nonempty(path: Path, groups: dict[str, tuple[np.ndarray, np.ndarray]]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The groups with rows; none at all is an error (a rate over no grasps means nothing)."""
    groups = {k: v for k, v in groups.items() if len(v[0])}
    if not groups:
        raise GraspFileError(f"{path}: holds no grasps (0 rows); expected at least one (N, param_dim) row")
    return groups


def _atomic_write_lines(path: Path, lines: list[str]) -> None:
    atomic_write_text(path, "".join(line + "\n" for line in lines))


def physics_test_command(hand: str, object_set_cfg: Any, grasps_file: Path, cfg: PhysicsTestConfig,
                         json_out: bool, out: Path | None) -> int:
    """Run the physics test on a grasps file; write JSONL records; print the success rate."""
    grasps_file = Path(grasps_file)
    try:
        hand_model = load_hand(hand)
        groups = read_grasps_file(grasps_file, hand_model.param_dim, hand=hand_model.name)
        objects = load_object_set(object_set_cfg)
        known = set(objects.ids())
        unknown = [oid for oid in groups if oid not in known]
        if unknown:
            raise GraspFileError(
                f"{grasps_file}: object id {unknown[0]!r} (key 'object_id' or 'g/{unknown[0]}') is not in object set "
                f"{getattr(objects, 'name', '?')!r} ({len(known)} objects, e.g. {sorted(known)[:3]})"
            )
    except (GraspFileError, KeyError, ValueError, TypeError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2

    jobs = [(objects.get(oid), g) for oid, (g, _) in groups.items()]
    results = judge_many(hand_model, jobs, cfg)
    records: list[PhysicsRecord] = []
    per_object = {}
    for (oid, (_, rows)), recs in zip(groups.items(), results):
        for rec, row in zip(recs, rows):
            rec.index = int(row)
            rec.object_id = oid
        records.extend(recs)
        per_object[oid] = {"num_grasps": len(recs), "success_rate": success_rate(recs)}
    out = Path(out) if out is not None else grasps_file.with_name(grasps_file.stem + ".physics.jsonl")
    _atomic_write_lines(out, [json.dumps(r.to_dict()) for r in records])
    rate = success_rate(records)
    n_err = sum(1 for r in records if r.reason == "sim_error")
    if json_out:
        print(json.dumps({
            "hand": hand, "grasps_file": str(grasps_file), "records_file": str(out),
            "num_grasps": len(records), "success_rate": rate,
            "strict_success_rate": strict_success_rate(records), "per_object": per_object,
            "records": [r.to_dict() for r in records],
        }))
    else:
        for oid, row in per_object.items():
            print(f"  {oid:<24} {row['num_grasps']:6d} grasps  success {100 * row['success_rate']:6.2f}%")
        strict = strict_success_rate(records)
        print(f"{hand}: {len(records)} grasps, success rate {100 * rate:.2f}%, strict {100 * strict:.2f}%  -> {out}")
        if cfg.ensemble > 1:
            mixed = sum(1 for r in records if len(set(c in "SP" for c in r.runs)) > 1)
            print(f"  ensemble of {cfg.ensemble} runs: {mixed} grasps with mixed verdicts (a coin toss under "
                  f"{1000 * cfg.ensemble_jitter:g} mm shifts)")
        if n_err:
            print(f"warning: {n_err} grasps hit a simulator error (reason 'sim_error')", file=sys.stderr)
    return 3 if n_err else 0
