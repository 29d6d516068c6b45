"""Grasp-wrench-hull cost: 1 - IoU of the grasps' wrench hulls (paper Sec. 3.3 and appendix).

Descriptor (once per grasp): contacts (object surface points within ``contact_threshold`` of the hand,
outward normals; at most ``max_contacts``, farthest-point subsampled) -> friction-cone edge wrenches
(:func:`g2g.grasp.wrench.wrench_set`, mu = 0.9, 4 edges) -> convex hull of their first ``dims``
coordinates (3 = force hull, used in training; 6 = full GWH, for evaluation) -> padded halfspaces
(:func:`g2g.grasp.iou.halfspaces_to_padded`) with the hull's bounding box.

Monte-Carlo IoU, two ways (``box``), both with ``num_samples`` scrambled-Sobol points, membership matrices
and all pairwise intersection counts as ONE matrix product ``M_s @ M_t.T`` (``|A u B| = |A| + |B| - |A n B|``):

* ``"fixed"`` (default for dims = 3): every 3-D force hull lies in the ball of radius
  R = max |f| = sqrt(1 + mu^2) (1 with unit_edges), so one box [-R, R]^3 serves all grasps. The Sobol points
  are then the same for every grasp, and each grasp's membership row is computed ONCE, in the descriptor
  (bit-packed, ``members`` (B, ceil(S/8)) uint8); the matrix is only the matrix product. Membership uses a
  bounding-box pre-filter and facet-chunked rejection (exactly the halfspace test, just skipping points
  already rejected).
* ``"batch"`` (default for dims = 6, whose box-sampling is hopeless in a fixed box): per minibatch,
  :func:`g2g.grasp.iou.pairwise_iou_mc` in the common box of the minibatch's valid hulls.

A degenerate hull (fewer than dims+1 independent wrenches, e.g. no contacts) has ``valid = False`` and IoU 0
with everything: cost 1, the largest possible.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch

from g2g.costs._contacts import hand_contacts, resample
from g2g.costs.base import CostConfig, OTCost
from g2g.costs.batch import Descriptor, GraspBatch
from g2g.grasp.hull import build_hull, empty_hull
from g2g.grasp.iou import halfspaces_to_padded, pairwise_iou_mc, sobol_points
from g2g.grasp.wrench import characteristic_length, wrench_set
from g2g.registry import register


@dataclass
class GWHCostConfig(CostConfig):
    """1 - Monte-Carlo IoU of friction-cone wrench hulls (3-D force hulls by default)."""

    dims: Literal[3, 6] = 3
    """Hull dimension: 3 = force part (training, as the authors), 6 = full wrench hull (evaluation)."""
    mu: float = 0.9
    """Friction coefficient of the discretised cones (authors: 0.9)."""
    num_edges: int = 4
    """Edges per friction cone (authors: 4)."""
    unit_edges: bool = False
    """Normalise edge forces to unit length (False: |f| = sqrt(1 + mu^2), as the authors)."""
    char_length: float = 0.0
    """Torque divisor (m) for dims = 6; <= 0 uses the object's max |bounding-box coordinate| (authors)."""
    include_origin: bool = False
    """Add the zero wrench to every hull (False: hull of the edge wrenches only, as the authors)."""
    contact_threshold: float = 0.008
    """Object points within this distance (m) of the hand are contacts (the authors' 'padding', 8 mm)."""
    max_contacts: int = 64
    """Contacts kept per grasp, farthest-point subsampled (authors: 64); <= 0 keeps all."""
    num_object_points: int = 4096
    """Object surface samples searched for contacts (when contacts are not given)."""
    num_samples: int = 10000
    """Monte-Carlo (Sobol) samples per IoU estimate (authors: 10k)."""
    box: Literal["auto", "fixed", "batch"] = "auto"
    """Sampling box: 'fixed' [-R, R]^dims (membership cached in the descriptor), 'batch' (per minibatch); auto = fixed for 3-D."""
    seed: int = 0
    """Seed of the Sobol scrambling and of contact subsampling."""


