"""Voxel remesh: a closed, manifold surface from a triangle mesh with holes, non-manifold edges or internal sheets.

Why: real users' meshes (scans, CAD exports) often have a few open or non-manifold edges, and the
simulator, the SDF sign and the mass properties need a closed manifold. ``trimesh.repair.fill_holes``
closes only triangle and quad holes; this rebuilds the surface instead (in the spirit of Nooruddin &
Turk 2003, "Simplification and repair of polygonal models using volumetric techniques"):

1. Inside/outside at the points of a regular grid, ``resolution`` voxels across the longest side,
   by the generalised winding number (Jacobson et al. 2013) estimated from rays. The winding number
   of a point is the mean over ray directions of the signed count of crossings (+1 entering, -1
   leaving, by the face's orientation); here the six axis directions, counted exactly along every
   grid line by rasterising each triangle onto the lines that pierce it. A closed mesh gets its
   exact winding number; a hole spoils only the rays that pass through it, and the other directions
   outvote them; overlapping shells count 2 (inside); an internal sheet adds +-1 on one side only.
   A point is inside when the estimate is >= 0.5.
2. A signed distance near the surface from the same crossings: with d_a the distance along axis a
   to the nearest crossing on the point's grid line, d = (sum_a d_a^-2)^-1/2, exact for a plane.
3. Marching tetrahedra on that field (Freudenthal's six tetrahedra per cube, which tile space
   conformingly, so the surface is closed and edge-manifold, oriented outward by construction).
4. Components whose volume is below 0.1 % of the whole (isolated misvoted voxels) are dropped.

Deterministic (no randomness; numpy only). Features thinner than about a voxel can vanish or break,
and holes are closed by a roughly flat cap: :func:`enclosed_volume` gives the input's volume so
that the change can be reported. The output has many small triangles; simplify it afterwards.
"""

from __future__ import annotations

import dataclasses
import itertools
import time

import numpy as np
import trimesh
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

PAD = 2
"""Grid points kept outside the mesh's bounding box on every side (the surface never touches the grid's border)."""
OFFSET = (0.3183098862, 0.2718281828, 0.1414213562)
"""Sub-voxel shift of the grid per axis (irrational fractions): axis-aligned faces and edges of "nice"
meshes never lie exactly on a grid line, which would make crossings ambiguous."""
CAP = 1.5
"""Largest distance (voxels) in the field of step 2; farther crossings are ignored."""
MIN_PART = 1e-3
"""Components with |volume| below this fraction of the total are dropped (step 4)."""
_CHUNK = 2_000_000  # (triangle, grid line) pairs per rasterisation batch: bounds the memory


@dataclasses.dataclass
class RemeshInfo:
    """What a voxel remesh did (for the per-file report)."""

    resolution: int
    voxel: float
    """Voxel edge length, in the mesh's units."""
    grid: tuple[int, int, int]
    faces: int
    dropped_parts: int
    seconds: float


class RemeshError(ValueError):
    """The remesh found no solid (e.g. an open sheet, or walls thinner than a voxel)."""


def enclosed_volume(mesh: trimesh.Trimesh) -> float:
    """The volume enclosed by ``mesh``'s triangles, each hole closed by a fan from its boundary's centroid.

    Exact for a closed mesh; for an open one, the volume it would have with flat-ish caps on its holes
    (boundary edges, those of one face, grouped into connected loops). Overlapping shells count twice.
    """
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    used = v[np.unique(f)]
    centre = 0.5 * (used.min(axis=0) + used.max(axis=0))
    v = v - centre
    tri = v[f]
    volume = float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum()) / 6.0
    directed = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    key = np.sort(directed, axis=1)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    boundary = directed[counts[inverse.ravel()] == 1]
    if len(boundary):
        n = len(v)
        graph = coo_matrix((np.ones(len(boundary)), (boundary[:, 0], boundary[:, 1])), shape=(n, n))
        _, label = connected_components(graph, directed=False)
        loop = label[boundary[:, 0]]
        loops, loop = np.unique(loop, return_inverse=True)
        used = np.unique(boundary.ravel())
        sums = np.zeros((len(loops), 3))
        # centroid of each loop's vertices (each vertex once)
        vlabel = np.searchsorted(loops, label[used])
        np.add.at(sums, vlabel, v[used])
        centroid = sums / np.bincount(vlabel, minlength=len(loops))[:, None]
        c, a, b = centroid[loop], v[boundary[:, 0]], v[boundary[:, 1]]
        # the cap triangle (c, b, a) runs against the boundary edge a->b, continuing the surface's orientation
        volume += float(np.einsum("ij,ij->i", c, np.cross(b, a)).sum()) / 6.0
    return volume


