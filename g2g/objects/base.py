"""GraspObject and ObjectSet: the object side of every grasp (see docs/CONTRACTS.md, Objects).

A GraspObject is one rigid object in its own frame: a closed triangle mesh whose centre of mass
(uniform density) is at the origin, an SDF (negative inside), surface samples, mass properties and
a convex decomposition for physics (cached on disk, see :mod:`g2g.objects.convex`).
"""

from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path
from typing import Any, Iterator

import numpy as np
import torch
import trimesh

from g2g.atomic import atomic_write_text
from g2g.config import ComponentConfig
from g2g.objects.convex import Decomposition, DecompositionSettings, cached_info, convex_decomposition
from g2g.objects.remesh import RemeshError, enclosed_volume, voxel_remesh
from g2g.objects.sdf import SDF, AnalyticSDF, MeshSDF
from g2g.registry import suggest


class ObjectSetError(ValueError):
    """An object set that cannot be built; the message names the file or setting and what was expected."""


@dataclasses.dataclass
class ObjectSetConfig(ComponentConfig):
    """Settings shared by every object set."""

    analytic_sdf: bool = True
    """Use exact analytic SDFs for sphere/box/cylinder/capsule/torus (false: the mesh SDF for all)."""
    sdf_samples: int = 20000
    """Dense surface samples behind the mesh SDF's candidate search (more: more exact, slower)."""
    sdf_neighbours: int = 4
    """Nearest surface samples per query in the mesh SDF; their faces and edge-neighbours are tested exactly."""
    convex_threshold: float = 0.05
    """CoACD concavity threshold for non-convex objects (higher: fewer parts, faster)."""
    convex_max_parts: int = 64
    """Most convex parts per non-convex object (-1: no limit); a low cap merges parts into hulls that bulge out."""
    convex_resolution: int = 500
    """CoACD surface sampling resolution (lower: faster, coarser)."""

    def decomposition_settings(self, preprocess_mode: str = "off") -> DecompositionSettings:
        return DecompositionSettings(
            threshold=float(self.convex_threshold),
            max_parts=int(self.convex_max_parts),
            resolution=int(self.convex_resolution),
            preprocess_mode=preprocess_mode,
        )


# ----------------------------------------------------------------------------- mesh preparation


