"""Penetration of a hand's collision geometry into an object: maximum depth and penetrating volume.

What is measured (object frame, metres):

* **depth** = max over all points x of the hand's collision primitives (boxes, spheres, capsules,
  cylinders, solid) of ``-sdf_obj(x)``, clamped at 0: how deep the deepest point of the hand lies
  inside the object. It is found per primitive in two stages: a fixed sample of the primitive
  (surface points at ``surface_spacing`` and a volume grid at ``volume_spacing``) gives seeds, and
  the best ``refine_points`` seeds of each grasp are refined by projected gradient ascent of
  ``-sdf`` *inside their primitive* (step along ``-grad sdf``, projection onto the primitive;
  steps shrink from ``volume_spacing``). The SDF is 1-Lipschitz, so the seed stage alone is within
  the sample's covering radius of the maximum; the refinement removes that gap (to a local maximum,
  the global one for convex objects). A surface sample, as before, only gives a lower bound.
* **volume** = volume of the hand's collision geometry inside the object, from the volume grid
  (each grid cell counts fully when its centre is inside; cells inside another primitive of the same
  link are dropped, overlaps between links are counted twice). Resolution ``volume_spacing``.

Primitives are culled per grasp with their bounding spheres (``sdf(centre) > radius`` -> cannot touch
the object), which keeps the cost at the few primitives that are near the object. Mesh collision
primitives are sampled (vertices + surface) but not refined.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from g2g.objects.sdfgrid import GridSDF

__all__ = ["PenetrationProbe", "penetration_probe", "hand_penetration"]


@dataclass
class _Prim:
    link: int  # index into hand.link_names
    kind: str
    T: torch.Tensor  # (4, 4) primitive in link frame
    size: tuple
    local: torch.Tensor  # (M, 3) seed points in the primitive frame
    weight: torch.Tensor  # (M,) volume per point (0 for surface seeds and cells inside other primitives)
    centre: torch.Tensor  # (3,) bounding-sphere centre (primitive frame)
    radius: float  # bounding-sphere radius


@dataclass
class PenetrationProbe:
    """Per-hand seed sets of its collision primitives (built once, cached per hand)."""

    prims: list[_Prim]
    surface_spacing: float
    volume_spacing: float


def _grid(lo: np.ndarray, hi: np.ndarray, h: float) -> np.ndarray:
    axes = [np.arange(lo[i] + h / 2, hi[i], h) if hi[i] - lo[i] > h else np.array([(lo[i] + hi[i]) / 2]) for i in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)


def _inside_local(kind: str, size: tuple, p: np.ndarray) -> np.ndarray:
    if kind == "box":
        return np.all(np.abs(p) <= np.asarray(size) / 2, axis=-1)
    if kind == "sphere":
        return np.linalg.norm(p, axis=-1) <= size[0]
    r, L = size
    if kind == "cylinder":
        return (np.linalg.norm(p[:, :2], axis=-1) <= r) & (np.abs(p[:, 2]) <= L / 2)
    a = p.copy()
    a[:, :2] = 0
    a[:, 2] = np.clip(p[:, 2], -L / 2, L / 2)
    return np.linalg.norm(p - a, axis=-1) <= r


def _bounds_local(kind: str, size: tuple) -> np.ndarray:
    if kind == "box":
        return np.asarray(size, float) / 2
    if kind == "sphere":
        return np.full(3, size[0])
    r, L = size
    return np.array([r, r, L / 2 + (r if kind == "capsule" else 0.0)])


def _volume(kind: str, size: tuple) -> float:
    if kind == "box":
        return float(np.prod(size))
    if kind == "sphere":
        return 4 / 3 * math.pi * size[0] ** 3
    r, L = size
    return math.pi * r * r * L + (4 / 3 * math.pi * r ** 3 if kind == "capsule" else 0.0)


def penetration_probe(hand: Any, surface_spacing: float = 0.0025, volume_spacing: float = 0.003) -> PenetrationProbe:
    """Seed sets for every collision primitive of ``hand`` (``hand.link_geometry``)."""
    cache = hand.__dict__.setdefault("_penetration_probes", {})
    key = (surface_spacing, volume_spacing)
    if key in cache:
        return cache[key]
    rng = np.random.default_rng(0)
    prims: list[_Prim] = []
    for li, name in enumerate(hand.link_names):
        geo = hand.link_geometry.get(name)
        if geo is None:
            continue
        for pi, prim in enumerate(geo.primitives):
            T = np.asarray(prim.T, float)
            if prim.kind == "mesh":
                v = np.asarray(prim.mesh.vertices, float)
                n = max(16, int(prim.area() / surface_spacing ** 2))
                s, _ = prim._sample_local(n, rng)
                local = np.concatenate([v, s])
                weight = np.zeros(len(local))
                centre = v.mean(0)
                radius = float(np.linalg.norm(v - centre, axis=1).max())
            else:
                n = max(16, int(prim.area() / surface_spacing ** 2))
                surf, _ = prim._sample_local(n, rng)
                b = _bounds_local(prim.kind, prim.size)
                grid = _grid(-b, b, volume_spacing)
                grid = grid[_inside_local(prim.kind, prim.size, grid)]
                if len(grid) == 0:
                    grid = np.zeros((1, 3))
                w = np.full(len(grid), _volume(prim.kind, prim.size) / len(grid))
                # cells inside an earlier primitive of the same link are that primitive's
                world = grid @ T[:3, :3].T + T[:3, 3]
                for other in geo.primitives[:pi]:
                    w[other.contains(world, margin=0.0)] = 0.0
                local = np.concatenate([surf, grid])
                weight = np.concatenate([np.zeros(len(surf)), w])
                centre = np.zeros(3)
                radius = float(np.linalg.norm(b)) if prim.kind == "box" else float(b.max() if prim.kind == "sphere" else b[2])
            prims.append(_Prim(li, prim.kind, torch.tensor(T), tuple(prim.size), torch.tensor(local),
                               torch.tensor(weight), torch.tensor(centre), radius))
    probe = PenetrationProbe(prims, surface_spacing, volume_spacing)
    cache[key] = probe
    return probe


def _project(kind: str, size: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """Closest point of the (solid) primitive to x (n, 3) (primitive frame); ``size`` (n, 3) per row: a box's
    extents, a sphere's (r, 0, 0), a cylinder's or capsule's (r, L, 0)."""
    if kind == "box":
        h = size / 2
        return torch.maximum(torch.minimum(x, h), -h)
    r = size[:, :1]
    if kind == "sphere":
        n = x.norm(dim=-1, keepdim=True).clamp_min(1e-12)
        return torch.where(n > r, x * (r / n), x)
    half = size[:, 1:2] / 2
    if kind == "cylinder":
        xy = x[..., :2]
        n = xy.norm(dim=-1, keepdim=True).clamp_min(1e-12)
        xy = torch.where(n > r, xy * (r / n), xy)
        return torch.cat([xy, torch.clamp(x[..., 2:], -half, half)], -1)
    if kind == "capsule":
        a = torch.cat([torch.zeros_like(x[..., :2]), torch.clamp(x[..., 2:], -half, half)], -1)
        d = x - a
        n = d.norm(dim=-1, keepdim=True).clamp_min(1e-12)
        return torch.where(n > r, a + d * (r / n), x)
    return x  # mesh: no projection (not refined)