def voxel_remesh(mesh: trimesh.Trimesh, resolution: int = 64) -> tuple[trimesh.Trimesh, RemeshInfo]:
    """A closed, consistently oriented manifold mesh of the solid that ``mesh`` bounds (see the module docstring).

    ``resolution``: voxels across the longest side of the bounding box. Raises :class:`RemeshError`
    when no grid point is inside.
    """
    start = time.perf_counter()
    resolution = int(resolution)
    if resolution < 4:
        raise ValueError(f"voxel_remesh: resolution must be at least 4 voxels, got {resolution}")
    verts = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    if enclosed_volume(mesh) < 0:  # wound inward as a whole: count crossings the other way
        faces = faces[:, ::-1]
    used = verts[np.unique(faces)]
    lo, hi = used.min(axis=0), used.max(axis=0)
    h = float(np.max(hi - lo)) / resolution
    if not h > 0:
        raise RemeshError("the mesh has no extent")
    offset = np.asarray(OFFSET)
    origin = lo - (PAD + offset) * h
    shape = tuple(int(np.ceil((hi[a] - lo[a]) / h + offset[a])) + 2 * PAD + 1 for a in range(3))
    tris = (verts[faces] - origin) / h  # grid units: grid point i sits at coordinate i

    winding = np.zeros(shape, dtype=np.float64)
    inv_d2 = np.zeros(shape, dtype=np.float64)
    for axis in range(3):
        w, d = _axis_counts(tris, shape, axis)
        winding += w
        near = d <= CAP
        inv_d2[near] += 1.0 / np.maximum(d[near], 1e-3) ** 2
    inside = winding / 6 >= 0.5  # the mean over the six directions
    for a in range(3):  # the grid's border is outside, so the surface is closed whatever the votes
        inside[(slice(None),) * a + (0,)] = inside[(slice(None),) * a + (-1,)] = False
    if not inside.any():
        raise RemeshError(f"no point of the {'x'.join(map(str, shape))} grid is inside (an open sheet, "
                          "or walls thinner than a voxel)")
    dist = np.full(shape, CAP)
    has = inv_d2 > 0
    dist[has] = np.clip(1.0 / np.sqrt(inv_d2[has]), 1e-3, CAP)
    field = np.where(inside, -dist, dist)

    out_v, out_f = _marching_tetrahedra(field)
    out_v = out_v * h + origin
    out_v, out_f, dropped = _drop_small_parts(out_v, out_f)
    result = trimesh.Trimesh(out_v, out_f, process=False)
    info = RemeshInfo(resolution=resolution, voxel=h, grid=shape, faces=len(out_f), dropped_parts=dropped,
                      seconds=time.perf_counter() - start)
    return result, info


