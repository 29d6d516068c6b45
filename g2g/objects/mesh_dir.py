"""Object set from a folder of mesh files (OBJ/STL/GLB/...), each rescaled to a target size.

Ids are the file stems (lower-cased; characters other than letters, digits, '-' and '_' become '_').
Every file is checked when the set is built, and prepared (repaired, simplified, rescaled) once per
file content and settings: the result is cached under ``$G2G_CACHE`` (:mod:`g2g.objects.prepared`),
so a later build reads one small meta.json a file, and an object's mesh is read when it is first used.
A mesh that is not watertight is repaired (every hole capped, :mod:`g2g.objects.holes`, else a voxel
remesh at ``remesh_resolution``, :mod:`g2g.objects.remesh`) and its volume change against the
hole-filled original is reported; a file that still cannot be used is skipped, its reason in
``report`` (``skip_bad = false``: all bad files in one :class:`ObjectSetError`). Split: an object is test when sha256(id) maps below ``test_fraction``
(fixed by the id alone); if that leaves a split empty (tiny folders) the id nearest the threshold
moves across, so both splits are non-empty whenever there are two or more objects.
"""

from __future__ import annotations

import dataclasses
import hashlib
import re
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from g2g.config import check_ranges
from g2g.objects.base import GraspObject, ObjectSet, ObjectSetConfig, ObjectSetError, prepare_mesh, stable_unit
from g2g.objects.prepared import prepared_key, read_mesh, read_meta, write_entry
from g2g.registry import register

DEFAULT_EXTENSIONS = ["obj", "stl", "glb", "gltf", "ply", "off"]
FILE = "<file>"
"""Stands for the file's path in a cached skip reason (the cache is keyed by content, not by path)."""


@dataclasses.dataclass
class MeshDirConfig(ObjectSetConfig):
    """A folder of mesh files."""

    path: str = ""
    """Folder holding the mesh files (searched recursively)."""
    target_size: float = 0.1
    """Each mesh is scaled uniformly so that its largest bounding-box extent is this (m)."""
    extensions: list[str] = dataclasses.field(default_factory=lambda: list(DEFAULT_EXTENSIONS))
    """File extensions to load (case-insensitive, without the dot)."""
    test_fraction: float = 0.25
    """Expected fraction of objects in the test split (by a hash of the id)."""
    repair: bool = True
    """Repair meshes that are not watertight: fill triangle/quad holes, else a voxel remesh (remesh_resolution)."""
    remesh_resolution: int = 64
    """Voxels across the longest side for the voxel remesh of open or non-manifold meshes (0: off, those files
    are skipped); at 64 and target_size 0.1 m a voxel is 1.6 mm. Features thinner than a voxel are lost."""
    remesh_max_volume_change: float = 0.5
    """Skip a remeshed file whose volume changed by more than this fraction of the input's (holes closed by fans)."""
    max_faces: int = 5000
    """Simplify meshes with more faces toward this many (manifold3d), as far as the volume stays within 1 %; 0 keeps
    them as they are."""
    convex_tolerance: float = 1e-3
    """A mesh within this fraction of its hull's volume is treated as convex (one part, no CoACD)."""
    skip_bad: bool = True
    """Skip files that cannot be used (listed in the set's report) instead of failing the whole set."""

    def __post_init__(self) -> None:
        check_ranges(self, remesh_max_volume_change=">0")
        if self.remesh_resolution != 0 and not 8 <= self.remesh_resolution <= 256:
            raise ValueError(f"'remesh_resolution' must be 0 (off) or in [8, 256] voxels, got {self.remesh_resolution!r}")


def _sanitize(stem: str) -> str:
    return re.sub(r"[^a-z0-9_\-]", "_", stem.lower())


def _load_file(path: Path) -> trimesh.Trimesh:
    try:
        loaded = trimesh.load(str(path), force="mesh", process=False)
    except Exception as err:  # noqa: BLE001 - every reader error becomes one message
        raise ObjectSetError(f"{path}: cannot read mesh ({type(err).__name__}: {err}); expected a triangle mesh file") from None
    if not isinstance(loaded, trimesh.Trimesh) or len(getattr(loaded, "faces", [])) == 0:
        raise ObjectSetError(f"{path}: no triangles found; expected a triangle mesh file")
    return loaded


SIMPLIFY_MAX_VOLUME_CHANGE = 0.01
"""A simplification that changes the volume by more than this fraction is not taken (thin walls collapse)."""


