"""Signed distance functions in torch: exact analytic SDFs for primitives, and a mesh SDF.

Convention (docs/CONTRACTS.md): the SDF is NEGATIVE inside and POSITIVE outside, in metres, in the
object frame. Every SDF takes points of shape (..., 3) on any device/dtype and returns (...) on that
device/dtype, differentiable w.r.t. the points; ``sdf_and_normal`` also returns the outward unit
normal of the closest surface point (= the SDF gradient), shape (..., 3), not differentiable.

Mesh SDF (:class:`MeshSDF`), used for every non-primitive shape:
  1. candidate faces: the faces of the ``k`` nearest points of a dense, fixed surface sample
     (all face centroids + ``num_samples`` area-weighted points), plus each such face's three
     edge-neighbours. Nearest neighbours by a scipy cKDTree on CPU (20k samples, k=4); on CUDA by
     chunked brute force (cdist + topk) over the centroids + the first ``gpu_samples`` (4096)
     samples with k=8;
  2. exact point-to-triangle closest points to those candidates (Ericson, vectorised); the
     nearest one gives |sdf|;
  3. the sign from the angle-weighted pseudo-normal of the closest feature (face, edge or vertex;
     Baerentzen & Aanaes 2005), which is exact for a closed, consistently wound mesh.
  Accuracy: exact (to float rounding) whenever the true closest face is among the candidates,
  the typical case (measured p99 error < 1e-8 m far from the surface, < 3e-6 m within 1 cm of
  it); otherwise |sdf| is over-estimated, by at most the covering radius of the sample (about
  1-2 mm; measured worst cases 1e-5..8e-4 m), and the sign can only be wrong that close to a thin
  feature. CPU and CUDA results may differ by that much at rare points. The value is made
  differentiable by a first-order surrogate (sdf + (p - p.detach()) . n): its gradient is the
  normal, the Hessian is zero.

Analytic SDFs (sphere, box, cylinder, capsule, torus) are exact for the ideal shape; the triangle
mesh of the object is a tessellation of it, so they differ from the mesh SDF by the tessellation
error (measured below 0.3 mm at the default resolutions).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

_EPS = 1e-12


def _norm(x: torch.Tensor, dim: int = -1) -> torch.Tensor:
    """Euclidean norm with a finite gradient at zero."""
    return torch.sqrt((x * x).sum(dim).clamp_min(1e-24))


class SDF:
    """Base: ``__call__(points) -> sdf``; ``sdf_and_normal(points) -> (sdf, normal)``."""

    kind: str = "base"
    exact: bool = False

    def __call__(self, points: torch.Tensor) -> torch.Tensor:
        return self.sdf(points)

    def sdf(self, points: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def sdf_and_normal(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        raise NotImplementedError


# ----------------------------------------------------------------------------- analytic


class AnalyticSDF(SDF):
    """An exact SDF given by a formula in the shape's local frame (``points - center``)."""

    kind = "analytic"
    exact = True
    shape = "analytic"

    def __init__(self, center: Any = (0.0, 0.0, 0.0)):
        self.center = np.asarray(center, dtype=np.float64).reshape(3)

    def _local(self, points: torch.Tensor) -> torch.Tensor:
        if not bool(np.any(self.center)):
            return points
        return points - torch.as_tensor(self.center, dtype=points.dtype, device=points.device)

    def _f(self, p: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def sdf(self, points: torch.Tensor) -> torch.Tensor:
        _check_points(points)
        return self._f(self._local(points))

    def sdf_and_normal(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        _check_points(points)
        with torch.inference_mode(False), torch.enable_grad():
            x = points.detach().clone().requires_grad_(True)
            s = self._f(self._local(x))
            (g,) = torch.autograd.grad(s.sum(), x)
        normal = g / _norm(g).clamp_min(_EPS)[..., None]
        value = self.sdf(points) if points.requires_grad else s.detach()
        return value, normal.detach()

    def params(self) -> dict[str, Any]:
        out = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in vars(self).items()}
        out["shape"] = self.shape
        return out

    def scaled(self, factor: float) -> "AnalyticSDF":
        """The same shape scaled about the object origin by ``factor``."""
        new = object.__new__(type(self))
        for k, v in vars(self).items():
            new.__dict__[k] = v * factor
        return new

    def shifted(self, offset: Any) -> "AnalyticSDF":
        """The same shape translated by ``offset``."""
        new = object.__new__(type(self))
        new.__dict__.update(vars(self))
        new.center = self.center + np.asarray(offset, dtype=np.float64).reshape(3)
        return new


class SphereSDF(AnalyticSDF):
    shape = "sphere"

    def __init__(self, radius: float, center: Any = (0.0, 0.0, 0.0)):
        super().__init__(center)
        self.radius = float(radius)

    def _f(self, p: torch.Tensor) -> torch.Tensor:
        return _norm(p) - self.radius


class BoxSDF(AnalyticSDF):
    shape = "box"

    def __init__(self, half_extents: Any, center: Any = (0.0, 0.0, 0.0)):
        super().__init__(center)
        self.half_extents = np.asarray(half_extents, dtype=np.float64).reshape(3)

    def _f(self, p: torch.Tensor) -> torch.Tensor:
        b = torch.as_tensor(self.half_extents, dtype=p.dtype, device=p.device)
        q = p.abs() - b
        outside = _norm(q.clamp_min(0.0)) * (q.max(-1).values > 0)
        inside = q.max(-1).values.clamp_max(0.0)
        return outside + inside


class CylinderSDF(AnalyticSDF):
    """Solid cylinder along z, radius ``radius``, from z = -half_height to +half_height."""

    shape = "cylinder"

    def __init__(self, radius: float, half_height: float, center: Any = (0.0, 0.0, 0.0)):
        super().__init__(center)
        self.radius = float(radius)
        self.half_height = float(half_height)

    def _f(self, p: torch.Tensor) -> torch.Tensor:
        dr = _norm(p[..., :2]) - self.radius
        dz = p[..., 2].abs() - self.half_height
        d = torch.stack([dr, dz], -1)
        outside = _norm(d.clamp_min(0.0)) * (d.max(-1).values > 0)
        return outside + d.max(-1).values.clamp_max(0.0)


class CapsuleSDF(AnalyticSDF):
    """Capsule along z: segment from z = -half_length to +half_length, radius ``radius``."""

    shape = "capsule"

    def __init__(self, radius: float, half_length: float, center: Any = (0.0, 0.0, 0.0)):
        super().__init__(center)
        self.radius = float(radius)
        self.half_length = float(half_length)

    def _f(self, p: torch.Tensor) -> torch.Tensor:
        z = p[..., 2].clamp(-self.half_length, self.half_length)
        q = torch.stack([p[..., 0], p[..., 1], p[..., 2] - z], -1)
        return _norm(q) - self.radius


class TorusSDF(AnalyticSDF):
    """Torus in the xy plane: tube of radius ``minor`` around a circle of radius ``major``."""

    shape = "torus"

    def __init__(self, major: float, minor: float, center: Any = (0.0, 0.0, 0.0)):
        super().__init__(center)
        self.major = float(major)
        self.minor = float(minor)

    def _f(self, p: torch.Tensor) -> torch.Tensor:
        q = torch.stack([_norm(p[..., :2]) - self.major, p[..., 2]], -1)
        return _norm(q) - self.minor


def _check_points(points: torch.Tensor) -> None:
    if not isinstance(points, torch.Tensor):
        raise TypeError(f"SDF points must be a torch.Tensor of shape (..., 3), got {type(points).__name__}")
    if points.shape[-1:] != (3,):
        raise ValueError(f"SDF points must have shape (..., 3), got {tuple(points.shape)}")


# ----------------------------------------------------------------------------- mesh


def closest_point_on_triangles(
    p: torch.Tensor, a: torch.Tensor, b: torch.Tensor, c: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Closest points on triangles (a, b, c) to points p (all (..., 3), broadcast).

    Returns (closest (..., 3), region (...) long): 0 face interior, 1/2/3 vertex a/b/c,
    4/5/6 edge ab/bc/ca. Ericson, Real-Time Collision Detection, 5.1.5.
    """
    ab, ac, ap = b - a, c - a, p - a
    d1 = (ab * ap).sum(-1)
    d2 = (ac * ap).sum(-1)
    bp = p - b
    d3 = (ab * bp).sum(-1)
    d4 = (ac * bp).sum(-1)
    cp = p - c
    d5 = (ab * cp).sum(-1)
    d6 = (ac * cp).sum(-1)
    vc = d1 * d4 - d3 * d2
    vb = d5 * d2 - d1 * d6
    va = d3 * d6 - d5 * d4

    def safe(x: torch.Tensor) -> torch.Tensor:
        return torch.where(x.abs() > 1e-30, x, torch.full_like(x, 1e-30))

    denom = safe(va + vb + vc)
    v = vb / denom
    w = vc / denom
    out = a + ab * v[..., None] + ac * w[..., None]
    region = torch.zeros(out.shape[:-1], dtype=torch.long, device=p.device)
    # Lower-priority regions first; each later assignment overrides (Ericson's test order reversed).
    e43, e56 = d4 - d3, d5 - d6
    m = (va <= 0) & (e43 >= 0) & (e56 >= 0)
    t = e43 / safe(e43 + e56)
    out = torch.where(m[..., None], b + (c - b) * t[..., None], out)
    region = torch.where(m, 5, region)
    m = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
    t = d2 / safe(d2 - d6)
    out = torch.where(m[..., None], a + ac * t[..., None], out)
    region = torch.where(m, 6, region)
    m = (d6 >= 0) & (d5 <= d6)
    out = torch.where(m[..., None], c.expand_as(out), out)
    region = torch.where(m, 3, region)
    m = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
    t = d1 / safe(d1 - d3)
    out = torch.where(m[..., None], a + ab * t[..., None], out)
    region = torch.where(m, 4, region)
    m = (d3 >= 0) & (d4 <= d3)
    out = torch.where(m[..., None], b.expand_as(out), out)
    region = torch.where(m, 2, region)
    m = (d1 <= 0) & (d2 <= 0)
    out = torch.where(m[..., None], a.expand_as(out), out)
    region = torch.where(m, 1, region)
    return out, region


class MeshSDF(SDF):
    """Signed distance to a closed triangle mesh (see the module docstring for the method and accuracy)."""

    kind = "mesh"
    exact = False

    def __init__(
        self,
        mesh: Any,
        num_samples: int = 20000,
        k: int = 4,
        knn_eps: float = 0.0,
        adjacent: bool = True,
        seed: int = 0,
        chunk: int = 32768,
        gpu_samples: int = 4096,
        gpu_k: int = 8,
    ):
        vertices = np.asarray(mesh.vertices, dtype=np.float64)
        faces = np.asarray(mesh.faces, dtype=np.int64)
        if len(faces) == 0:
            raise ValueError("MeshSDF needs a mesh with faces")
        tris = vertices[faces]  # (F, 3, 3)
        cross = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
        area2 = np.linalg.norm(cross, axis=1)
        fn = cross / np.maximum(area2, 1e-30)[:, None]
        # Edge pseudo-normals: sum of the normals of the faces sharing the edge.
        edges = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
        _, inverse = np.unique(edges, axis=0, return_inverse=True)
        inverse = inverse.reshape(-1)
        edge_n = np.zeros((inverse.max() + 1, 3))
        np.add.at(edge_n, inverse, np.repeat(fn, 3, axis=0))
        face_edge_n = edge_n[inverse].reshape(-1, 3, 3)  # (F, 3 edges ab/bc/ca, 3)
        # Vertex pseudo-normals: angle-weighted face normals.
        angles = _face_angles(tris)
        vert_n = np.zeros_like(vertices)
        for j in range(3):
            np.add.at(vert_n, faces[:, j], fn * angles[:, j : j + 1])
        face_vert_n = vert_n[faces]  # (F, 3 corners, 3)
        # Region -> pseudo-normal table per face: [face, va, vb, vc, eab, ebc, eca].
        pseudo = np.concatenate([fn[:, None], face_vert_n, face_edge_n], axis=1)
        pseudo /= np.maximum(np.linalg.norm(pseudo, axis=-1, keepdims=True), 1e-30)

        rng = np.random.default_rng(seed)
        prob = area2 / area2.sum()
        face_idx = rng.choice(len(faces), size=int(num_samples), p=prob)
        r1, r2 = rng.random(num_samples), rng.random(num_samples)
        s1 = np.sqrt(r1)
        bary = np.stack([1 - s1, s1 * (1 - r2), s1 * r2], axis=1)
        pts = np.einsum("nj,njk->nk", bary, tris[face_idx])
        samples = np.concatenate([tris.mean(axis=1), pts])
        sample_face = np.concatenate([np.arange(len(faces)), face_idx])

        # Edge-adjacent faces (F, 3): a candidate face brings its neighbours along (closed meshes only).
        neighbours = np.repeat(np.arange(len(faces))[:, None], 3, axis=1)
        if np.all(np.bincount(inverse) == 2):
            order = np.argsort(inverse, kind="stable").reshape(-1, 2)  # the two half-edges of each edge
            face_of, slot = order // 3, order % 3
            neighbours[face_of[:, 0], slot[:, 0]] = face_of[:, 1]
            neighbours[face_of[:, 1], slot[:, 1]] = face_of[:, 0]
        self._neighbours = np.concatenate([np.arange(len(faces))[:, None], neighbours], axis=1)  # (F, 4)
        self.num_faces = len(faces)
        self.k = int(min(k, len(samples)))
        self.knn_eps = float(knn_eps)
        # Off the CPU the candidate search is brute force: a smaller sample (the face centroids and
        # the first gpu_samples random points) and more neighbours keep it fast and about as exact.
        self.gpu_num = int(min(len(samples), len(faces) + gpu_samples))
        self.gpu_k = int(min(gpu_k, self.gpu_num))
        self.adjacent = bool(adjacent)
        self.chunk = int(chunk)
        self._tris = tris
        self._pseudo = pseudo
        self._samples = samples
        self._sample_face = sample_face
        self._tree_: Any = None
        self._torch: dict[tuple[str, torch.dtype], tuple[torch.Tensor, ...]] = {}

    @property
    def _tree(self) -> Any:
        if self._tree_ is None:
            from scipy.spatial import cKDTree

            self._tree_ = cKDTree(self._samples)
        return self._tree_

    def _tensors(self, device: torch.device, dtype: torch.dtype) -> tuple[torch.Tensor, ...]:
        key = (str(device), dtype)
        if key not in self._torch:
            self._torch[key] = (
                torch.as_tensor(self._tris, dtype=dtype, device=device),
                torch.as_tensor(self._pseudo, dtype=dtype, device=device),
                torch.as_tensor(self._samples, dtype=dtype, device=device),
                torch.as_tensor(self._neighbours[self._sample_face] if self.adjacent else self._sample_face[:, None],
                                dtype=torch.long, device=device),
            )
        return self._torch[key]

    def _candidates(self, p: torch.Tensor, samples: torch.Tensor, sample_face: torch.Tensor) -> torch.Tensor:
        """(N, k) candidate face indices for flat points p (N, 3)."""
        if p.device.type == "cpu":
            _, idx = self._tree.query(p.double().numpy(), k=self.k, eps=self.knn_eps, workers=-1)
            idx = torch.from_numpy(np.asarray(idx, dtype=np.int64).reshape(len(p), self.k))
        else:
            idx = torch.cdist(p, samples[: self.gpu_num]).topk(self.gpu_k, dim=1, largest=False, sorted=False).indices
        return sample_face[idx].reshape(idx.shape[0], -1)

    @torch.no_grad()
    def query(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(sdf (...), outward normal (..., 3), closest surface point (..., 3)), no gradient."""
        _check_points(points)
        dtype = points.dtype if points.dtype.is_floating_point else torch.float32
        tris, pseudo, samples, sample_face = self._tensors(points.device, dtype)
        flat = points.detach().reshape(-1, 3).to(dtype)
        n = flat.shape[0]
        sdf = torch.empty(n, dtype=dtype, device=flat.device)
        normal = torch.empty(n, 3, dtype=dtype, device=flat.device)
        closest = torch.empty(n, 3, dtype=dtype, device=flat.device)
        step = self.chunk if flat.device.type == "cpu" else min(self.chunk, 16384)
        for s in range(0, n, step):
            p = flat[s : s + step]
            cand = self._candidates(p, samples, sample_face)  # (m, k)
            t = tris[cand]  # (m, k, 3, 3)
            q = p[:, None, :]
            cp, region = closest_point_on_triangles(q, t[..., 0, :], t[..., 1, :], t[..., 2, :])
            d2 = ((q - cp) ** 2).sum(-1)
            best = d2.argmin(dim=1)
            rows = torch.arange(p.shape[0], device=p.device)
            c = cp[rows, best]
            f = cand[rows, best]
            pn = pseudo[f, region[rows, best]]  # (m, 3)
            diff = p - c
            dist = torch.sqrt(d2[rows, best])
            sign = torch.where((diff * pn).sum(-1) < 0, -1.0, 1.0).to(dtype)
            sdf[s : s + step] = sign * dist
            tiny = dist <= 1e-9
            nrm = sign[:, None] * diff / dist.clamp_min(1e-30)[:, None]
            normal[s : s + step] = torch.where(tiny[:, None], pn, nrm)
            closest[s : s + step] = c
        shape = points.shape[:-1]
        return sdf.reshape(shape), normal.reshape(*shape, 3), closest.reshape(*shape, 3)

    def sdf_and_normal(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        sdf, normal, _ = self.query(points)
        if points.requires_grad:
            sdf = sdf + ((points - points.detach()) * normal).sum(-1)
        return sdf, normal

    def sdf(self, points: torch.Tensor) -> torch.Tensor:
        return self.sdf_and_normal(points)[0]


def _face_angles(tris: np.ndarray) -> np.ndarray:
    """Interior angles (F, 3) at each corner."""
    out = np.zeros(tris.shape[:2])
    for j in range(3):
        u = tris[:, (j + 1) % 3] - tris[:, j]
        v = tris[:, (j + 2) % 3] - tris[:, j]
        cos = (u * v).sum(1) / np.maximum(np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1), 1e-30)
        out[:, j] = np.arccos(np.clip(cos, -1.0, 1.0))
    return out