def prepare_mesh(mesh: trimesh.Trimesh, where: str, repair: bool = True, remesh_resolution: int = 0) -> trimesh.Trimesh:
    """Clean ``mesh``, check it is closed with positive volume, and move its centre of mass to the origin.

    ``where`` names the mesh in error messages (a file path or an object id). With ``repair``, a mesh
    that is not watertight gets its triangle and quad holes filled; if it is still open, every hole is
    capped and the shells merged into one solid (:func:`~g2g.objects.holes.close_holes`: exact, thin
    walls kept); where caps cannot close it (non-manifold edges, pinched holes) and ``remesh_resolution``
    > 0, it is rebuilt by a voxel remesh at that many voxels across its longest side
    (:mod:`g2g.objects.remesh`). What was done is in ``mesh.metadata["g2g_repair"]`` (text);
    ``mesh.metadata["g2g_volume_in"]`` is the volume of the hole-filled original (the capped solid, else
    the input with its holes closed by fans, :func:`~g2g.objects.remesh.enclosed_volume`), to report the change.
    """
    from g2g.objects.holes import close_holes, orient_components  # late: tests patch g2g.objects.holes.close_holes

    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ObjectSetError(f"{where}: no triangles found; expected a closed triangle mesh")
    mesh = trimesh.Trimesh(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces), process=True)
    if not np.all(np.isfinite(mesh.vertices)):
        raise ObjectSetError(f"{where}: mesh has non-finite vertex coordinates")
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.update_faces(mesh.unique_faces())
    mesh.remove_unreferenced_vertices()
    if len(mesh.faces) == 0 or not mesh.area > 0:
        raise ObjectSetError(f"{where}: every triangle has zero area (a degenerate mesh); expected a closed triangle mesh")
    volume_in = abs(enclosed_volume(mesh))
    done = ""
    merged = False  # the shells are already one solid (capped and merged, or remeshed)
    if not mesh.is_watertight and repair:
        open_edges = _open_edge_count(mesh)
        filled = mesh.copy()
        trimesh.repair.fill_holes(filled)
        filled.merge_vertices()
        capped = None if filled.is_watertight else close_holes(mesh)
        if filled.is_watertight:
            mesh, done = filled, f"filled holes ({open_edges} open or non-manifold edges)"
        elif capped is not None:
            mesh, volume_in, merged = capped[0], float(capped[0].volume), True
            done = f"capped {capped[1]} holes ({open_edges} open or non-manifold edges)" + (
                f", {capped[2]} shells merged" if capped[2] > 1 else "")
        elif remesh_resolution > 0:
            if not mesh.is_winding_consistent:  # the winding number needs each shell wound one way
                mesh = orient_components(mesh)
                volume_in = abs(enclosed_volume(mesh))
            try:
                mesh, info = voxel_remesh(mesh, remesh_resolution)
            except RemeshError as err:
                raise ObjectSetError(
                    f"{where}: mesh is not watertight ({open_edges} open or non-manifold edges) and the voxel "
                    f"remesh at {remesh_resolution} voxels found no solid: {err}; expected a closed triangle mesh "
                    "or one that bounds a solid"
                ) from None
            merged = True
            done = (f"voxel remesh at {info.resolution} voxels across ({open_edges} open or non-manifold edges, "
                    f"{info.seconds:.2f} s)")
    if not mesh.is_watertight:
        open_edges = _open_edge_count(mesh)
        hint = ("and could not be repaired" if remesh_resolution > 0 else
                "and filling holes did not close it (remesh_resolution = 0: the voxel remesh is off)") if repair \
            else "(repair is off)"
        raise ObjectSetError(
            f"{where}: mesh is not watertight ({open_edges} open or non-manifold edges) {hint}; "
            "expected a closed, manifold triangle mesh"
        )
    if not mesh.is_winding_consistent or mesh.volume < 0:
        trimesh.repair.fix_normals(mesh)
    if mesh.body_count > 1 and not merged:  # capped or remeshed: already one solid
        try:  # overlapping shells -> one solid
            union = trimesh.boolean.union(mesh.split(only_watertight=False), engine="manifold")
            if isinstance(union, trimesh.Trimesh) and union.is_watertight and union.volume > 0:
                mesh = union
        except Exception:  # noqa: BLE001 - keep the shells as they are
            pass
    if not mesh.volume > 0:
        raise ObjectSetError(f"{where}: mesh encloses no volume ({mesh.volume:.3g} m^3); expected a solid")
    mesh.apply_translation(-mesh.center_mass)
    if done:
        mesh.metadata["g2g_repair"] = done
    mesh.metadata["g2g_volume_in"] = volume_in
    return mesh


def _open_edge_count(mesh: trimesh.Trimesh) -> int:
    _, counts = np.unique(mesh.edges_sorted, axis=0, return_counts=True)
    return int(np.sum(counts != 2))


def stable_unit(text: str) -> float:
    """A number in [0, 1) fixed by ``text`` (sha256), for splits that never change."""
    return int(hashlib.sha256(text.encode()).hexdigest()[:12], 16) / float(16**12)


# ----------------------------------------------------------------------------- GraspObject


