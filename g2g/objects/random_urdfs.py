"""Object set of pybullet's ``random_urdfs``: 1000 irregular blobs that install from PyPI (``pip install 'g2g[objects]'``).

The pybullet wheel ships ``pybullet_data/random_urdfs/NNN/NNN.urdf`` (found through
``pybullet_data.getDataPath()``; importing ``pybullet_data`` does not start the simulator). Each URDF
names an OBJ and its ``<mesh scale=...>``; the OBJ is a V-HACD decomposition of a blob, one ``o`` group
per convex piece, the pieces touching along faces. A plain union keeps touching pieces as separate shells
(internal faces, wrong SDF inside), so each piece is replaced by its convex hull grown by
:data:`PIECE_GROW` about its centroid, and the pieces are united (manifold) into one solid, then cleaned by
:func:`~g2g.objects.base.prepare_mesh` like every mesh set. :data:`UNUSABLE` lists the numbers whose
pieces do not form one connected solid even then (measured over all 1000 of pybullet 3.2.7's data by
``tests/test_objects_random_urdfs.py::test_unusable_list_is_exact``, marked slow); they are never ids.

Ids are ``blob_NNN`` (N = the folder number); ``count`` takes the first usable numbers, so a larger
``count`` only appends objects. Size: each URDF's scale (largest extent 0.8-21 cm; 5 %, 50 %, 95 %: 9, 12, 15 cm),
clamped to [min_size, max_size]; or, with ``target_size > 0``, every object scaled to that largest
extent like ``mesh_dir``. Split: number ``N % test_every == 1`` is test (fixed by the number alone:
the same on every machine and for every ``count``).
"""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import trimesh

from g2g.objects.base import GraspObject, ObjectSet, ObjectSetConfig, ObjectSetError, prepare_mesh
from g2g.objects.mesh_dir import fit_mesh
from g2g.registry import register

TOTAL = 1000
"""Objects in pybullet_data/random_urdfs (000 ... 999)."""

PIECE_GROW = 0.005
"""Each convex piece grows by this fraction about its centroid before the union, so face-touching pieces fuse."""

UNUSABLE: dict[int, str] = {
    **{n: "its convex pieces do not form one connected solid" for n in (
        72, 86, 217, 232, 350, 439, 479, 497, 556, 578, 580, 668, 706, 777, 781, 784, 815, 840, 897, 990)},
    **{n: "the union of its pieces kept a non-manifold edge when the list was made (left out since, so that ids stay)"
       for n in (230, 432)},
    168: "its OBJ has non-finite vertex coordinates",
}
"""Object numbers left out of the set, and why (23 of pybullet 3.2.7's 1000; 977 usable)."""

MISSING_PYBULLET = "object set 'random_urdfs' needs pybullet: pip install 'g2g[objects]'"


@dataclasses.dataclass
class RandomURDFsConfig(ObjectSetConfig):
    """pybullet's random_urdfs blobs."""

    count: int = 100
    """How many objects: the first usable object numbers (at most 977 of the 1000; see UNUSABLE)."""
    test_every: int = 5
    """Object number N is in the test split when N % test_every == 1 (default: one in five)."""
    target_size: float = 0.0
    """0: each URDF's <mesh scale>, clamped to [min_size, max_size]; > 0: every object scaled to this largest extent (m)."""
    min_size: float = 0.05
    """Smallest largest-extent (m) with target_size 0; smaller objects are scaled up to it."""
    max_size: float = 0.15
    """Largest largest-extent (m) with target_size 0; larger objects are scaled down to it."""
    max_faces: int = 5000
    """Simplify meshes with more faces toward this many (manifold3d); 0 keeps them as they are."""
    convex_tolerance: float = 1e-3
    """A mesh within this fraction of its hull's volume is treated as convex (one part, no CoACD)."""


def data_root() -> Path:
    """pybullet_data/random_urdfs of the installed pybullet (ObjectSetError saying how to install it if absent)."""
    try:
        import pybullet_data
    except ImportError:
        raise ObjectSetError(MISSING_PYBULLET) from None
    root = Path(pybullet_data.getDataPath()) / "random_urdfs"
    if not root.is_dir():
        raise ObjectSetError(f"object set 'random_urdfs': {root} not found; expected pybullet's random_urdfs "
                             "(reinstall: pip install --force-reinstall 'pybullet>=3.2')")
    return root


def usable_numbers() -> list[int]:
    """Every object number the set can hold, in order."""
    return [n for n in range(TOTAL) if n not in UNUSABLE]


