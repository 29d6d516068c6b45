"""Every usable grasp of one hand in a data root, indexed for VAE training and held-out evaluation."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from g2g.data.config import ObservationConfig
from g2g.data.observe import observe
from g2g.data.storage import DatasetError, grasp_path, load_grasps, read_manifest
from g2g.geometry import matrix_to_rot6d, quat_wxyz_to_matrix, rot6d_to_matrix


def surface_subset(batch: int, num_surface: int, n: int, rng: np.random.Generator) -> torch.Tensor:
    """(batch, n) indices into a hand's ``num_surface`` surface points: a random subset of each row (with
    repeats only when the hand has fewer than ``n``). Drawn on the CPU from ``rng``, so that the points do not
    depend on where the FK runs."""
    if num_surface >= n:
        idx = np.argsort(rng.random((batch, num_surface)), axis=1)[:, :n]
    else:
        idx = rng.integers(0, num_surface, size=(batch, n))
    return torch.as_tensor(idx)


def observe_surface(hand: Any, g: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """(B, n, 3) the posed hand's surface points ``idx`` (surface_subset), FK on the hand's device."""
    with torch.no_grad():
        surf = hand.surface_points(g.to(hand.joint_limits)).float()
    return torch.gather(surf, 1, idx.to(surf.device)[..., None].expand(-1, -1, 3))


def surface_observation(hand: Any, g: torch.Tensor, n: int, rng: np.random.Generator) -> torch.Tensor:
    """(B, n, 3) random subsets of the posed hand's surface points: ``observe``'s surface kind, hand side only."""
    return observe_surface(hand, g, surface_subset(g.shape[0], hand.num_surface_points, n, rng))


def random_rotations(n: int, rng: np.random.Generator) -> torch.Tensor:
    """(n, 3, 3) uniform random rotations (normalised Gaussian quaternions)."""
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return quat_wxyz_to_matrix(torch.as_tensor(q, dtype=torch.float32))


def rotate_grasps(g: torch.Tensor, R: torch.Tensor) -> torch.Tensor:
    """Grasps turned by R about the object origin: t -> R t, palm rotation -> R · palm rotation, joints kept."""
    g = g.float()
    t = (R @ g[:, :3, None])[..., 0]
    r6 = matrix_to_rot6d(R @ rot6d_to_matrix(g[:, 3:9]))
    return torch.cat([t, r6, g[:, 9:]], -1)


@dataclass
class SurfaceDraw:
    """A batch of grasps and the surface points to observe of each (indices): a VAE batch before its FK."""

    g: torch.Tensor
    """(B, 9 + dof) grasps, float32."""
    idx: torch.Tensor
    """(B, n) indices into the hand's surface points (surface_subset)."""

    def observe(self, hand: Any) -> torch.Tensor:
        """(B, n, 3) the hand points, FK on ``hand``'s device."""
        return observe_surface(hand, self.g, self.idx)