class GraspObject:
    """One object: mesh (COM at origin), SDF, samples, mass properties, convex parts."""

    def __init__(
        self,
        id: str,
        mesh: trimesh.Trimesh,
        shape: str = "mesh",
        analytic: AnalyticSDF | None = None,
        convex: bool = False,
        config: ObjectSetConfig | None = None,
        source: str | None = None,
        params: dict[str, Any] | None = None,
    ):
        self.id = id
        self.mesh = mesh
        self.shape = shape
        self.is_convex = bool(convex)
        self.source = source
        self.params = dict(params or {})
        self.split: str | None = None
        self.coacd_preprocess = "off"  # "auto" for meshes of unknown quality (mesh_dir)
        self.repaired = False
        """The source mesh was not watertight and was repaired (mesh_dir)."""
        self.preparation = ""
        """What was done to the source mesh (repair, simplification, volume change); empty if nothing."""
        self.volume_change: float | None = None
        """Final volume over the source mesh's (holes closed by fans), minus 1; None where not measured."""
        self._config = config or ObjectSetConfig()
        self._analytic = analytic if self._config.analytic_sdf else None
        self._mesh_sdf: MeshSDF | None = None
        self._decomposition: Decomposition | None = None

    def __repr__(self) -> str:
        return f"GraspObject({self.id!r}, shape={self.shape!r}, size={self.size:.3f} m, faces={len(self.mesh.faces)})"

    # -- geometry
    @property
    def extents(self) -> np.ndarray:
        """Axis-aligned bounding-box extent (3,) in metres."""
        return np.asarray(self.mesh.extents, dtype=np.float64)

    @property
    def size(self) -> float:
        """Largest bounding-box extent (m)."""
        return float(self.extents.max())

    @property
    def volume(self) -> float:
        return float(self.mesh.volume)

    def surface_samples(self, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """``n`` area-uniform points on the surface and their outward (face) normals, (n, 3) float32 each."""
        rng = np.random.default_rng(seed)
        tris = self.mesh.triangles
        area = self.mesh.area_faces
        face = rng.choice(len(tris), size=int(n), p=area / area.sum())
        r1, r2 = rng.random(int(n)), rng.random(int(n))
        s1 = np.sqrt(r1)
        bary = np.stack([1 - s1, s1 * (1 - r2), s1 * r2], axis=1)
        points = np.einsum("nj,njk->nk", bary, tris[face])
        normals = self.mesh.face_normals[face]
        return points.astype(np.float32), normals.astype(np.float32)

    # -- signed distance
    @property
    def sdf_kind(self) -> str:
        """'analytic' (exact primitive formula) or 'mesh'."""
        return "analytic" if self._analytic is not None else "mesh"

    @property
    def mesh_sdf(self) -> MeshSDF:
        """The mesh-based SDF (built on first use), whatever ``sdf`` uses."""
        if self._mesh_sdf is None:
            self._mesh_sdf = MeshSDF(
                self.mesh, num_samples=self._config.sdf_samples, k=self._config.sdf_neighbours, seed=0
            )
        return self._mesh_sdf

    @property
    def sdf_fn(self) -> SDF:
        return self._analytic if self._analytic is not None else self.mesh_sdf

    def sdf(self, points: torch.Tensor) -> torch.Tensor:
        """Signed distance (...,) at points (..., 3), negative inside; differentiable w.r.t. the points."""
        return self.sdf_fn.sdf(points)

    def sdf_and_normal(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(sdf (...), outward unit normal of the closest surface point (..., 3)); the sdf is differentiable."""
        return self.sdf_fn.sdf_and_normal(points)

    # -- mass
    def mass_properties(self, density: float = 1000.0) -> dict[str, Any]:
        """Uniform-density mass (kg), centre of mass (3,) (~0) and inertia (3, 3) about the COM, object axes."""
        props = trimesh.triangles.mass_properties(self.mesh.triangles, density=float(density), skip_inertia=False)
        return {
            "mass": float(props["mass"]),
            "com": np.asarray(props["center_mass"], dtype=np.float64),
            "inertia": np.asarray(props["inertia"], dtype=np.float64),
            "volume": float(props["volume"]),
            "density": float(density),
        }

    # -- physics
    def decomposition(self) -> Decomposition:
        """The cached convex decomposition (parts, files, folder, from_cache, seconds)."""
        if self._decomposition is None:
            self._decomposition = convex_decomposition(
                self.mesh, self._config.decomposition_settings(self.coacd_preprocess), convex=self.is_convex,
                label=f"object {self.id!r}",
            )
        return self._decomposition

    def cached_decomposition(self) -> dict[str, Any] | None:
        """{"parts", "seconds"} if the convex decomposition is already cached (nothing is computed), else None."""
        if self._decomposition is not None:
            return {"parts": len(self._decomposition.parts), "seconds": float(self._decomposition.seconds)}
        return cached_info(self.mesh, self._config.decomposition_settings(self.coacd_preprocess), convex=self.is_convex)

    def convex_parts(self) -> list[trimesh.Trimesh]:
        """Convex parts for collision (a convex object is its own single part), in the object frame."""
        return self.decomposition().parts

    def convex_part_files(self) -> list[Path]:
        """One OBJ file per convex part (for SAPIEN ``add_convex_collision_from_file``), in the object frame."""
        return list(self.decomposition().files)

    def urdf_path(self, density: float = 1000.0) -> Path:
        """A collision-only URDF (one link 'object', a <collision> per convex part, inertial at ``density``)."""
        dec = self.decomposition()
        props = self.mass_properties(density)
        path = dec.folder / f"object_density{density:g}.urdf"
        if path.exists():
            return path
        i = props["inertia"]
        collisions = "\n".join(
            f'    <collision><geometry><mesh filename="{f.name}"/></geometry></collision>' for f in dec.files
        )
        text = f"""<?xml version="1.0"?>
<robot name="{self.id}">
  <link name="object">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="{props['mass']:.9g}"/>
      <inertia ixx="{i[0, 0]:.9g}" ixy="{i[0, 1]:.9g}" ixz="{i[0, 2]:.9g}" iyy="{i[1, 1]:.9g}" iyz="{i[1, 2]:.9g}" izz="{i[2, 2]:.9g}"/>
    </inertial>
{collisions}
  </link>
</robot>
"""
        atomic_write_text(path, text)
        return path

    def describe(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "id": self.id,
            "shape": self.shape,
            "split": self.split,
            "size": round(self.size, 6),
            "extent": [round(float(e), 6) for e in self.extents],
            "volume": float(f"{self.volume:.6g}"),
            "faces": int(len(self.mesh.faces)),
            "convex": self.is_convex,
            "sdf": self.sdf_kind,
        }
        dec = self.cached_decomposition()  # None: CoACD runs on first use (1-20 s for a non-convex mesh)
        out["convex_parts"] = None if dec is None else dec["parts"]
        out["decomposition_s"] = None if dec is None else round(dec["seconds"], 2)
        if self.source is not None:
            out["source"] = self.source
        if self.preparation:
            out["preparation"] = self.preparation
        if self.volume_change is not None:
            out["volume_change"] = float(f"{self.volume_change:.4g}")
        return out


# ----------------------------------------------------------------------------- ObjectSet


class ObjectSet:
    """A named, ordered collection of objects with a fixed train/test split.

    Subclasses implement ``ids()``, ``_build(id)`` and ``_split(id)``; objects are built lazily.
    """

    name: str = ""

    def __init__(self, config: ObjectSetConfig):
        self.config = config
        self._objects: dict[str, GraspObject] = {}

    def ids(self) -> list[str]:
        raise NotImplementedError

    def _build(self, id: str) -> GraspObject:
        raise NotImplementedError

    def _split(self, id: str) -> str:
        raise NotImplementedError

    def _check_id(self, id: str) -> None:
        known = self.ids()
        if id not in known:
            raise KeyError(f"unknown object {id!r} in object set {self.name!r}{suggest(id, known)}; "
                           f"{len(known)} objects, e.g. {', '.join(known[:4])}")

    def get(self, id: str) -> GraspObject:
        """The object ``id`` (built on first use, then kept)."""
        obj = self._objects.get(id)
        if obj is None:
            self._check_id(id)
            obj = self._build(id)
            obj.split = self._split(id)
            self._objects[id] = obj
        return obj

    def split(self, id: str) -> str:
        """'train' or 'test', fixed by the id."""
        self._check_id(id)
        return self._split(id)

    def train_ids(self) -> list[str]:
        return [i for i in self.ids() if self._split(i) == "train"]

    def test_ids(self) -> list[str]:
        return [i for i in self.ids() if self._split(i) == "test"]

    def objects(self) -> list[GraspObject]:
        return [self.get(i) for i in self.ids()]

    def describe(self) -> list[dict[str, Any]]:
        """One dict per object: id, shape, split, size, extent (xyz), volume, faces, convex, sdf[, source]."""
        return [self.get(i).describe() for i in self.ids()]

    def __len__(self) -> int:
        return len(self.ids())

    def __iter__(self) -> Iterator[GraspObject]:
        return iter(self.objects())

    def __contains__(self, id: object) -> bool:
        return id in self.ids()

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name!r}, {len(self)} objects)"
