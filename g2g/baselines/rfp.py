"""The RobotFingerPrint (RFP) baseline: grasp transfer through a Unified Gripper Coordinate Space (UGCS).

Our own implementation of the idea of RobotFingerPrint (Khargonkar et al.) and IRVLUTD/rfp-grasp-transfer:

1. Each hand's *interior* surface (points of the open hand, canonical palm frame, whose outward
   normal faces out of the palm: palm and finger pads) is mapped to spherical coordinates around
   the palm: from a centre ``radius`` behind the palm, polar angle θ from the palm normal (+z),
   normalised by the hand's largest θ (a hand of any size spans the same hemisphere), and
   azimuth φ = atan2(x, y) (0 toward the middle finger).
2. Source and target points correspond when they are mutual nearest neighbours in haversine
   distance on that unit sphere (latitude π/2 (1 - θ/θmax), longitude φ) — fixed per hand pair.
3. For each source grasp, Adam moves ``particles`` target grasps (palm pose and joints; the first
   starts from the naive palm copy, the others from it plus noise) for ``iterations`` steps to bring
   each corresponding target point onto the source point's position, plus a joint-limit penalty.
   No object terms. The best particles (lowest final objective) are the samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import torch

from g2g.baselines.common import require_source_g
from g2g.baselines.naive import NaiveConfig, NaiveTranslator
from g2g.config import ComponentConfig
from g2g.geometry import matrix_to_rot6d, rot6d_to_matrix
from g2g.registry import register
from g2g.translator import TranslationQuery, TranslationResult, Translator


@dataclass
class RFPConfig(ComponentConfig):
    """Options of the RobotFingerPrint (UGCS) transfer baseline."""

    particles: int = 32
    """Grasps optimised in parallel per source grasp (rfp-grasp-transfer: 32)."""

    iterations: int = 300
    """Adam steps (rfp-grasp-transfer: 300)."""

    lr: float = 0.01
    """Adam learning rate (translation in m, 6-D rotation and joints in rad)."""

    limit_weight: float = 100.0
    """Weight of the squared joint-limit violation penalty (joints are clamped at the end as well)."""

    interior_cos: float = 0.3
    """A surface point is interior when its outward normal's component along the palm normal (+z) exceeds this."""

    max_points: int = 512
    """Interior points kept per hand (a fixed random subset) before matching."""

    radius: float = 0.0
    """Distance (m) of the sphere centre behind the palm; 0: the hand's farthest interior point from the palm centre."""

    init_translation_noise: float = 0.01
    """Std (m) of the palm translation noise of particles after the first."""

    init_rotation_noise: float = 0.1
    """Std of the noise added to the 6-D rotation of particles after the first."""

    init_joint_noise: float = 0.2
    """Noise of the joints of particles after the first, as a fraction of each joint's range (uniform ±)."""

    seed: int = 0
    """Seed of the interior point subset (the generator passed to translate seeds the particles)."""


def interior_points(hand: Any, cfg: RFPConfig) -> tuple[torch.Tensor, torch.Tensor]:
    """(indices into hand.surface_points, (n, 3) positions in the palm frame of the open hand)."""
    g0 = hand.canonical_g()[None]
    with torch.no_grad():
        p, n = hand.surface_points_and_normals(g0)
    p, n = p[0], n[0]
    idx = torch.nonzero(n[:, 2] > cfg.interior_cos).reshape(-1)
    if len(idx) == 0:
        raise ValueError(f"rfp: hand {hand.name!r} has no interior surface points (normal z > {cfg.interior_cos})")
    if len(idx) > cfg.max_points:
        gen = torch.Generator().manual_seed(cfg.seed)
        idx = idx[torch.randperm(len(idx), generator=gen)[: cfg.max_points]].sort().values
    return idx, p[idx]


def ugcs_coordinates(points: torch.Tensor, radius: float = 0.0) -> torch.Tensor:
    """(n, 3) palm-frame points -> (n, 2) (latitude, longitude) on the unit sphere of the UGCS chart."""
    r = radius if radius > 0 else float(points.norm(dim=-1).max())
    v = points - points.new_tensor([0.0, 0.0, -r])
    theta = torch.acos((v[:, 2] / v.norm(dim=-1)).clamp(-1.0, 1.0))
    phi = torch.atan2(v[:, 0], v[:, 1])
    lat = (math.pi / 2) * (1.0 - theta / theta.max().clamp_min(1e-9))
    return torch.stack([lat, phi], dim=-1)


