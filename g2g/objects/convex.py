"""Convex decomposition for physics, cached on disk.

Parts live under ``<cache>/objects/convex/<key>/part_NNN.obj`` (one closed convex mesh per file,
loadable by SAPIEN's ``add_convex_collision_from_file``), with ``meta.json`` beside them. ``key``
hashes the mesh (vertices and faces) and the decomposition settings, so a changed mesh or setting
gets a fresh decomposition. Writes are atomic (a temporary folder renamed into place), so parallel
workers never see half an entry. Convex meshes are their own single part (CoACD is not run).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

CACHE_VERSION = 1


from g2g.runtime import cache_dir  # noqa: E402  (re-exported: one place reads G2G_CACHE)


@dataclass(frozen=True)
class DecompositionSettings:
    """CoACD settings that change the result (part of the cache key)."""

    threshold: float = 0.05
    max_parts: int = 64
    resolution: int = 500
    mcts_iterations: int = 30
    mcts_nodes: int = 10
    preprocess_mode: str = "off"  # "auto": CoACD remeshes non-manifold input first (slower)
    preprocess_resolution: int = 30
    seed: int = 0


def mesh_hash(mesh: trimesh.Trimesh) -> str:
    """sha256 of the mesh's vertices (rounded to 1e-9 m) and faces."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(np.round(np.asarray(mesh.vertices, dtype=np.float64), 9)).astype("<f8").tobytes())
    h.update(np.ascontiguousarray(np.asarray(mesh.faces, dtype=np.int64)).astype("<i8").tobytes())
    return h.hexdigest()


def cache_key(mesh: trimesh.Trimesh, settings: DecompositionSettings, convex: bool) -> str:
    h = hashlib.sha256()
    h.update(mesh_hash(mesh).encode())
    extra = {"v": CACHE_VERSION, "convex": bool(convex), "settings": None if convex else asdict(settings)}
    h.update(json.dumps(extra, sort_keys=True).encode())
    return h.hexdigest()[:32]


@dataclass
class Decomposition:
    parts: list[trimesh.Trimesh]
    files: list[Path]
    folder: Path
    from_cache: bool
    seconds: float


def _load(folder: Path) -> Decomposition | None:
    meta_path = folder / "meta.json"
    try:
        meta = json.loads(meta_path.read_text())
        files = [folder / name for name in meta["parts"]]
        parts = [trimesh.load(str(f), force="mesh", process=False) for f in files]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    if not parts or any(len(p.faces) == 0 for p in parts):
        return None
    return Decomposition(parts, files, folder, True, float(meta.get("seconds", 0.0)))


def cached_info(mesh: trimesh.Trimesh, settings: DecompositionSettings | None = None, convex: bool = False,
                root: Path | None = None) -> dict[str, Any] | None:
    """{"parts", "seconds"} of the cached decomposition of ``mesh`` (meta.json only, nothing computed), or None."""
    folder = (root or cache_dir()) / "objects" / "convex" / cache_key(mesh, settings or DecompositionSettings(), convex)
    try:
        meta = json.loads((folder / "meta.json").read_text())
        return {"parts": len(meta["parts"]), "seconds": float(meta.get("seconds", 0.0))}
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _run_coacd(mesh: trimesh.Trimesh, s: DecompositionSettings) -> list[trimesh.Trimesh]:
    import coacd

    coacd.set_log_level("error")
    result = coacd.run_coacd(
        coacd.Mesh(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)),
        threshold=s.threshold,
        max_convex_hull=s.max_parts,
        preprocess_mode=s.preprocess_mode,
        preprocess_resolution=s.preprocess_resolution,
        resolution=s.resolution,
        mcts_nodes=s.mcts_nodes,
        mcts_iterations=s.mcts_iterations,
        seed=s.seed,
    )
    parts = []
    for item in result:
        v, f = (item.vertices, item.indices) if hasattr(item, "vertices") else (item[0], item[1])
        part = trimesh.Trimesh(np.asarray(v), np.asarray(f), process=True)
        if len(part.faces) >= 4:
            parts.append(part.convex_hull)
    return parts


def convex_decomposition(
    mesh: trimesh.Trimesh, settings: DecompositionSettings | None = None, convex: bool = False, root: Path | None = None,
    label: str = "",
) -> Decomposition:
    """Convex parts of ``mesh`` (cached). ``convex=True``: the mesh is convex; its hull is the one part."""
    settings = settings or DecompositionSettings()
    root = (root or cache_dir()) / "objects" / "convex"
    folder = root / cache_key(mesh, settings, convex)
    found = _load(folder)
    if found is not None:
        return found
    if folder.exists():  # unreadable leftover: recompute
        shutil.rmtree(folder, ignore_errors=True)
    t0 = time.perf_counter()
    if not convex:  # CoACD takes 1-20 s per object on first use: say so (cached afterwards)
        print(f"g2g: convex decomposition of {label or 'a mesh'} (CoACD, first use; cached in {root}) ...",
              file=sys.stderr, flush=True)
    parts = [mesh.convex_hull] if convex else _run_coacd(mesh, settings)
    if not convex:
        print(f"g2g: convex decomposition of {label or 'a mesh'}: {len(parts)} parts in "
              f"{time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
    if not parts:
        parts = [mesh.convex_hull]
    seconds = time.perf_counter() - t0
    root.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=root, prefix=f".{folder.name}.tmp"))
    try:
        names = []
        for i, part in enumerate(parts):
            name = f"part_{i:03d}.obj"
            part.export(str(tmp / name), file_type="obj", include_normals=False)
            names.append(name)
        meta = {
            "parts": names,
            "seconds": seconds,
            "convex_input": bool(convex),
            "mesh_sha256": mesh_hash(mesh),
            "settings": asdict(settings),
            "version": CACHE_VERSION,
        }
        (tmp / "meta.json").write_text(json.dumps(meta, indent=1))
        try:
            os.replace(tmp, folder)
        except OSError:  # another worker got there first
            shutil.rmtree(tmp, ignore_errors=True)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    found = _load(folder)
    if found is None:  # pragma: no cover - unreadable cache folder
        raise RuntimeError(f"could not write the convex decomposition cache at {folder}")
    found.from_cache = False
    found.seconds = seconds
    return found