def _axis_counts(tris: np.ndarray, shape: tuple[int, int, int], axis: int) -> tuple[np.ndarray, np.ndarray]:
    """Along the grid lines parallel to ``axis``: the signed crossing counts from both ends, summed, and
    the distance to the nearest crossing, at every grid point; both of ``shape``."""
    b, c = (axis + 1) % 3, (axis + 2) % 3
    n_a, n_b, n_c = shape[axis], shape[b], shape[c]
    line_parts, t_parts, s_parts = [], [], []
    pb, pc, pa = tris[:, :, b], tris[:, :, c], tris[:, :, axis]
    # twice the signed area in the (b, c) plane = the axis component of the (unnormalised) face normal
    area2 = (pb[:, 1] - pb[:, 0]) * (pc[:, 2] - pc[:, 0]) - (pc[:, 1] - pc[:, 0]) * (pb[:, 2] - pb[:, 0])
    jmin, jmax = np.ceil(pb.min(axis=1)).astype(np.int64), np.floor(pb.max(axis=1)).astype(np.int64)
    kmin, kmax = np.ceil(pc.min(axis=1)).astype(np.int64), np.floor(pc.max(axis=1)).astype(np.int64)
    nj, nk = np.maximum(jmax - jmin + 1, 0), np.maximum(kmax - kmin + 1, 0)
    count = np.where(area2 != 0, nj * nk, 0)
    todo = np.nonzero(count)[0]
    batch = (np.cumsum(count[todo]) - 1) // _CHUNK
    for sel in np.split(todo, np.nonzero(np.diff(batch))[0] + 1):
        if not len(sel):
            continue
        cnt = count[sel]
        tri = np.repeat(sel, cnt)
        first = np.repeat(np.cumsum(cnt) - cnt, cnt)
        r = np.arange(len(tri)) - first
        j = jmin[tri] + r // nk[tri]
        k = kmin[tri] + r % nk[tri]
        sign = np.sign(area2[tri])
        x, y, z = pb[tri], pc[tri], pa[tri]
        e = np.empty((len(tri), 3))
        ok = np.ones(len(tri), dtype=bool)
        for i in range(3):  # edge i runs from vertex i+1 to i+2; its edge function weighs vertex i
            u, v = (i + 1) % 3, (i + 2) % 3
            e[:, i] = sign * ((x[:, u] - j) * (y[:, v] - k) - (y[:, u] - k) * (x[:, v] - j))
            # a point exactly on an edge belongs to one of its two faces (an antisymmetric tie rule)
            db, dc = sign * (x[:, v] - x[:, u]), sign * (y[:, v] - y[:, u])
            tie = (dc > 0) | ((dc == 0) & (db > 0))
            ok &= (e[:, i] > 0) | ((e[:, i] == 0) & tie)
        e, z = e[ok], z[ok]
        t = np.einsum("ij,ij->i", e, z) / e.sum(axis=1)
        line_parts.append(j[ok] * n_c + k[ok])
        t_parts.append(t)
        s_parts.append(sign[ok].astype(np.int64))
    n_lines = n_b * n_c
    line = np.concatenate(line_parts) if line_parts else np.zeros(0, np.int64)
    t = np.concatenate(t_parts) if t_parts else np.zeros(0)
    s = np.concatenate(s_parts) if s_parts else np.zeros(0, np.int64)
    key = line * float(n_a) + t  # t in (0, n_a - 1): lines stay apart
    order = np.argsort(key, kind="stable")
    key, t, s = key[order], t[order], s[order]
    csum = np.concatenate([[0], np.cumsum(-s)])  # moving along +axis, a face with normal_axis < 0 is entered
    base = np.arange(n_lines, dtype=np.float64) * n_a
    start = np.searchsorted(key, base)
    end = np.searchsorted(key, base + n_a)
    total = csum[end] - csum[start]
    pos = np.arange(n_a, dtype=np.float64)
    query = (base[:, None] + pos[None, :]).ravel()
    idx = np.searchsorted(key, query).reshape(n_lines, n_a)
    below = csum[idx] - csum[start][:, None]
    counts = 2 * below - total[:, None]  # from -inf: below; from +inf: below - total
    dist = np.full((n_lines, n_a), np.inf)
    if len(t):
        prev_ok = idx > start[:, None]
        next_ok = idx < end[:, None]
        prev = np.where(prev_ok, pos[None, :] - t[np.maximum(idx - 1, 0)], np.inf)
        nxt = np.where(next_ok, t[np.minimum(idx, len(t) - 1)] - pos[None, :], np.inf)
        dist = np.minimum(prev, nxt)
    perm = np.argsort([b, c, axis])
    return (counts.reshape(n_b, n_c, n_a).transpose(perm).astype(np.float64),
            dist.reshape(n_b, n_c, n_a).transpose(perm))


# Freudenthal's six tetrahedra of the unit cube: the paths 000 -> e_p0 -> e_p0 + e_p1 -> 111 over the
# permutations p of the axes; as corner bits (x, y, z).
def _freudenthal() -> np.ndarray:
    tets = []
    for p in itertools.permutations(range(3)):
        corner = [0, 0, 0]
        path = [tuple(corner)]
        for a in p:
            corner[a] = 1
            path.append(tuple(corner))
        tets.append(path)
    return np.asarray(tets, dtype=np.int64)  # (6, 4, 3)


_TETS = _freudenthal()