class HandGraspPool:
    """The (successful) grasps of ``hand`` on the objects of one split, flattened to (object, row) pairs."""

    def __init__(self, root: str | Path, hand: Any, objects: Any, split: str | None = "train",
                 successful_only: bool = True) -> None:
        self.root = Path(root)
        self.hand = hand
        self.objects = objects
        manifest = read_manifest(self.root)
        if hand.name not in manifest["hands"]:
            raise DatasetError(f"{self.root / 'manifest.json'}: no grasps of hand {hand.name!r}; "
                               f"it has {sorted(manifest['hands'])}")
        self.g: dict[str, np.ndarray] = {}
        for oid, entry in sorted(manifest["hands"][hand.name].items()):
            if split is not None and entry.get("split", "") not in (split, ""):
                continue
            rs = load_grasps(grasp_path(self.root, hand.name, oid))
            keep = rs.success if successful_only else np.ones(len(rs), bool)
            if keep.any():
                self.g[oid] = np.asarray(rs.g[keep], np.float32)
        if not self.g:
            raise DatasetError(f"{self.root}: no usable {split or ''} grasps of hand {hand.name!r}")
        self.object_ids = sorted(self.g)
        self._pairs = np.array([(k, r) for k, oid in enumerate(self.object_ids) for r in range(len(self.g[oid]))],
                               dtype=np.int64)

    def __len__(self) -> int:
        return int(len(self._pairs))

    def all_g(self) -> np.ndarray:
        """(N, 9 + dof) every grasp of the pool (for normalisation statistics)."""
        return np.concatenate([self.g[o] for o in self.object_ids], 0)

    def draw(self, n: int, rng: np.random.Generator, obs_cfg: ObservationConfig,
             rotate: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
        """``n`` random grasps, observed: (points (n, Nh, 3), g (n, 9 + dof)), rows grouped by object.

        ``rotate``: each grasp turned by a uniform random rotation about the object origin first (hand points
        and g together), so the VAE must read the palm pose from the points (surface observations only)."""
        if obs_cfg.kind == "surface":  # the hand's points do not depend on the object: one batched FK
            draw = self.draw_unobserved(n, rng, obs_cfg, rotate=rotate)
            return draw.observe(self.hand), draw.g
        if rotate:
            raise ValueError("train.vae_rotate needs loader.observation.kind = 'surface' (a depth view would need "
                             "the object turned too)")
        pick = self._pairs[rng.choice(len(self._pairs), size=n, replace=len(self._pairs) < n)]
        return self._observe(pick, rng, obs_cfg)

    def draw_unobserved(self, n: int, rng: np.random.Generator, obs_cfg: ObservationConfig,
                        rotate: bool = False) -> "SurfaceDraw":
        """What :meth:`draw` returns for surface observations, before the FK: the grasps and the point subset,
        from the same random stream (``SurfaceDraw.observe`` on any device gives draw's points). A training
        step then runs the FK where its network is (a GPU) instead of on CPU threads that the physics pool or
        other stages may be holding (docs/PERFORMANCE.md: 0.7 s a draw on 16 busy cores, 24 ms idle)."""
        if obs_cfg.kind != "surface":
            raise ValueError("draw_unobserved needs loader.observation.kind = 'surface'")
        pick = self._pairs[rng.choice(len(self._pairs), size=n, replace=len(self._pairs) < n)]
        if not rotate:
            pick = pick[np.argsort(pick[:, 0], kind="stable")]
        g = torch.as_tensor(np.stack([self.g[self.object_ids[int(k)]][int(r)] for k, r in pick]))
        if rotate:
            g = rotate_grasps(g, random_rotations(len(g), rng))
        return SurfaceDraw(g.float(), surface_subset(len(g), self.hand.num_surface_points, obs_cfg.hand_points, rng))

    def draw_object(self, n: int, rng: np.random.Generator,
                    obs_cfg: ObservationConfig) -> tuple[str, torch.Tensor | SurfaceDraw, torch.Tensor]:
        """(object id, points (n, Nh, 3), g (n, 9 + dof)): ``n`` grasps of one random object, observed; for surface
        observations the points come as a :class:`SurfaceDraw` (its FK on the training device, as :meth:`draw`'s:
        observe() on the CPU took 111 ms for 32 grasps against 7 ms, most of the object-aware head's step)."""
        k = int(rng.integers(len(self.object_ids)))
        oid = self.object_ids[k]
        rows = rng.choice(len(self.g[oid]), size=n, replace=len(self.g[oid]) < n)
        if obs_cfg.kind == "surface":
            g = torch.as_tensor(self.g[oid][rows]).float()
            return oid, SurfaceDraw(g, surface_subset(n, self.hand.num_surface_points, obs_cfg.hand_points, rng)), g
        pts, g = self._observe(np.stack([np.full(n, k), rows], 1), rng, obs_cfg)
        return oid, pts, g

    def fixed(self, n: int, seed: int, obs_cfg: ObservationConfig) -> tuple[torch.Tensor, torch.Tensor]:
        """The same ``n`` grasps every call (validation)."""
        rng = np.random.default_rng(seed)
        return self.draw(n, rng, obs_cfg)

    def _observe(self, pick: np.ndarray, rng: np.random.Generator, obs_cfg: ObservationConfig) -> tuple[torch.Tensor, torch.Tensor]:
        """Observations that depend on the object (a depth view): one observe() per object of the batch."""
        pick = pick[np.argsort(pick[:, 0], kind="stable")]
        pts, gs = [], []
        for k in np.unique(pick[:, 0]):
            oid = self.object_ids[int(k)]
            g = torch.as_tensor(self.g[oid][pick[pick[:, 0] == k, 1]])
            obs = observe(self.hand, self.objects.get(oid), g, obs_cfg, seed=int(rng.integers(2**31)))
            pts.append(obs.hand_points.float())
            gs.append(g.float())
        return torch.cat(pts, 0), torch.cat(gs, 0)