def _sdf_and_normal(obj: Any, p: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    if hasattr(obj, "sdf_and_normal"):
        return obj.sdf_and_normal(p)
    with torch.enable_grad():  # objects with only an sdf: the normal is its gradient
        q = p.detach().requires_grad_(True)
        s = obj.sdf(q)
        (n,) = torch.autograd.grad(s.sum(), q)
    return s.detach(), torch.nn.functional.normalize(n, dim=-1)


def _coarse_sdf(obj: Any, resolution: int, device: torch.device | None = None) -> Any:
    """The SDF for the seed stage: the object's own when analytic (fast, exact), else a cached voxel grid.
    The grid is sampled on the CPU (the same values whatever the device) and copied to ``device`` once."""
    if getattr(obj, "sdf_kind", "mesh") == "analytic" or getattr(obj, "mesh", None) is None or resolution <= 0:
        return None
    cache = obj.__dict__.setdefault("_penetration_grids", {}) if hasattr(obj, "__dict__") else {}
    if resolution not in cache:
        cache[resolution] = GridSDF(obj, resolution, margin=0.01)
    device = torch.device("cpu") if device is None else torch.device(device)
    if device.type == "cpu":
        return cache[resolution]
    key = (resolution, str(device))
    if key not in cache:
        cache[key] = copy.copy(cache[resolution]).to(device)  # GridSDF.to moves in place: the CPU grid stays
    return cache[key]


def _size3(kind: str, size: tuple) -> tuple[float, float, float]:
    """_project's size row of a primitive: a box's extents, a sphere's (r, 0, 0), a cylinder's or capsule's (r, L, 0)."""
    if kind == "box":
        return tuple(float(v) for v in size)  # type: ignore[return-value]
    if kind == "sphere":
        return float(size[0]), 0.0, 0.0
    if kind in ("cylinder", "capsule"):
        return float(size[0]), float(size[1]), 0.0
    return 0.0, 0.0, 0.0  # mesh: not projected


@dataclass
class _Packed:
    """A probe's per-primitive tensors on one device (float64), stacked where every primitive has one."""

    link: torch.Tensor  # (P,) link index
    T: torch.Tensor  # (P, 4, 4)
    centre: torch.Tensor  # (P, 3)
    radius: torch.Tensor  # (P,)
    size: torch.Tensor  # (P, 3) _project's size of each primitive
    kinds: list[str]  # the kinds present
    kind: torch.Tensor  # (P,) index into kinds
    local: list[torch.Tensor]  # per primitive (M_p, 3)
    weight: list[torch.Tensor]  # per primitive (M_p,)


def _packed(probe: PenetrationProbe, device: torch.device) -> _Packed:
    cache = probe.__dict__.setdefault("_packed", {})
    key = str(device)
    if key not in cache:
        dt = torch.float64
        prims = probe.prims
        kinds = sorted({p.kind for p in prims})
        cache[key] = _Packed(
            link=torch.tensor([p.link for p in prims], dtype=torch.long, device=device),
            T=torch.stack([p.T.to(dt) for p in prims]).to(device),
            centre=torch.stack([p.centre.to(dt) for p in prims]).to(device),
            radius=torch.tensor([p.radius for p in prims], dtype=dt, device=device),
            size=torch.tensor([_size3(p.kind, p.size) for p in prims], dtype=dt, device=device),
            kinds=kinds, kind=torch.tensor([kinds.index(p.kind) for p in prims], dtype=torch.long, device=device),
            local=[p.local.to(device, dt) for p in prims], weight=[p.weight.to(device, dt) for p in prims])
    return cache[key]


SEED_BLOCK = 1 << 22
"""Seed points transformed at once per primitive (grasps of one primitive are split in blocks of at most this many
points): bounds the memory of large batches on a GPU; a CPU chunk of 256 grasps stays one block."""


def hand_penetration(hand: Any, obj: Any, g: torch.Tensor, refine_points: int = 2, refine_steps: int = 10,
                     surface_spacing: float = 0.0025, volume_spacing: float = 0.003,
                     grid_resolution: int = 40) -> tuple[torch.Tensor, torch.Tensor]:
    """(depth (B,), volume (B,)) of grasps g (B, 9 + dof): see the module docstring. float64, on the device of the
    hand's link poses (``hand.link_pose_tensor``).

    Objects with a mesh SDF (~10 us per point) use a ``grid_resolution``^3 voxel grid of it for the
    seed stage and the volume (resolution error: about one grid step), and the exact SDF for the
    refinement, so the depth stays exact; analytic SDFs are used throughout.

    The refinement runs every refined seed of every primitive together (one SDF call per step): each chain
    of steps depends only on its own seed and primitive, and the seeds that cannot count (outside the
    ``keep`` band) are dropped before it, so this equals refining primitive by primitive.
    """
    probe = penetration_probe(hand, surface_spacing, volume_spacing)
    g = torch.as_tensor(g).detach()
    B = g.shape[0]
    dt = torch.float64
    with torch.no_grad():
        T_link = hand.link_pose_tensor(g.to(hand.dtype)).to(dt)  # (B, L, 4, 4)
        dev = T_link.device
        pk = _packed(probe, dev)
        grid = _coarse_sdf(obj, grid_resolution, dev)
        coarse = obj.sdf if grid is None else grid
        T_prim = T_link[:, pk.link] @ pk.T  # (B, P, 4, 4)
        centres = (T_prim[..., :3, :3] @ pk.centre[None, :, :, None]).squeeze(-1) + T_prim[..., :3, 3]
        near = obj.sdf(centres.reshape(-1, 3).float()).to(dt).reshape(B, -1) < pk.radius + 1e-4  # (B, P)
        depth = torch.zeros(B, dtype=dt, device=dev)
        volume = torch.zeros(B, dtype=dt, device=dev)
        band = 2 * volume_spacing + (0.0 if grid is None else 2 * float(grid.step.max()))  # seeds refined: inside or close
        chains: list = []  # per primitive: (grasp of each chain, local start, primitive)
        for pi, prim in enumerate(probe.prims):
            loc, wgt = pk.local[pi], pk.weight[pi]
            block = max(1, SEED_BLOCK // max(1, len(loc)))
            grasps = torch.nonzero(near[:, pi]).flatten()
            for b0 in range(0, len(grasps), block):
                bidx = grasps[b0:b0 + block]
                Tp = T_prim[bidx, pi]  # (b, 4, 4)
                world = loc[None] @ Tp[:, :3, :3].transpose(1, 2) + Tp[:, None, :3, 3]  # (b, M, 3)
                s = coarse(world.reshape(-1, 3).float()).to(dt).reshape(len(bidx), -1)
                volume.index_add_(0, bidx, ((s < 0).to(dt) * wgt[None]).sum(1))
                if grid is None:  # exact values: the seed stage's maximum counts
                    depth.index_put_((bidx,), torch.maximum(depth[bidx], (-s).amax(1).clamp_min(0)))
                if prim.kind == "mesh":
                    continue
                best_s, best_i = torch.topk(-s, min(refine_points, s.shape[1]), dim=1)
                keep = -best_s < band  # (b, k)
                rows, cols = torch.nonzero(keep, as_tuple=True)
                chains.append((bidx[rows], loc[best_i[rows, cols]], torch.full_like(rows, pi)))
        chains = [torch.cat(c) for c in zip(*chains)]
        if chains and len(chains[0]):
            depth = _refine(obj, pk, T_prim, depth, chains, refine_steps, volume_spacing)
    return depth, volume


def _refine(obj: Any, pk: _Packed, T_prim: torch.Tensor, depth: torch.Tensor,
            chains: list[torch.Tensor], steps: int, volume_spacing: float) -> torch.Tensor:
    """Projected ascent of -sdf inside each primitive from the seeds ``chains`` = (grasp, local point, primitive),
    all chains at once; depth raised to the deepest point found. Two chains per seed: projected gradient steps
    shrinking from the grid spacing (finds interior maxima), and support-point steps (a 1 m step then projection =
    the primitive's extreme point along -grad sdf; exact in one step where the object surface is flat)."""
    dt = torch.float64
    gi, x, pi = (torch.cat([c, c]) for c in chains)
    n1 = len(chains[0])
    big = torch.zeros(len(gi), 1, dtype=dt, device=x.device)
    big[n1:] = 1.0
    Tp = T_prim[gi, pi]  # (C, 4, 4)
    R, t = Tp[:, :3, :3], Tp[:, :3, 3]
    size = pk.size[pi]
    code = pk.kind[pi]
    kinds = [(k, torch.nonzero(code == i).flatten()) for i, k in enumerate(pk.kinds)]
    step = volume_spacing
    best = torch.zeros(len(gi), dtype=dt, device=x.device)
    for _ in range(steps):
        w = (R @ x[..., None]).squeeze(-1) + t
        s, n = _sdf_and_normal(obj, w.float())
        best = torch.maximum(best, -s.to(dt))
        n_local = (R.transpose(-1, -2) @ n.to(dt)[..., None]).squeeze(-1)
        y = x - (big + (1 - big) * step) * n_local
        x = torch.empty_like(y)
        for kind, rows in kinds:
            x[rows] = _project(kind, size[rows], y[rows])
        step *= 0.7
    w = (R @ x[..., None]).squeeze(-1) + t
    best = torch.maximum(best, -obj.sdf(w.float()).to(dt))
    return depth.scatter_reduce(0, gi, best, reduce="amax")