def _case_table() -> dict[int, list[tuple[tuple[int, int], ...]]]:
    """Per inside-mask of a tetrahedron's 4 vertices: triangles as 3 (inside vertex, outside vertex) edges."""
    table = {}
    for case in range(1, 15):
        ins = [i for i in range(4) if case >> i & 1]
        out = [i for i in range(4) if not case >> i & 1]
        if len(ins) == 1:
            tris = [tuple((ins[0], o) for o in out)]
        elif len(ins) == 3:
            tris = [tuple((i, out[0]) for i in ins)]
        else:
            (u1, u2), (v1, v2) = ins, out
            tris = [((u1, v1), (u1, v2), (u2, v2)), ((u1, v1), (u2, v2), (u2, v1))]
        table[case] = tris
    return table


_CASES = _case_table()


def _marching_tetrahedra(field: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The zero level set of the piecewise-linear interpolant of ``field`` (negative inside) on the
    Freudenthal tetrahedra of its grid: vertices in grid units, faces oriented outward."""
    nx, ny, nz = field.shape
    inside = field < 0
    strides = np.array([ny * nz, nz, 1], dtype=np.int64)
    # cubes with corners on both sides
    cube_in = np.zeros((nx - 1, ny - 1, nz - 1), dtype=np.int8)
    for bits in itertools.product((0, 1), repeat=3):
        cube_in += inside[bits[0]:nx - 1 + bits[0], bits[1]:ny - 1 + bits[1], bits[2]:nz - 1 + bits[2]]
    cx, cy, cz = np.nonzero((cube_in > 0) & (cube_in < 8))
    cube = cx * strides[0] + cy * strides[1] + cz * strides[2]
    corner = _TETS @ strides  # (6, 4) flat offsets
    tet = (cube[:, None, None] + corner[None]).reshape(-1, 4)
    flat = field.ravel()
    val = flat[tet]
    case = ((val < 0) * (1 << np.arange(4))).sum(axis=1)
    edges_a, edges_b = [], []
    for cs, tris in _CASES.items():
        sel = tet[case == cs]
        if not len(sel):
            continue
        for tri in tris:
            edges_a.append(np.stack([sel[:, i] for i, _ in tri], axis=1))  # inside ends
            edges_b.append(np.stack([sel[:, o] for _, o in tri], axis=1))  # outside ends
    ea, eb = np.concatenate(edges_a), np.concatenate(edges_b)  # (T, 3) grid point per triangle corner
    n = flat.size
    key = np.minimum(ea, eb) * n + np.maximum(ea, eb)
    uniq, first, inverse = np.unique(key.ravel(), return_index=True, return_inverse=True)
    ia, ib = ea.ravel()[first], eb.ravel()[first]
    fa, fb = flat[ia], flat[ib]
    w = fa / (fa - fb)
    pa = np.stack(np.unravel_index(ia, field.shape), axis=1).astype(np.float64)
    pb = np.stack(np.unravel_index(ib, field.shape), axis=1).astype(np.float64)
    verts = pa + w[:, None] * (pb - pa)
    faces = inverse.reshape(-1, 3)
    # orient outward: the normal must point from the inside ends toward the outside ends
    tri = verts[faces]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    gi = np.stack(np.unravel_index(ea, field.shape), axis=-1).mean(axis=1)
    go = np.stack(np.unravel_index(eb, field.shape), axis=-1).mean(axis=1)
    flip = np.einsum("ij,ij->i", normal, go - gi) < 0
    faces[flip] = faces[flip][:, ::-1]
    return verts, faces


def _drop_small_parts(verts: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Remove connected components whose |volume| is below MIN_PART of the total; renumber vertices."""
    n = len(verts)
    graph = coo_matrix((np.ones(2 * len(faces)), (np.r_[faces[:, 0], faces[:, 1]], np.r_[faces[:, 1], faces[:, 2]])),
                       shape=(n, n))
    n_parts, label = connected_components(graph, directed=False)
    if n_parts == 1:
        return verts, faces, 0
    tri = verts[faces] - verts.mean(axis=0)
    vol = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])) / 6.0
    part = label[faces[:, 0]]
    part_vol = np.bincount(part, weights=vol, minlength=n_parts)
    keep_part = np.abs(part_vol) >= MIN_PART * max(part_vol.sum(), 1e-300)
    keep = keep_part[part]
    faces = faces[keep]
    used = np.unique(faces)
    remap = np.full(n, -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return verts[used], remap[faces], int(n_parts - keep_part.sum())