def _simplify(mesh: trimesh.Trimesh, max_faces: int) -> trimesh.Trimesh:
    """Fewer faces by manifold3d's simplify, the tolerance grown until the count fits (best effort) or the
    volume would change by more than SIMPLIFY_MAX_VOLUME_CHANGE (then the last result within it is kept)."""
    import manifold3d

    try:
        m = manifold3d.Manifold(
            manifold3d.Mesh(vert_properties=mesh.vertices.astype(np.float32), tri_verts=mesh.faces.astype(np.uint32))
        )
    except Exception:  # noqa: BLE001 - not a manifold: keep the mesh
        return mesh
    best = mesh
    volume = float(mesh.volume)
    tol = 2e-4 * float(np.max(mesh.extents))
    for _ in range(12):
        out = m.simplify(tol).to_mesh()
        cand = trimesh.Trimesh(np.asarray(out.vert_properties)[:, :3], np.asarray(out.tri_verts), process=True)
        if not (cand.is_watertight and cand.volume > 0 and len(cand.faces) >= 4):
            tol *= 1.6
            continue
        if abs(float(cand.volume) / volume - 1) > SIMPLIFY_MAX_VOLUME_CHANGE:
            break
        best = cand
        if len(cand.faces) <= max_faces:
            break
        tol *= 1.6
    return best


def fit_mesh(mesh: trimesh.Trimesh, size: float, max_faces: int, convex_tolerance: float) -> tuple[trimesh.Trimesh, float, bool]:
    """Scale to ``size`` (largest extent, m), simplify past ``max_faces`` (then re-scale), centre the centre of
    mass at the origin: (mesh, total scale, whether it is convex within ``convex_tolerance`` of its hull)."""
    scale = size / float(np.max(mesh.extents))
    mesh.apply_scale(scale)
    if max_faces and len(mesh.faces) > max_faces:
        mesh = _simplify(mesh, max_faces)
        again = size / float(np.max(mesh.extents))
        mesh.apply_scale(again)
        scale *= again
    mesh.apply_translation(-mesh.center_mass)
    convex = float(mesh.convex_hull.volume) <= float(mesh.volume) * (1.0 + convex_tolerance)
    return mesh, scale, convex


