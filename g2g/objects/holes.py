"""Exact repair of open meshes: consistent winding, every hole capped, shells merged into one solid.

Why: real meshes (the teapot: open spout, a lid that is a separate shell, a seam) are often open but
otherwise clean, and walls a few millimetres thick are lost by a voxel remesh at 1.6 mm voxels (the
teapot lost 72 % of its volume). Capping each hole keeps every original triangle, so thin walls
survive; the voxel remesh (:mod:`g2g.objects.remesh`) is left for meshes this cannot close
(a piece that is not orientable, or whose caps leave open edges).

1. The mesh is split at edges of three or more faces (parts touching along an edge, a fin) into
   pieces joined by two-face edges; each piece is capped on its own.
2. Winding made consistent within each piece (a breadth-first walk over the faces, flipping a face
   whose shared edge runs the same way as its neighbour's).
3. Each hole (a loop of boundary edges, those of one face; a walk through a vertex where holes touch
   is cut into simple loops) capped by a fan from the loop's centroid: the same caps
   :func:`~g2g.objects.remesh.enclosed_volume` uses for a hole.
4. The closed shells are oriented by nesting: a shell inside an odd number of others is a cavity
   (wound inward), every other shell outward; flat shells (a capped sheet, no volume) are dropped.
5. Overlapping shells (a lid sitting in its opening, a spout poking into the body) are merged into
   one solid by manifold3d: the union of the outward shells minus the cavities. Its volume is the
   "hole-filled original" volume the report compares the prepared mesh against.
"""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import breadth_first_order, connected_components

from g2g.objects.remesh import enclosed_volume

FLAT = 1e-6
"""A capped shell whose |volume| is below this fraction of the largest one is flat (a sheet): dropped."""


def orient_consistently(faces: np.ndarray) -> np.ndarray:
    """``faces`` with some rows reversed so that every edge shared by exactly two faces runs opposite ways
    in them (per connected component; which of the two windings a component gets is left as found)."""
    faces = np.asarray(faces, dtype=np.int64)
    n = len(faces)
    directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    owner = np.tile(np.arange(n), 3)
    key = np.sort(directed, axis=1)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    manifold = counts[inverse] == 2
    order = np.argsort(inverse[manifold], kind="stable")
    idx = np.nonzero(manifold)[0][order].reshape(-1, 2)  # the two half-edges of each manifold edge
    a, b = owner[idx[:, 0]], owner[idx[:, 1]]
    same = directed[idx[:, 0], 0] == directed[idx[:, 1], 0]  # same direction: one of the two must flip
    graph = coo_matrix((np.ones(2 * len(a)), (np.r_[a, b], np.r_[b, a])), shape=(n, n)).tocsr()
    must_flip = dict(zip(zip(np.minimum(a, b).tolist(), np.maximum(a, b).tolist()), same.tolist()))
    flip = np.zeros(n, dtype=bool)
    seen = np.zeros(n, dtype=bool)
    for start in range(n):
        if seen[start]:
            continue
        visit, pred = breadth_first_order(graph, start, directed=False, return_predecessors=True)
        seen[visit] = True
        parent = pred.tolist()
        for f in visit[1:].tolist():
            p = parent[f]
            flip[f] = flip[p] ^ must_flip[(min(p, f), max(p, f))]
    out = faces.copy()
    out[flip] = out[flip][:, ::-1]
    return out


def boundary_loops(faces: np.ndarray) -> list[np.ndarray] | None:
    """The holes of a consistently wound mesh: loops of vertex indices along its boundary edges (those of
    one face), in the edges' direction, each visiting a vertex once (where holes touch at a vertex, a
    pinch, the walk is cut into simple loops). None where edges are non-manifold (three or more faces) or the boundary
    does not close into loops (inconsistent winding), which a cap cannot close."""
    directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    key = np.sort(directed, axis=1)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    if np.any(counts > 2):
        return None
    boundary = directed[counts[inverse.ravel()] == 1]
    out_edges: dict[int, list[int]] = {}
    for a, b in boundary.tolist():
        out_edges.setdefault(a, []).append(b)
    loops = []
    for start in list(out_edges):
        while out_edges.get(start):
            loop, at, v = [start], {start: 0}, out_edges[start].pop()
            while v != start:
                if v in at:  # back at a pinch of this loop: the part since its last visit is a loop of its own
                    cut = at[v]
                    loops.append(np.asarray(loop[cut:], dtype=np.int64))
                    for u in loop[cut + 1:]:
                        del at[u]
                    del loop[cut + 1:]
                else:
                    at[v] = len(loop)
                    loop.append(v)
                nxt = out_edges.get(v)
                if not nxt:  # an open chain: the winding is not consistent along the boundary
                    return None
                v = nxt.pop()
            loops.append(np.asarray(loop, dtype=np.int64))
    return loops


def _signed_volume(v: np.ndarray, f: np.ndarray) -> float:
    tri = v[f] - v[f].reshape(-1, 3).mean(axis=0)
    return float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum()) / 6.0