def read_urdf_mesh(urdf: Path) -> tuple[Path, np.ndarray]:
    """(OBJ path, (3,) scale) of the first <collision> mesh of ``urdf`` (else its first <visual> mesh)."""
    try:
        root = ET.parse(urdf).getroot()
    except (OSError, ET.ParseError) as err:
        raise ObjectSetError(f"{urdf}: cannot read URDF ({type(err).__name__}: {err})") from None
    mesh = root.find(".//collision/geometry/mesh")
    mesh = mesh if mesh is not None else root.find(".//visual/geometry/mesh")
    if mesh is None or not mesh.get("filename"):
        raise ObjectSetError(f"{urdf}: no <mesh filename=...> in a <collision> or <visual>; expected a mesh URDF")
    try:
        scale = np.array([float(s) for s in (mesh.get("scale") or "1 1 1").split()], dtype=np.float64)
    except ValueError:
        raise ObjectSetError(f"{urdf}: <mesh scale={mesh.get('scale')!r}> is not three numbers") from None
    scale = np.repeat(scale, 3) if scale.size == 1 else scale
    if scale.shape != (3,) or not np.all(np.isfinite(scale)) or not np.all(scale > 0):
        raise ObjectSetError(f"{urdf}: <mesh scale={mesh.get('scale')!r}> must be three positive numbers")
    return urdf.parent / mesh.get("filename"), scale


def read_pieces(obj: Path) -> list[np.ndarray]:
    """The vertices (n, 3) of each ``o`` group (convex piece) of an OBJ file, in file order."""
    vertices: list[list[float]] = []
    groups: list[list[int]] = []
    try:
        with open(obj) as fh:
            for line in fh:
                if line.startswith("v "):
                    vertices.append([float(x) for x in line.split()[1:4]])
                elif line.startswith("o ") or (line.startswith("f ") and not groups):
                    groups.append([])
                    if line.startswith("f "):
                        groups[-1].extend(int(tok.split("/")[0]) for tok in line.split()[1:])
                elif line.startswith("f "):
                    groups[-1].extend(int(tok.split("/")[0]) for tok in line.split()[1:])
    except (OSError, ValueError) as err:
        raise ObjectSetError(f"{obj}: cannot read OBJ ({type(err).__name__}: {err})") from None
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    out = []
    for g in groups:
        idx = np.unique(np.asarray(g, dtype=np.int64))
        idx = np.where(idx < 0, idx + len(v) + 1, idx) - 1  # OBJ indices are 1-based; negative: from the end
        if len(idx) and idx.min() >= 0 and idx.max() < len(v):
            out.append(v[idx])
    return out


def fuse_pieces(pieces: list[np.ndarray], where: str) -> trimesh.Trimesh:
    """One solid: the union of each piece's convex hull, grown by PIECE_GROW about its centroid."""
    hulls = []
    for p in pieces:
        if len(p) < 4 or not np.all(np.isfinite(p)):
            continue
        try:
            hull = trimesh.convex.convex_hull(p)
        except Exception:  # noqa: BLE001 - a flat or degenerate piece adds nothing
            continue
        if not hull.volume > 0:
            continue
        c = hull.centroid
        hull.apply_translation(-c)
        hull.apply_scale(1.0 + PIECE_GROW)
        hull.apply_translation(c)
        hulls.append(hull)
    if not hulls:
        raise ObjectSetError(f"{where}: no convex piece with volume (non-finite or flat vertices)")
    mesh = hulls[0] if len(hulls) == 1 else trimesh.boolean.union(hulls, engine="manifold")
    if not isinstance(mesh, trimesh.Trimesh) or mesh.body_count != 1:
        raise ObjectSetError(f"{where}: its {len(hulls)} convex pieces form {getattr(mesh, 'body_count', 0)} "
                             "separate solids; expected one connected object")
    return remove_slivers(mesh)