def haversine(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """(n, 2), (m, 2) (lat, lon) -> (n, m) great-circle angles on the unit sphere."""
    dlat = a[:, None, 0] - b[None, :, 0]
    dlon = a[:, None, 1] - b[None, :, 1]
    h = torch.sin(dlat / 2) ** 2 + torch.cos(a[:, None, 0]) * torch.cos(b[None, :, 0]) * torch.sin(dlon / 2) ** 2
    return 2 * torch.asin(h.clamp(0, 1).sqrt())


def mutual_nearest(d: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Pairs (i, j) of a distance matrix (n, m) where j is i's nearest and i is j's nearest."""
    j_of_i = d.argmin(1)
    i_of_j = d.argmin(0)
    i = torch.arange(d.shape[0], device=d.device)
    keep = i_of_j[j_of_i] == i
    return i[keep], j_of_i[keep]


@register("baseline", "rfp", config=RFPConfig)
class RFPTranslator(Translator):
    """RobotFingerPrint: UGCS correspondences, Adam over 32 particles x 300 steps, joint-limit penalty."""

    def __init__(self, cfg: RFPConfig, source_hand: Any, target_hand: Any, **kwargs: Any) -> None:
        super().__init__(cfg, source_hand, target_hand)
        si, sp = interior_points(source_hand, cfg)
        ti, tp = interior_points(target_hand, cfg)
        a, b = mutual_nearest(haversine(ugcs_coordinates(sp, cfg.radius), ugcs_coordinates(tp, cfg.radius)))
        if len(a) == 0:
            raise ValueError(f"rfp: no mutual-nearest UGCS correspondences between {source_hand.name!r} and {target_hand.name!r}")
        self.source_index = si[a]
        """Indices into source_hand.surface_points of the corresponding points."""
        self.target_index = ti[b].to(target_hand.device)
        """Indices into target_hand.surface_points, pairwise with source_index."""
        self._target_link = target_hand.surface_point_link[self.target_index]
        self._target_local = target_hand.surface_points_local[self.target_index]
        self._naive = NaiveTranslator(NaiveConfig(name="naive"), source_hand, target_hand)

    def objective(self, g: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """(..., 9 + dof) target grasps, (..., n, 3) goal points -> (...,) mean squared distance + limit penalty."""
        tgt = self.target_hand
        T = tgt.link_pose_tensor(g)[..., self._target_link, :, :]  # (..., n, 4, 4)
        pts = (T[..., :3, :3] @ self._target_local[..., None]).squeeze(-1) + T[..., :3, 3]
        fit = ((pts - goal) ** 2).sum(-1).mean(-1)
        q = g[..., 9:]
        lo, hi = tgt.joint_limits[:, 0], tgt.joint_limits[:, 1]
        over = torch.relu(q - hi) ** 2 + torch.relu(lo - q) ** 2
        return fit + self.cfg.limit_weight * over.sum(-1)

    def initial_particles(self, source_g: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
        """(B, P, 9 + dof): the naive copy, then copies with noise on the pose and joints."""
        cfg, tgt = self.cfg, self.target_hand
        base = self._naive.map_grasps(source_g)  # (B, D)
        B, D = base.shape
        P = max(1, cfg.particles)
        noise = torch.zeros(B, P, D, dtype=torch.float64)
        noise[..., :3] = torch.randn(B, P, 3, generator=generator, dtype=torch.float64) * cfg.init_translation_noise
        noise[..., 3:9] = torch.randn(B, P, 6, generator=generator, dtype=torch.float64) * cfg.init_rotation_noise
        span = (tgt.joint_limits[:, 1] - tgt.joint_limits[:, 0]).cpu().double()
        noise[..., 9:] = (torch.rand(B, P, D - 9, generator=generator, dtype=torch.float64) * 2 - 1) * cfg.init_joint_noise * span
        noise[:, 0] = 0
        return tgt.clamp(base[:, None] + noise.to(base))

    def optimise(self, source_g: torch.Tensor, generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(B, P, D) particles sorted best first, their (B, P) final objective, and the (B,) best initial objective."""
        tgt = self.target_hand
        with torch.no_grad():
            goal = self.source_hand.surface_points(source_g)[:, self.source_index].to(device=tgt.device, dtype=tgt.dtype)
        x = self.initial_particles(source_g, generator).detach().clone().requires_grad_(True)
        goal = goal[:, None]
        opt = torch.optim.Adam([x], lr=self.cfg.lr)
        with torch.no_grad():
            start = self.objective(x, goal).amin(1)
        for _ in range(self.cfg.iterations):
            opt.zero_grad(set_to_none=True)
            loss = self.objective(x, goal)
            loss.sum().backward()
            opt.step()
        with torch.no_grad():
            g = x.detach()
            R = rot6d_to_matrix(g[..., 3:9])
            g = tgt.clamp(torch.cat([g[..., :3], matrix_to_rot6d(R), g[..., 9:]], dim=-1))
            final = self.objective(g, goal)
            order = final.argsort(dim=1)
            g = torch.gather(g, 1, order[..., None].expand_as(g))
            final = torch.gather(final, 1, order)
        return g, final, start

    def translate(self, query: TranslationQuery, num_samples: int = 1,
                  generator: torch.Generator | None = None, trajectory: bool = False) -> TranslationResult:
        source_g = require_source_g(query, self.source_hand, "rfp")
        (g, final, start), seconds = self.timed(self.optimise, source_g, generator)
        P = g.shape[1]
        pick = torch.arange(num_samples) % P  # best first; repeats when more samples than particles
        return TranslationResult(g=g[:, pick].contiguous(), seconds=seconds,
                                 extras={"objective": final[:, pick], "objective_start": start, "correspondences": len(self.target_index)})