@register("cost", "gwh", config=GWHCostConfig)
class GWHCost(OTCost):
    """1 - IoU of grasp wrench hulls, by membership-matrix Monte Carlo."""

    Config = GWHCostConfig

    def hulls(self, grasps: GraspBatch) -> list:
        """Per-grasp WrenchHull of dimension cfg.dims (given in the batch, or built from contacts)."""
        cfg = self.cfg
        if grasps.hulls is not None:
            return list(grasps.hulls)
        contacts = hand_contacts(grasps, cfg.contact_threshold, cfg.max_contacts, cfg.num_object_points, cfg.seed)
        L = cfg.char_length
        if L <= 0:
            mesh = getattr(grasps.obj, "mesh", None)
            L = characteristic_length(mesh) if mesh is not None else 1.0
        out = []
        for pts, nrm in contacts:
            if pts.shape[0] == 0:
                out.append(empty_hull(cfg.dims, "no contacts"))
                continue
            if nrm is None:
                raise ValueError("the gwh cost needs contact normals (GraspBatch.contact_normals)")
            if cfg.max_contacts > 0 and pts.shape[0] > cfg.max_contacts:
                pn, _ = resample([torch.cat([pts, nrm], -1)], cfg.max_contacts, "fps", cfg.seed)
                pts, nrm = pn[0, :, :3], pn[0, :, 3:]
            w = wrench_set(pts.double(), nrm.double(), cfg.mu, cfg.num_edges, L, unit=cfg.unit_edges)
            p = w[:, : cfg.dims].cpu().numpy()
            if cfg.include_origin:
                p = np.concatenate([p, np.zeros((1, cfg.dims))], 0)
            out.append(build_hull(p))
        return out

    def fixed_radius(self) -> float:
        """R with every hull inside [-R, R]^dims: |f| = sqrt(1 + mu^2) in 3-D; in 6-D the torque part
        |c x f| / L <= sqrt(3) |f| (c within the object's box, L its largest coordinate), so 2 |f| bounds all."""
        r = 1.0 if self.cfg.unit_edges else math.sqrt(1.0 + self.cfg.mu**2)
        return r if self.cfg.dims == 3 else 2.0 * r

    def uses_fixed_box(self) -> bool:
        """Whether membership rows are cached in the descriptor (box 'fixed', or 'auto' in 3-D)."""
        return self.cfg.box == "fixed" or (self.cfg.box == "auto" and self.cfg.dims == 3)

    def sample_points(self) -> torch.Tensor:
        """The (S, dims) Sobol points of the fixed box."""
        R = self.fixed_radius()
        lo = torch.full((self.cfg.dims,), -R, dtype=torch.float64)
        return sobol_points(self.cfg.num_samples, lo, -lo, seed=self.cfg.seed, dtype=torch.float64)

    def descriptor(self, grasps: GraspBatch) -> Descriptor:
        """{'halfspaces': (B, F, dims+1) rows [a, b] (a.x <= b), 'lo'/'hi': (B, dims) boxes, 'volume', 'valid'};
        with the fixed box also 'members' (B, ceil(S/8)) uint8 bit-packed membership and 'count' (B,)."""
        hulls = self.hulls(grasps)
        d = descriptor_from_hulls(hulls, self.cfg.dims)
        if self.uses_fixed_box():
            R = self.fixed_radius()
            v = d["valid"]
            inside = bool(((d["lo"][v] >= -R - 1e-9).all() & (d["hi"][v] <= R + 1e-9).all())) if bool(v.any()) else True
            if inside:
                pts = self.sample_points()
                m = membership_filtered(pts, d["halfspaces"], d["lo"], d["hi"], v)
                d["members"] = pack_bits(m)
                d["count"] = m.sum(1)
            else:
                warnings.warn(f"gwh: hulls extend beyond the fixed box [-{R:.3g}, {R:.3g}]^{self.cfg.dims}; "
                              "using per-minibatch boxes for them", RuntimeWarning, stacklevel=2)
        return d

    def pairwise(self, src: Descriptor, tgt: Descriptor) -> torch.Tensor:
        # The fixed-box path (training) is sync-free: no tensor is read on the host, so on CUDA the
        # whole matrix is queued kernels (tests run it on 'meta' tensors, which cannot be read).
        dev = src["halfspaces"].device
        vs, vt = src["valid"].bool().to(dev), tgt["valid"].bool().to(dev)
        S = self.cfg.num_samples
        if "members" in src and "members" in tgt and self.uses_fixed_box():
            ma = unpack_bits(src["members"].to(dev), S).to(torch.float32)
            mb = unpack_bits(tgt["members"].to(dev), S).to(torch.float32)
            inter = ma @ mb.T  # 0/1 inputs, float32 accumulation: exact counts (also under TF32)
            na, nb = ma.sum(1), mb.sum(1)
            union = na[:, None] + nb[None, :] - inter
            iou = torch.where(union > 0, inter / union.clamp_min(1), torch.zeros_like(inter))
        elif not bool(vs.any()) or not bool(vt.any()):
            return torch.ones(vs.shape[0], vt.shape[0], dtype=torch.float32, device=dev)
        else:
            hs_s = src["halfspaces"]
            hs_t = tgt["halfspaces"].to(dev, hs_s.dtype)
            lo = torch.cat([src["lo"].cpu()[vs.cpu()], tgt["lo"].cpu()[vt.cpu()]], 0).double().amin(0)
            hi = torch.cat([src["hi"].cpu()[vs.cpu()], tgt["hi"].cpu()[vt.cpu()]], 0).double().amax(0)
            iou = pairwise_iou_mc(hs_s, hs_t, num_samples=S, seed=self.cfg.seed, lo=lo, hi=hi).float()
        ok = vs[:, None] & vt[None, :]
        return torch.where(ok, 1.0 - iou, torch.ones_like(iou))