def remove_slivers(mesh: trimesh.Trimesh, height: float = 1e-8, collapse: float = 1e-3, passes: int = 20) -> trimesh.Trimesh:
    """``mesh`` without the near-zero-area triangles a union leaves where faces cross at small angles.

    ``prepare_mesh`` drops triangles thinner than ``height`` (trimesh's ``tol.merge``), which would open
    holes. Here a sliver with an edge shorter than ``collapse`` x the mesh's size has that edge collapsed
    to its midpoint, and any other (a vertex on the opposite edge) has that edge flipped, so the surface
    stays closed and moves by less than ``collapse`` x size (0.1 mm on a 10 cm object, less than PIECE_GROW).
    """
    short = float(collapse) * float(np.max(mesh.extents))
    V = np.array(mesh.vertices, dtype=np.float64)
    F = np.array(mesh.faces, dtype=np.int64)
    for _ in range(passes):
        m = trimesh.Trimesh(V, F, process=False)
        bad = np.flatnonzero(~m.nondegenerate_faces(height))
        if len(bad) == 0:
            break
        edge_faces: dict[tuple[int, int], list[int]] = {}
        for fi, tri in enumerate(F):
            for k in range(3):
                a, b = int(tri[k]), int(tri[(k + 1) % 3])
                edge_faces.setdefault((min(a, b), max(a, b)), []).append(fi)
        touched: set[int] = set()
        keep = np.ones(len(F), dtype=bool)
        for fi in bad:
            tri = [int(x) for x in F[fi]]
            if touched & set(tri) or not keep[fi]:
                continue  # a neighbour changed in this pass: look again in the next
            p = V[tri]
            lengths = np.linalg.norm(p[[1, 2, 0]] - p, axis=1)  # edge k: tri[k] -> tri[k + 1]
            k = int(np.argmin(lengths))
            if lengths[k] <= short:  # needle: collapse the short edge
                i, j = tri[k], tri[(k + 1) % 3]
                around = set(edge_faces.get((min(i, j), max(i, j)), []))
                faces_j = np.flatnonzero((F == j).any(axis=1))
                V[i] = 0.5 * (V[i] + V[j])
                F[F == j] = i
                keep[list(around)] = False
                touched.update(int(x) for x in F[faces_j].ravel())
                touched.update((i, j))
                continue
            k = int(np.argmax(lengths))  # cap: flip the long edge a -> b, opposite c
            a, b, c = tri[k], tri[(k + 1) % 3], tri[(k + 2) % 3]
            others = [g for g in edge_faces.get((min(a, b), max(a, b)), []) if g != fi]
            if len(others) != 1 or not keep[others[0]]:
                continue
            g = others[0]
            d = next(int(x) for x in F[g] if int(x) not in (a, b))
            if (min(c, d), max(c, d)) in edge_faces or touched & {d}:
                continue  # flipping would duplicate an edge
            F[fi] = (c, a, d)
            F[g] = (d, b, c)
            touched.update((a, b, c, d))
        F = F[keep]
        F = F[(F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2]) & (F[:, 2] != F[:, 0])]
    out = trimesh.Trimesh(V, F, process=False)
    out.remove_unreferenced_vertices()
    return out


@register("object_set", "random_urdfs", config=RandomURDFsConfig)
class RandomURDFsObjectSet(ObjectSet):
    """pybullet's 1000 irregular random_urdfs blobs (pybullet extra), URDF scale clamped to 5-15 cm."""

    name = "random_urdfs"

    def __init__(self, config: RandomURDFsConfig | None = None):
        config = config or RandomURDFsConfig(name="random_urdfs")
        super().__init__(config)
        numbers = usable_numbers()
        if not 1 <= config.count <= len(numbers):
            raise ObjectSetError(f"random_urdfs 'count' must be in [1, {len(numbers)}] (usable objects), got {config.count}")
        if config.test_every < 2:
            raise ObjectSetError(f"random_urdfs 'test_every' must be at least 2, got {config.test_every}")
        if config.target_size < 0 or not np.isfinite(config.target_size):
            raise ObjectSetError(f"random_urdfs 'target_size' must be 0 (URDF scale) or positive (m), got {config.target_size}")
        if not 0 < config.min_size <= config.max_size:
            raise ObjectSetError(f"random_urdfs sizes must satisfy 0 < min_size <= max_size, got "
                                 f"{config.min_size}, {config.max_size}")
        self.root = data_root()
        self._numbers = {f"blob_{n:03d}": n for n in numbers[: config.count]}
        self._ids = list(self._numbers)

    def ids(self) -> list[str]:
        return list(self._ids)

    def _check_id(self, id: str) -> None:
        if id not in self._numbers:
            super()._check_id(id)

    def _split(self, id: str) -> str:
        return "test" if self._numbers[id] % self.config.test_every == 1 else "train"

    def _build(self, id: str) -> GraspObject:
        cfg = self.config
        n = self._numbers[id]
        urdf = self.root / f"{n:03d}" / f"{n:03d}.urdf"
        obj_path, scale = read_urdf_mesh(urdf)
        pieces = [p * scale for p in read_pieces(obj_path)]
        # repair: a union that comes out with a few open or non-manifold edges (blob_028 and blob_037 with trimesh
        # 5.2.5: 3 each, none with the trimesh that made the tables' dataset) is capped, its volume unchanged; a
        # union that closed is untouched, so every object that built before is the same
        mesh = prepare_mesh(fuse_pieces(pieces, f"random_urdfs {id} ({obj_path})"), f"random_urdfs {id}", repair=True)
        size = float(np.max(mesh.extents))
        want = cfg.target_size if cfg.target_size > 0 else float(np.clip(size, cfg.min_size, cfg.max_size))
        mesh, _, convex = fit_mesh(mesh, want, cfg.max_faces, cfg.convex_tolerance)
        params = {"number": n, "urdf_scale": scale.tolist(), "urdf_size": size, "scale": want / size}
        return GraspObject(id, mesh, shape="blob", convex=convex, config=cfg, source=str(urdf), params=params)