def close_holes(mesh: trimesh.Trimesh) -> tuple[trimesh.Trimesh, int, int] | None:
    """(the closed solid, holes capped, shells merged), or None where a cap cannot close the mesh (see the module docstring).

    Edges of three or more faces (parts that touch along an edge, e.g. the convex parts of a collision
    mesh) split the mesh there: each piece joined by two-face edges is capped on its own."""
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    pieces = _manifold_pieces(f)
    shells: list[trimesh.Trimesh] = []
    holes = 0
    for piece in pieces:
        capped = _cap(v, f[piece])
        if capped is None:
            return None
        shells.extend(capped[0])
        holes += capped[1]
    vols = [_signed_volume(np.asarray(s.vertices), np.asarray(s.faces)) for s in shells]
    biggest = max(abs(x) for x in vols) if vols else 0.0
    if not biggest > 0:
        return None
    outward = []
    for s, x in zip(shells, vols):
        if abs(x) >= FLAT * biggest:
            if x < 0:
                s.invert()
            outward.append(s)
    depth = _nesting_depth(outward)
    solids = [s for s, d in zip(outward, depth) if d % 2 == 0]
    cavities = [s for s, d in zip(outward, depth) if d % 2 == 1]
    solid = _boolean(solids, cavities)
    if solid is None or not solid.is_watertight or not solid.volume > 0:
        return None
    return solid, holes, len(outward)


def _manifold_pieces(faces: np.ndarray) -> list[np.ndarray]:
    """Face indices of each piece joined through edges of exactly two faces (one piece where every edge is so)."""
    directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    key = np.sort(directed, axis=1)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    if not np.any(counts > 2):
        return [np.arange(len(faces))]
    inverse = inverse.ravel()
    owner = np.tile(np.arange(len(faces)), 3)
    manifold = counts[inverse] == 2
    order = np.argsort(inverse[manifold], kind="stable")
    pair = owner[np.nonzero(manifold)[0][order].reshape(-1, 2)]
    n = len(faces)
    graph = coo_matrix((np.ones(len(pair)), (pair[:, 0], pair[:, 1])), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    return [np.nonzero(label == c)[0] for c in np.unique(label)]


def _cap(v: np.ndarray, f: np.ndarray) -> tuple[list[trimesh.Trimesh], int] | None:
    """The closed shells of one piece, each hole capped by a fan (None if the caps do not close it)."""
    used, f = np.unique(f, return_inverse=True)
    v, f = v[used], f.reshape(-1, 3)
    f = orient_consistently(f)
    loops = boundary_loops(f)
    if loops is None:
        return None
    caps, centres = [], []
    for i, loop in enumerate(loops):
        c = len(v) + i
        centres.append(v[loop].mean(axis=0))
        a, b = loop, np.roll(loop, -1)  # boundary edge a -> b; the cap triangle (c, b, a) runs against it
        caps.append(np.stack([np.full(len(loop), c), b, a], axis=1))
    if caps:
        v = np.vstack([v, np.asarray(centres)])
        f = np.vstack([f, *caps])
    closed = trimesh.Trimesh(v, f, process=False)
    if not closed.is_watertight:
        return None
    return list(closed.split(only_watertight=False)), len(loops)


def _nesting_depth(shells: list[trimesh.Trimesh]) -> list[int]:
    """For each closed, outward shell: how many of the other (larger) shells hold most of its vertices
    (tested only where the larger shell's bounding box holds the smaller one's)."""
    if len(shells) < 2:
        return [0] * len(shells)
    vols = np.array([float(s.volume) for s in shells])
    lo = np.array([s.bounds[0] for s in shells])
    hi = np.array([s.bounds[1] for s in shells])
    depth = []
    for j, sj in enumerate(shells):
        probe = np.asarray(sj.vertices)
        probe = probe[:: max(1, len(probe) // 64)]
        around = (vols > vols[j]) & np.all(lo <= lo[j], axis=1) & np.all(hi >= hi[j], axis=1)
        depth.append(sum(int(np.mean(shells[i].contains(probe)) > 0.5) for i in np.nonzero(around)[0]))
    return depth


def _boolean(solids: list[trimesh.Trimesh], cavities: list[trimesh.Trimesh]) -> trimesh.Trimesh | None:
    """union(solids) - union(cavities) with manifold3d (one shell: itself); None if manifold3d refuses."""
    if len(solids) == 1 and not cavities:
        return solids[0]
    try:
        out = trimesh.boolean.union(solids, engine="manifold") if len(solids) > 1 else solids[0]
        if cavities:
            out = trimesh.boolean.difference([out, *cavities], engine="manifold")
    except Exception:  # noqa: BLE001 - not closable this way: the caller falls back to the voxel remesh
        return None
    return out if isinstance(out, trimesh.Trimesh) and len(out.faces) else None


def orient_components(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """``mesh`` wound consistently, each edge-connected component outward (its volume with fan caps
    positive): what the voxel remesh's winding number needs of a mesh caps cannot close."""
    f = orient_consistently(np.asarray(mesh.faces))
    out = trimesh.Trimesh(np.asarray(mesh.vertices), f, process=False)
    label = trimesh.graph.connected_component_labels(out.face_adjacency, node_count=len(f))
    for c in np.unique(label):
        sel = label == c
        if enclosed_volume(trimesh.Trimesh(out.vertices, f[sel], process=False)) < 0:
            f[sel] = f[sel][:, ::-1]
    return trimesh.Trimesh(np.asarray(mesh.vertices), f, process=False)
