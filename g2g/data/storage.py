"""On-disk grasp datasets: one compressed npz per (hand, object) and a JSON manifest.

Layout under a data root::

    manifest.json                 what exists (rewritten atomically after every pair)
    synth.toml                    the SynthConfig that made it
    grasps/{hand}/{object}.npz    one file per (hand, object)
    cache/{hand}/{object}-{cost}-{hash}.npz   per-grasp cost descriptors (see loader.py)

Keys of a grasp file (FORMAT_VERSION 1)::

    format_version ()  int        hand, object_id, object_set, split ()  str
    g (N, 9+dof) float32          grasp parameters [t, r6, q] of the palm frame in the object frame
    success (N,) bool             passed the physics test
    rec/<field> (N,)              every field of the physics records (numbers; others as JSON str)
    energy/<term> (N,)            synthesis energy terms: fc, dis, pen, spen, joints, total
    round (N,) int                synthesis round of each grasp
    config ()  str                generator config (TOML)
    meta ()  str                  JSON: timings, counts, physics config, versions
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from g2g.atomic import atomic_path, atomic_write_text

FORMAT_VERSION = 1
MANIFEST = "manifest.json"


class DatasetError(ValueError):
    """A dataset file that cannot be used; the message names the file and the field."""


@dataclass
class GraspRecordSet:
    """All grasps of one (hand, object), as stored in one file."""

    hand: str
    object_id: str
    g: np.ndarray
    success: np.ndarray
    records: dict[str, np.ndarray] = field(default_factory=dict)
    energy: dict[str, np.ndarray] = field(default_factory=dict)
    round: np.ndarray | None = None
    object_set: str = ""
    split: str = ""
    config: str = ""
    meta: dict[str, Any] = field(default_factory=dict)
    format_version: int = FORMAT_VERSION
    path: Path | None = None

    def __len__(self) -> int:
        return int(self.g.shape[0])

    @property
    def penetration(self) -> np.ndarray:
        """Penetration depth per grasp (m) from the physics records (NaN where not recorded)."""
        return self.records.get("penetration", np.full(len(self), np.nan, np.float32))

    def select(self, mask: np.ndarray) -> "GraspRecordSet":
        """A copy holding only the grasps where ``mask`` is true (or at those indices)."""
        pick = lambda a: None if a is None else a[mask]  # noqa: E731
        return dataclasses.replace(
            self,
            g=self.g[mask],
            success=self.success[mask],
            records={k: v[mask] for k, v in self.records.items()},
            energy={k: v[mask] for k, v in self.energy.items()},
            round=pick(self.round),
        )

    def filter(self, max_penetration: float | None = None, success: bool | None = True) -> "GraspRecordSet":
        """Grasps passing a (different) filter: success flag and/or a penetration bound."""
        mask = np.ones(len(self), bool)
        if success is not None:
            mask &= self.success == success
        if max_penetration is not None:
            mask &= np.nan_to_num(self.penetration, nan=np.inf) <= max_penetration
        return self.select(mask)


# ----------------------------------------------------------------------------- records -> columns


def records_to_columns(records: Iterable[Any], n: int) -> dict[str, np.ndarray]:
    """Physics records (dataclasses or dicts) -> one array per field (numbers as arrays, others JSON)."""
    rows = [r if isinstance(r, dict) else (dataclasses.asdict(r) if dataclasses.is_dataclass(r) else vars(r)) for r in records]
    if len(rows) != n:
        raise DatasetError(f"physics test returned {len(rows)} records for {n} grasps")
    keys: list[str] = []
    for row in rows:
        for k in row:
            if k not in keys:
                keys.append(k)
    cols: dict[str, np.ndarray] = {}
    for k in keys:
        values = [row.get(k) for row in rows]
        try:
            arr = np.asarray(values)
            if arr.dtype == object or arr.dtype.kind in "SO":
                raise TypeError
            if arr.dtype.kind == "f":
                arr = arr.astype(np.float32)
            cols[k] = arr
        except (TypeError, ValueError):
            cols[k] = np.asarray([json.dumps(_jsonable(v)) for v in values])
    return cols


def _jsonable(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (np.floating, np.integer, np.bool_)):
        return v.item()
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return _jsonable(dataclasses.asdict(v))
    try:
        json.dumps(v)
        return v
    except TypeError:
        return repr(v)


# ----------------------------------------------------------------------------- write / read


def atomic_savez(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """np.savez_compressed to a temporary file in the same folder, then rename (readers never see half)."""
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:  # a file handle: savez would append ".npz"
        np.savez_compressed(fh, **arrays)


def save_grasps(path: Path, rs: GraspRecordSet) -> None:
    """Write one (hand, object) file atomically."""
    n = len(rs)
    arrays: dict[str, np.ndarray] = {
        "format_version": np.asarray(FORMAT_VERSION, np.int64),
        "hand": np.asarray(rs.hand),
        "object_id": np.asarray(rs.object_id),
        "object_set": np.asarray(rs.object_set),
        "split": np.asarray(rs.split),
        "g": np.asarray(rs.g, np.float32).reshape(n, -1),
        "success": np.asarray(rs.success, bool).reshape(n),
        "config": np.asarray(rs.config),
        "meta": np.asarray(json.dumps(_jsonable(rs.meta))),
    }
    if rs.round is not None:
        arrays["round"] = np.asarray(rs.round, np.int32)
    for prefix, cols in (("rec", rs.records), ("energy", rs.energy)):
        for k, v in cols.items():
            v = np.asarray(v)
            if v.shape[:1] != (n,):
                raise DatasetError(f"{path}: field {prefix}/{k} has shape {v.shape}, expected ({n}, ...)")
            arrays[f"{prefix}/{k}"] = v
    atomic_savez(path, arrays)


_REQUIRED = ("format_version", "hand", "object_id", "g", "success")


def load_grasps(path: str | os.PathLike) -> GraspRecordSet:
    """Read one (hand, object) file; a corrupt file or a missing field raises DatasetError naming it."""
    path = Path(path)
    if path.is_dir():
        raise DatasetError(f"{path}: is a folder; expected a grasp .npz file")
    if path.exists() and not zipfile.is_zipfile(path):
        raise DatasetError(f"{path}: not a grasp file; expected an .npz archive (np.savez) with fields "
                           f"{', '.join(_REQUIRED)}")
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise DatasetError(f"{path}: no such grasp file") from None
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as err:
        raise DatasetError(f"{path}: corrupt grasp file ({err})") from None
    for key in _REQUIRED:
        if key not in data:
            raise DatasetError(f"{path}: missing field {key!r}")
    version = int(data["format_version"])
    if version > FORMAT_VERSION:
        raise DatasetError(f"{path}: field 'format_version' is {version}; this g2g reads up to {FORMAT_VERSION}")
    g = data["g"]
    if g.ndim != 2:
        raise DatasetError(f"{path}: field 'g' has shape {g.shape}, expected (N, 9+dof)")
    n = g.shape[0]
    for key, value in data.items():
        if (key in ("success", "round") or "/" in key) and value.shape[:1] != (n,):
            raise DatasetError(f"{path}: field {key!r} has shape {value.shape}, expected ({n}, ...)")
    meta_text = str(data.get("meta", "{}"))
    try:
        meta = json.loads(meta_text) if meta_text else {}
    except json.JSONDecodeError:
        raise DatasetError(f"{path}: field 'meta' is not JSON") from None
    return GraspRecordSet(
        hand=str(data["hand"]),
        object_id=str(data["object_id"]),
        object_set=str(data.get("object_set", "")),
        split=str(data.get("split", "")),
        g=g.astype(np.float32),
        success=data["success"].astype(bool),
        records={k[4:]: v for k, v in data.items() if k.startswith("rec/")},
        energy={k[7:]: v for k, v in data.items() if k.startswith("energy/")},
        round=data.get("round"),
        config=str(data.get("config", "")),
        meta=meta,
        format_version=version,
        path=path,
    )


# ----------------------------------------------------------------------------- the data root


def npz_kind(path: str | os.PathLike) -> str | None:
    """Which of g2g's .npz files ``path`` is, from its keys (no array is read except a translate file's ``g``):
    "dataset" (a (hand, object) grasp file), "translations" (a sweep's ``target_g`` file, or what ``g2g translate
    --out`` writes: ``g`` of shape (S, K, P) with ``source_hand``), "observation" (``g2g data observe``), "other",
    or None where it is no readable .npz."""
    try:
        with np.load(path, allow_pickle=False) as z:
            keys = set(z.files)
            if "format_version" in keys:
                return "dataset"
            if "target_g" in keys or ("g" in keys and "source_hand" in keys and z["g"].ndim == 3):
                return "translations"
    except Exception:  # noqa: BLE001 - missing, a folder, not a zip, truncated: none of ours
        return None
    return "observation" if "hand_points" in keys else "other"


def grasp_path(root: Path, hand: str, object_id: str) -> Path:
    """Where the file of (hand, object) lives under a data root."""
    return Path(root) / "grasps" / hand / f"{object_id}.npz"


def is_complete(root: Path, hand: str, object_id: str) -> bool:
    """Whether (hand, object) has a readable file (what resuming skips)."""
    path = grasp_path(root, hand, object_id)
    if not path.exists():
        return False
    try:
        load_grasps(path)
    except DatasetError:
        return False
    return True


def summarise(rs: GraspRecordSet) -> dict[str, Any]:
    """Manifest entry of one file."""
    pen = rs.penetration
    ok = rs.success
    return {
        "file": str(Path("grasps") / rs.hand / f"{rs.object_id}.npz"),
        "split": rs.split,
        "num_grasps": len(rs),
        "num_success": int(ok.sum()),
        "mean_penetration_success": float(np.nanmean(pen[ok])) if ok.any() and np.isfinite(pen[ok]).any() else None,
        "time_s": rs.meta.get("time_s"),
    }


def write_manifest(root: Path, extra: dict[str, Any] | None = None, update: GraspRecordSet | None = None) -> dict[str, Any]:
    """Rewrite manifest.json atomically and return it: rebuilt from the files on disk, or, with
    ``update``, the old manifest with that one (hand, object) entry replaced."""
    root = Path(root)
    old = read_manifest(root, missing_ok=True) or {}
    hands: dict[str, dict[str, Any]] = {}
    object_set = ""
    if update is not None and old:
        hands = {h: dict(objs) for h, objs in old.get("hands", {}).items()}
        hands.setdefault(update.hand, {})[update.object_id] = summarise(update)
        object_set = update.object_set
    else:
        for path in sorted((root / "grasps").glob("*/*.npz")):
            try:
                rs = load_grasps(path)
            except DatasetError:
                continue
            object_set = object_set or rs.object_set
            hands.setdefault(rs.hand, {})[rs.object_id] = summarise(rs)
    manifest = {
        "format_version": FORMAT_VERSION,
        "object_set": object_set or old.get("object_set", ""),
        "updated": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        **{k: v for k, v in old.items() if k not in ("format_version", "hands", "updated", "object_set")},
        **(extra or {}),
        "hands": hands,
    }
    atomic_write_text(root / MANIFEST, json.dumps(manifest, indent=1, sort_keys=False) + "\n")
    return manifest


def read_manifest(root: Path, missing_ok: bool = False) -> dict[str, Any] | None:
    """The manifest of a data root (DatasetError if unreadable)."""
    path = Path(root) / MANIFEST
    if not path.exists():
        if missing_ok:
            return None
        raise DatasetError(f"{path}: no manifest; is {root} a g2g data root? (make one with `g2g data synth`)")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise DatasetError(f"{path}: corrupt manifest ({err})") from None
    if not isinstance(data, dict) or "hands" not in data:
        raise DatasetError(f"{path}: missing field 'hands'")
    return data


def available(root: Path) -> dict[str, list[str]]:
    """hand -> object ids that have files (from the manifest, else from the folder)."""
    m = read_manifest(root, missing_ok=True)
    if m is not None:
        return {h: sorted(objs) for h, objs in m["hands"].items()}
    out: dict[str, list[str]] = {}
    for path in sorted((Path(root) / "grasps").glob("*/*.npz")):
        out.setdefault(path.parent.name, []).append(path.stem)
    return out