def membership_filtered(points: torch.Tensor, halfspaces: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor,
                        valid: torch.Tensor, facet_chunk: int = 32) -> torch.Tensor:
    """(S, D) points in each of G hulls (G, F, D+1) [a, b] (a.x <= b) -> (G, S) bool.

    The same halfspace test as :func:`g2g.grasp.iou.membership`, but only points inside the hull's
    bounding box [lo, hi] are tested, and facets are applied ``facet_chunk`` at a time to the points that
    are still inside (most points are rejected by the box or the first facets).
    """
    G, F, D1 = halfspaces.shape
    D = D1 - 1
    pts = points.to(halfspaces.dtype)
    out = torch.zeros(G, pts.shape[0], dtype=torch.bool, device=pts.device)
    lo = lo.to(pts)
    hi = hi.to(pts)
    for g in range(G):
        if not bool(valid[g]):
            continue
        idx = torch.nonzero(((pts >= lo[g]) & (pts <= hi[g])).all(1)).reshape(-1)
        rows = halfspaces[g]
        keep = rows[:, :D].abs().sum(1) > 0  # drop padding rows [0, ..., 0, 1]
        A, b = rows[keep, :D], rows[keep, D]
        for f0 in range(0, A.shape[0], facet_chunk):
            if idx.numel() == 0:
                break
            vals = pts[idx] @ A[f0:f0 + facet_chunk].T - b[f0:f0 + facet_chunk]
            idx = idx[(vals <= 0).all(1)]
        out[g, idx] = True
    return out


def pack_bits(m: torch.Tensor) -> torch.Tensor:
    """(G, S) bool -> (G, ceil(S/8)) uint8, big-endian within a byte (numpy.packbits order)."""
    G, S = m.shape
    pad = (-S) % 8
    if pad:
        m = torch.cat([m, m.new_zeros(G, pad)], 1)
    w = (2 ** torch.arange(7, -1, -1, device=m.device)).to(torch.uint8)
    return (m.view(G, -1, 8).to(torch.uint8) * w).sum(-1).to(torch.uint8)


def unpack_bits(p: torch.Tensor, S: int) -> torch.Tensor:
    """Inverse of :func:`pack_bits`: (G, ceil(S/8)) uint8 -> (G, S) bool."""
    shifts = torch.arange(7, -1, -1, device=p.device, dtype=torch.uint8)
    bits = (p[..., None] >> shifts) & 1
    return bits.reshape(p.shape[0], -1)[:, :S].bool()


def descriptor_from_hulls(hulls: list, dims: int, dtype: torch.dtype = torch.float32,
                          device: torch.device | str = "cpu") -> Descriptor:
    """The gwh descriptor of a list of WrenchHull (degenerate ones get valid = False)."""
    hs = halfspaces_to_padded(hulls, dims, dtype=dtype, device=device)
    valid = torch.as_tensor([not h.degenerate for h in hulls], dtype=torch.bool, device=device)
    lo = torch.as_tensor(np.stack([np.asarray(h.lo, dtype=np.float64).reshape(dims) if not h.degenerate
                                   else np.zeros(dims) for h in hulls]), dtype=torch.float64, device=device)
    hi = torch.as_tensor(np.stack([np.asarray(h.hi, dtype=np.float64).reshape(dims) if not h.degenerate
                                   else np.zeros(dims) for h in hulls]), dtype=torch.float64, device=device)
    vol = torch.as_tensor([float(h.volume) for h in hulls], dtype=torch.float64, device=device)
    return {"halfspaces": hs, "lo": lo, "hi": hi, "volume": vol, "valid": valid}
