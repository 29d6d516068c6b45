"""Prepared meshes of file-based object sets, cached on disk.

Why: preparing a mesh file (repair, simplification to ``max_faces``, rescaling) takes 0.1-2 s a file,
and a command that needs one object of a 26-file folder paid it for every file on every call.
Entries live under ``<cache>/objects/prepared/<key>/`` (``mesh.npz``: the final vertices and faces,
float64 and int64, bit-exact, so the convex-decomposition cache keyed by the mesh hits again;
``meta.json``: the file's report row and the object's flags). ``key`` hashes the file's bytes, the
settings that change the result and :data:`CACHE_VERSION`, as :mod:`g2g.objects.convex` does for
decompositions; a file that cannot be used is cached too (its reason), so it is not retried each call.
Writes are atomic (a temporary folder renamed into place): parallel workers never see half an entry.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from g2g.runtime import cache_dir

CACHE_VERSION = 1
"""Bump when the preparation itself changes (repair, simplification): old entries are then not read."""


def prepared_key(file_sha256: str, settings: dict[str, Any]) -> str:
    """The cache key of one file prepared with ``settings`` (JSON-able values)."""
    h = hashlib.sha256()
    h.update(file_sha256.encode())
    h.update(json.dumps({"v": CACHE_VERSION, "settings": settings}, sort_keys=True).encode())
    return h.hexdigest()[:32]


def _folder(key: str, root: Path | None) -> Path:
    return (root or cache_dir()) / "objects" / "prepared" / key


def read_meta(key: str, root: Path | None = None) -> dict[str, Any] | None:
    """The cached entry's meta.json (None: not cached, or unreadable)."""
    folder = _folder(key, root)
    try:
        meta = json.loads((folder / "meta.json").read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(meta, dict) or meta.get("version") != CACHE_VERSION or "status" not in meta:
        return None
    if meta["status"] != "skipped" and not (folder / "mesh.npz").is_file():
        return None
    return meta


def read_mesh(key: str, root: Path | None = None) -> tuple[np.ndarray, np.ndarray] | None:
    """(vertices (V, 3) float64, faces (F, 3) int64) of a cached entry, or None if it cannot be read."""
    try:
        with np.load(_folder(key, root) / "mesh.npz", allow_pickle=False) as data:
            return np.asarray(data["vertices"], np.float64), np.asarray(data["faces"], np.int64)
    except (OSError, ValueError, KeyError):
        return None


def write_entry(key: str, meta: dict[str, Any], vertices: np.ndarray | None = None, faces: np.ndarray | None = None,
                root: Path | None = None) -> None:
    """Store one entry atomically (a failure to write is not an error: the next call prepares again)."""
    folder = _folder(key, root)
    try:
        folder.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(dir=folder.parent, prefix=f".{key}.tmp"))
    except OSError:
        return
    try:
        if vertices is not None:
            with open(tmp / "mesh.npz", "wb") as fh:
                np.savez(fh, vertices=np.asarray(vertices, np.float64), faces=np.asarray(faces, np.int64))
        (tmp / "meta.json").write_text(json.dumps({**meta, "version": CACHE_VERSION}, indent=1))
        if folder.exists():  # an unreadable leftover
            shutil.rmtree(folder, ignore_errors=True)
        try:
            os.replace(tmp, folder)
        except OSError:  # another process got there first
            pass
    except OSError:
        pass
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
