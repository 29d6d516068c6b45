"""A voxel-grid cache of an object's SDF for the optimiser (trilinear, differentiable).

Mesh SDFs answer exactly but slowly (a k-d tree query per point); the synthesis energy asks for the
SDF at B x H hand points every iteration. The grid samples the object's own ``obj.sdf`` once on a
``resolution``^3 lattice over its bounding box plus ``margin``, and interpolates trilinearly. Points
outside the lattice get sdf(clamped point) + distance to the lattice, an upper bound whose gradient
points back toward the object. Objects with an analytic SDF keep it (exact and fast).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np
import torch

from g2g.atomic import atomic_path
from g2g.runtime import cache_dir

CACHE_VERSION = 1
"""Bump when the lattice's sampling changes: older cached lattices are then not read."""


class GridSDF:
    """Trilinear SDF of one object on a regular lattice (object frame, metres)."""

    def __init__(self, obj: Any, resolution: int = 64, margin: float = 0.03, chunk: int = 65536,
                 values: np.ndarray | None = None):
        """Sample ``obj.sdf`` on the lattice, or take ``values`` (resolution^3, the lattice's own, read from a cache)."""
        lo = np.asarray(obj.mesh.bounds[0], float) - margin
        hi = np.asarray(obj.mesh.bounds[1], float) + margin
        self.lo = torch.tensor(lo, dtype=torch.float32)
        self.hi = torch.tensor(hi, dtype=torch.float32)
        self.n = int(resolution)
        axes = [torch.linspace(float(lo[i]), float(hi[i]), self.n) for i in range(3)]
        if values is not None:
            self.values = torch.as_tensor(np.asarray(values, np.float32)).reshape(self.n, self.n, self.n)
        else:
            pts = torch.stack(torch.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
            with torch.no_grad():
                vals = torch.cat([torch.as_tensor(obj.sdf(pts[s:s + chunk])).float().reshape(-1)
                                  for s in range(0, len(pts), chunk)])
            self.values = vals.reshape(self.n, self.n, self.n)
        self.step = (self.hi - self.lo) / (self.n - 1)

    def to(self, device: torch.device) -> "GridSDF":
        for k in ("lo", "hi", "values", "step"):
            setattr(self, k, getattr(self, k).to(device))
        return self

    def __call__(self, points: torch.Tensor) -> torch.Tensor:
        shape = points.shape[:-1]
        p = points.reshape(-1, 3)
        lo, hi = self.lo.to(p), self.hi.to(p)
        pc = torch.maximum(torch.minimum(p, hi), lo)
        outside = torch.sqrt(((p - pc) ** 2).sum(-1) + 1e-18) * ((p - pc).abs().sum(-1) > 0)
        u = (pc - lo) / self.step.to(p)
        i0 = torch.clamp(u.detach().floor().long(), 0, self.n - 2)
        f = u - i0.to(u)
        v = self.values.to(p).reshape(-1)
        n = self.n
        x0, y0, z0 = i0.unbind(-1)
        base = (x0 * n + y0) * n + z0  # flat index of the cell's corner: index_select is ~10x faster than v[x, y, z]
        fx, fy, fz = f.unbind(-1)
        c = lambda dx, dy, dz: v.index_select(0, base + ((dx * n + dy) * n + dz))  # noqa: E731
        c00 = c(0, 0, 0) * (1 - fx) + c(1, 0, 0) * fx
        c10 = c(0, 1, 0) * (1 - fx) + c(1, 1, 0) * fx
        c01 = c(0, 0, 1) * (1 - fx) + c(1, 0, 1) * fx
        c11 = c(0, 1, 1) * (1 - fx) + c(1, 1, 1) * fx
        c0 = c00 * (1 - fy) + c10 * fy
        c1 = c01 * (1 - fy) + c11 * fy
        return (c0 * (1 - fz) + c1 * fz + outside).reshape(shape)


    def sdf_and_normal(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Value (differentiable) and outward normal (central differences of the grid, not differentiable)."""
        d = self(points)
        with torch.no_grad():
            h = 0.5 * float(self.step.min())
            e = torch.eye(3, dtype=points.dtype, device=points.device) * h
            grad = torch.stack([self(points + e[i]) - self(points - e[i]) for i in range(3)], -1)
            n = torch.nn.functional.normalize(grad, dim=-1)
        return d, n


class FastSDFObject:
    """An object whose ``sdf`` is a GridSDF (when its own is a mesh SDF); everything else is delegated."""

    def __init__(self, obj: Any, resolution: int = 64, margin: float = 0.03, grid: GridSDF | None = None):
        self._obj = obj
        kind = getattr(obj, "sdf_kind", "mesh")
        if grid is not None or kind == "analytic" or resolution <= 0:
            self.grid = grid
        else:
            self.grid = GridSDF(obj, resolution, margin)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._obj, name)

    def sdf(self, points: torch.Tensor) -> torch.Tensor:
        return self._obj.sdf(points) if self.grid is None else self.grid(points)

    def sdf_and_normal(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self._obj.sdf_and_normal(points) if self.grid is None else self.grid.sdf_and_normal(points)


# ----------------------------------------------------------------------------- on disk

_MEMO: dict[str, GridSDF] = {}
"""Lattices read or built in this process, by cache key (a command that meets one object many times reads once)."""


def grid_key(obj: Any, resolution: int, margin: float) -> str:
    """The cache key of ``obj``'s lattice: its mesh, the exact SDF's settings and the lattice's."""
    from g2g.objects.convex import mesh_hash

    config = getattr(obj, "_config", None)
    settings = {"v": CACHE_VERSION, "resolution": int(resolution), "margin": float(margin),
                "sdf_samples": getattr(config, "sdf_samples", None), "sdf_neighbours": getattr(config, "sdf_neighbours", None)}
    h = hashlib.sha256(mesh_hash(obj.mesh).encode())
    h.update(json.dumps(settings, sort_keys=True).encode())
    return h.hexdigest()[:32]


def _read(path: Path, n: int) -> np.ndarray | None:
    try:
        with np.load(path, allow_pickle=False) as data:
            values = np.asarray(data["values"], np.float32)
    except (OSError, ValueError, KeyError):
        return None
    return values if values.shape == (n, n, n) and np.isfinite(values).all() else None


def _write(path: Path, values: np.ndarray) -> None:
    """Atomically (g2g.atomic); a failure to write is not an error: the next call builds the lattice again."""
    try:
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, values=values)
    except OSError:
        pass


def cached_grid_object(obj: Any, resolution: int = 64, margin: float = 0.03, root: Path | None = None) -> Any:
    """``obj`` with its SDF answered by a ``resolution``^3 lattice kept under ``G2G_CACHE`` (``root``: another cache
    folder); ``obj`` itself where its SDF is analytic (exact and fast already) or ``resolution`` is 0."""
    if resolution <= 0 or getattr(obj, "sdf_kind", "mesh") == "analytic" or isinstance(obj, FastSDFObject):
        return obj
    key = grid_key(obj, resolution, margin)
    grid = _MEMO.get(key)
    if grid is None:
        path = (root or cache_dir()) / "objects" / "sdfgrid" / f"{key}.npz"
        values = _read(path, resolution)
        grid = GridSDF(obj, resolution, margin, values=values)
        if values is None:
            _write(path, grid.values.numpy())
        _MEMO[key] = grid
    return FastSDFObject(obj, resolution, margin, grid=grid)