@register("object_set", "mesh_dir", config=MeshDirConfig)
class MeshDirObjectSet(ObjectSet):
    """Meshes from a folder, rescaled to a target size."""

    name = "mesh_dir"

    def __init__(self, config: MeshDirConfig | None = None):
        config = config or MeshDirConfig(name="mesh_dir")
        super().__init__(config)
        if not str(config.path):
            raise ObjectSetError("mesh_dir: 'path' is not set; expected a folder of mesh files (e.g. --set objects.path=DIR)")
        if not config.target_size > 0:
            raise ObjectSetError(f"mesh_dir: 'target_size' must be positive (m), got {config.target_size}")
        if not 0 <= config.test_fraction < 1:
            raise ObjectSetError(f"mesh_dir: 'test_fraction' must be in [0, 1), got {config.test_fraction}")
        root = Path(config.path).expanduser()
        exts = {e.lower().lstrip(".") for e in config.extensions}
        if not root.is_dir():
            what = "is a file, not a folder" if root.exists() else "does not exist"
            raise ObjectSetError(f"mesh_dir: {root} {what}; expected a folder of {'/'.join(sorted(exts))} files")
        files = sorted(p for p in root.rglob("*") if p.is_file() and p.suffix.lower().lstrip(".") in exts)
        if not files:
            raise ObjectSetError(f"mesh_dir: no mesh files in {root}; expected files ending in {', '.join('.' + e for e in sorted(exts))}")
        by_id: dict[str, Path] = {}
        by_hash: dict[str, Path] = {}
        self.report: list[dict[str, Any]] = []
        """One row per file: file, id, status ('ok', 'repaired', 'skipped'), detail and volume_change (the
        final mesh's volume over its hole-filled original's, minus 1, after repair and simplification; None
        if skipped)."""
        for f in files:
            oid = _sanitize(f.stem)
            digest = hashlib.sha256(f.read_bytes()).hexdigest()
            if digest in by_hash:
                self.report.append({"file": str(f), "id": oid, "status": "skipped",
                                    "detail": f"byte-identical to {by_hash[digest]}", "volume_change": None})
                continue
            if oid in by_id:
                raise ObjectSetError(f"mesh_dir: {by_id[oid]} and {f} both give object id {oid!r}; rename one")
            by_id[oid], by_hash[digest] = f, f
        self.root = root
        self._files = dict(by_id)
        self._keys: dict[str, str] = {}
        self._meta: dict[str, dict[str, Any]] = {}
        settings = self.prepare_settings()
        digests = {str(p): d for d, p in by_hash.items()}
        errors: list[str] = []
        for oid, f in by_id.items():  # prepared once per file content and settings (cached), built on first use
            key = self._keys[oid] = prepared_key(digests[str(f)], settings)
            meta = read_meta(key)
            if meta is None:
                meta = self._prepare(oid, f, key)
            self._meta[oid] = meta
            detail = meta["detail"].replace(FILE, str(f))  # the entry is this content's, wherever it lies
            self.report.append({"file": str(f), "id": oid, "status": meta["status"], "detail": detail,
                                "volume_change": meta["volume_change"]})
            if meta["status"] == "skipped":
                errors.append(detail)
        usable = sorted(i for i, m in self._meta.items() if m["status"] != "skipped")
        if errors and (not config.skip_bad or not usable):
            head = f"mesh_dir {root}: {len(errors)} of {len(by_id)} mesh files are unusable"
            raise ObjectSetError(head + ": " + "; ".join(errors))
        self._ids = usable
        self._splits = self._assign_splits()
        for oid, obj in self._objects.items():
            obj.split = self._splits[oid]

    def prepare_settings(self) -> dict[str, Any]:
        """The fields that change a prepared mesh (its cache key, :mod:`g2g.objects.prepared`)."""
        cfg = self.config
        return {"repair": bool(cfg.repair), "remesh_resolution": int(cfg.remesh_resolution),
                "remesh_max_volume_change": float(cfg.remesh_max_volume_change), "max_faces": int(cfg.max_faces),
                "target_size": float(cfg.target_size), "convex_tolerance": float(cfg.convex_tolerance)}

    def _prepare(self, oid: str, path: Path, key: str) -> dict[str, Any]:
        """Prepare one file now (the object is kept), cache it, and return its meta (report row and flags)."""
        try:
            obj = self._objects[oid] = self._load(oid, path)
        except ObjectSetError as err:
            meta = {"status": "skipped", "detail": str(err).replace(str(path), FILE), "volume_change": None}
            write_entry(key, meta)
            return meta
        meta = {"status": "repaired" if obj.repaired else "ok", "detail": obj.preparation,
                "volume_change": obj.volume_change, "convex": obj.is_convex}
        write_entry(key, meta, obj.mesh.vertices, obj.mesh.faces)
        return meta

    def _load(self, oid: str, path: Path) -> GraspObject:
        cfg = self.config
        raw = _load_file(path)
        mesh = prepare_mesh(raw, str(path), repair=cfg.repair, remesh_resolution=cfg.remesh_resolution)
        repair = mesh.metadata.get("g2g_repair", "")
        volume_in = float(mesh.metadata["g2g_volume_in"])
        faces_before = len(mesh.faces)
        mesh, scale, convex = fit_mesh(mesh, cfg.target_size, cfg.max_faces, cfg.convex_tolerance)
        change = float(mesh.volume) / (volume_in * scale**3) - 1.0 if volume_in > 0 else float("nan")
        notes = [repair] if repair else []
        if len(mesh.faces) != faces_before:
            notes.append(f"simplified {faces_before} -> {len(mesh.faces)} faces")
        if notes:
            notes.append(f"volume {100 * change:+.2f} %")
        if repair.startswith("voxel remesh") and not abs(change) <= cfg.remesh_max_volume_change:
            raise ObjectSetError(
                f"{path}: {'; '.join(notes)}, more than remesh_max_volume_change = {cfg.remesh_max_volume_change:g} "
                "(walls thinner than a voxel? raise objects.remesh_resolution); expected a mesh the remesh keeps"
            )
        obj = GraspObject(oid, mesh, shape="mesh", convex=convex, config=cfg, source=str(path))
        obj.coacd_preprocess = "auto"
        obj.repaired = bool(repair)
        obj.preparation = "; ".join(notes)
        obj.volume_change = change if np.isfinite(change) else None
        return obj

    def _assign_splits(self) -> dict[str, str]:
        frac = self.config.test_fraction
        u = {i: stable_unit(f"mesh_dir:{i}") for i in self._ids}
        out = {i: ("test" if u[i] < frac else "train") for i in self._ids}
        if len(self._ids) >= 2 and frac > 0:
            if "test" not in out.values():
                out[min(u, key=u.get)] = "test"
            if "train" not in out.values():
                out[max(u, key=u.get)] = "train"
        return out

    def ids(self) -> list[str]:
        return list(self._ids)

    def _split(self, id: str) -> str:
        return self._splits[id]

    def _build(self, id: str) -> GraspObject:
        """The object from its cached prepared mesh (prepared again if the entry has gone)."""
        meta, path = self._meta[id], self._files[id]
        arrays = read_mesh(self._keys[id])
        if arrays is None:
            self._prepare(id, path, self._keys[id])
            return self._objects[id]
        mesh = trimesh.Trimesh(arrays[0], arrays[1], process=False)
        obj = GraspObject(id, mesh, shape="mesh", convex=bool(meta["convex"]), config=self.config, source=str(path))
        obj.coacd_preprocess = "auto"
        obj.repaired = meta["status"] == "repaired"
        obj.preparation = meta["detail"]
        obj.volume_change = meta["volume_change"]
        return obj
