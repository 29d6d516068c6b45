"""The DexGraspNet grasp energy, batched in torch, against g2g's HandModel / GraspObject contracts.

E = w_fc E_fc + w_dis E_dis + w_pen E_pen + w_spen E_spen + w_joints E_joints, with

* E_fc     = ||n^T G||^2, n the object normals at the k chosen contact points, G = [I; skew(p)]
             (net force and torque of unit normal forces; zero for force closure);
* E_dis    = sum_k |sdf(contact_k)|;
* E_pen    = sum over hand surface points of max(0, -sdf) (hand inside the object)
           + sum over object surface points of their depth inside the hand (DexGraspNet's term):
             the analytic SDF of the posed collision primitives (box, sphere, capsule, cylinder);
             links with mesh collisions fall back to the nearest hand surface point and its outward
             normal, max(0, -(o - h) . n_h) within ``pen_radius``;
* E_spen   = sum over keypoint pairs of different fingers of max(0, spen_threshold - d);
* E_joints = sum_j max(0, q_j - upper_j) + max(0, lower_j - q_j).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch

from g2g.data.config import SynthConfig
from g2g.hands.collision import read_collision_geometry

TERMS = ("fc", "dis", "pen", "spen", "joints")

#: Finger of each of the 21 MANO-order keypoints (0 = wrist).
KEYPOINT_FINGER = torch.tensor([0] + [1] * 4 + [2] * 4 + [3] * 4 + [4] * 4 + [5] * 4)


class HandPrimitives:
    """The hand's collision primitives as tensors, for a batched analytic SDF of the posed hand."""

    KINDS = {"box": 0, "sphere": 1, "capsule": 2, "cylinder": 3}

    def __init__(self, hand: Any, device: torch.device):
        geo = read_collision_geometry(hand.urdf_path)
        links, T, kind, size = [], [], [], []
        self.mesh_links: list[str] = []
        for name, lg in geo.items():
            for prim in lg.primitives:
                if prim.kind not in self.KINDS:
                    self.mesh_links.append(name)
                    continue
                links.append(name)
                T.append(torch.as_tensor(prim.T, dtype=torch.float32))
                kind.append(self.KINDS[prim.kind])
                sz = list(prim.size) + [0.0] * (3 - len(prim.size))
                size.append(sz)
        self.links = links
        self.unique_links = sorted(set(links))
        self.link_index = torch.tensor([self.unique_links.index(l) for l in links], device=device, dtype=torch.long)
        self.T = torch.stack(T).to(device) if T else torch.zeros(0, 4, 4, device=device)
        self.kind = torch.tensor(kind, device=device, dtype=torch.long)
        self.size = torch.tensor(size, device=device, dtype=torch.float32).reshape(-1, 3)

    def __len__(self) -> int:
        return len(self.links)

    def sdf(self, link_poses: dict[str, torch.Tensor], points: torch.Tensor) -> torch.Tensor:
        """Signed distance (B, P) of points (B, P, 3) to the union of the posed primitives."""
        Tl = torch.stack([link_poses[l] for l in self.unique_links], 1)  # (B, L, 4, 4)
        Tw = Tl[:, self.link_index] @ self.T  # (B, K, 4, 4)
        best = None
        for code in self.kind.unique().tolist():
            sel = torch.nonzero(self.kind == code).reshape(-1)
            T = Tw[:, sel]
            R, t = T[..., :3, :3], T[..., :3, 3]
            local = (points[:, None, :, :] - t[:, :, None, :]) @ R  # (B, k, P, 3) = R^T (p - t)
            a, b, c = (self.size[sel, i, None] for i in range(3))  # (k, 1)
            if code == 0:  # box
                q = local.abs() - 0.5 * torch.stack([a, b, c], -1)
                d = torch.sqrt((q.clamp_min(0) ** 2).sum(-1) + 1e-12) + q.max(-1).values.clamp_max(0)
            elif code == 1:  # sphere
                d = torch.sqrt((local**2).sum(-1) + 1e-12) - a
            elif code == 2:  # capsule along z, cylinder part of length b
                z = local[..., 2]
                zc = torch.maximum(torch.minimum(z, 0.5 * b), -0.5 * b)
                d = torch.sqrt((local[..., :2] ** 2).sum(-1) + (z - zc) ** 2 + 1e-12) - a
            else:  # cylinder along z
                dr = torch.sqrt((local[..., :2] ** 2).sum(-1) + 1e-12) - a
                dz = local[..., 2].abs() - 0.5 * b
                d = torch.maximum(dr, dz).clamp_max(0) + torch.sqrt(dr.clamp_min(0) ** 2 + dz.clamp_min(0) ** 2 + 1e-12)
            d = d.min(1).values
            best = d if best is None else torch.minimum(best, d)
        return best


@dataclass
class EnergyContext:
    """What the energy needs of one (hand, object), computed once."""

    object_points: torch.Tensor
    """(P, 3) object surface samples for the hand-penetration term."""
    hand_point_idx: torch.Tensor | None
    """Indices of the hand surface points used (None = all)."""
    spen_mask: torch.Tensor
    """(21, 21) float: keypoint pairs that count for self-penetration (each pair once)."""
    lower: torch.Tensor
    upper: torch.Tensor
    pen_radius: float = 0.015
    primitives: HandPrimitives | None = None
    local: dict[str, tuple[torch.Tensor, torch.Tensor]] | None = None
    """name -> (link-frame points (N,3), link index (N,)) for one-FK evaluation, when the hand exposes them."""
    spen_threshold: torch.Tensor | None = None
    """(21, 21) per-pair self-penetration distance: min(cfg.spen_threshold, 0.9 x open-hand distance)."""


def make_context(hand: Any, obj: Any, cfg: SynthConfig, device: torch.device, seed: int = 0) -> EnergyContext:
    pts, _ = obj.surface_samples(cfg.object_points, seed=seed)
    limits = hand.joint_limits.to(device=device, dtype=torch.float32)
    g0 = canonical_g(hand).to(device)[None]
    with torch.no_grad():
        n_surf = hand.surface_points(g0).shape[1]
        kp = hand.keypoints(g0)[0]
    idx = None
    if cfg.hand_points and n_surf > cfg.hand_points:
        gen = torch.Generator().manual_seed(seed)
        idx = torch.randperm(n_surf, generator=gen)[: cfg.hand_points].to(device)
    finger = KEYPOINT_FINGER.to(device)
    mask = (finger[:, None] != finger[None, :]) & (finger[:, None] > 0) & (finger[None, :] > 0)
    # hands with fewer fingers repeat keypoints: pairs that coincide in the open hand are left out
    d_open = torch.cdist(kp[None], kp[None])[0]
    mask &= d_open > 1e-4
    mask = torch.triu(mask, diagonal=1).float()
    thr = torch.minimum(torch.full_like(d_open, cfg.spen_threshold), 0.9 * d_open)
    local = None
    names = {"surface": ("surface_points_local", "surface_point_link"),
             "contacts": ("contact_candidates_local", "contact_candidate_link"),
             "keypoints": ("keypoints_local", "keypoint_link")}
    if all(hasattr(hand, a) and hasattr(hand, b) for a, b in names.values()) and hasattr(hand, "link_pose_tensor"):
        local = {k: (getattr(hand, a).to(device=device, dtype=torch.float32), getattr(hand, b).to(device))
                 for k, (a, b) in names.items()}
        if idx is not None:
            pts_l, link_l = local["surface"]
            local["surface"] = (pts_l[idx], link_l[idx])
        if hasattr(hand, "surface_normals_local"):
            normals = hand.surface_normals_local.to(device=device, dtype=torch.float32)
            local["surface_normals"] = (normals[idx] if idx is not None else normals, local["surface"][1])
    prims = None
    try:
        prims = HandPrimitives(hand, device)
        if len(prims) == 0 or prims.mesh_links:
            prims = None  # meshes in the collision model: use the surface-point approximation
    except (ImportError, FileNotFoundError, AttributeError, OSError):
        prims = None
    return EnergyContext(
        primitives=prims,
        object_points=torch.as_tensor(pts, dtype=torch.float32, device=device),
        hand_point_idx=idx,
        spen_mask=mask,
        spen_threshold=thr,
        local=local,
        lower=limits[:, 0],
        upper=limits[:, 1],
    )


def canonical_g(hand: Any, joints: torch.Tensor | None = None) -> torch.Tensor:
    """g (9+dof,) at the identity palm pose (open joints unless given)."""
    q = torch.as_tensor(hand.open_joints() if joints is None else joints, dtype=torch.float32).reshape(-1).cpu()
    return torch.cat([torch.zeros(3), torch.tensor([1.0, 0, 0, 0, 1.0, 0]), q])


def skew(p: torch.Tensor) -> torch.Tensor:
    """(..., 3) -> (..., 3, 3) cross-product matrices."""
    x, y, z = p.unbind(-1)
    o = torch.zeros_like(x)
    return torch.stack([o, -z, y, z, o, -x, -y, x, o], -1).reshape(p.shape + (3,))


def grasp_energy(hand: Any, obj: Any, g: torch.Tensor, contact_idx: torch.Tensor, ctx: EnergyContext, cfg: SynthConfig) -> dict[str, torch.Tensor]:
    """Energy terms (B,) and their weighted 'total' for grasps g (B, 9+dof) with contact indices (B, k)."""
    B = g.shape[0]
    if ctx.local is not None:  # one FK for every point set
        T = hand.link_pose_tensor(g).to(g.dtype)  # (B, L, 4, 4)

        def posed(name: str, normal: bool = False) -> torch.Tensor:
            local, link = ctx.local[name]
            R = T[:, link, :3, :3]
            out = (R @ local[None, :, :, None]).squeeze(-1)
            return out if normal else out + T[:, link, :3, 3]

        cand, surf, kp = posed("contacts"), posed("surface"), posed("keypoints")
        nrm = posed("surface_normals", normal=True) if ctx.primitives is None and "surface_normals" in ctx.local else None
        link_poses = {n: T[:, i] for i, n in enumerate(hand.link_names)} if ctx.primitives is not None else None
    else:
        cand = hand.contact_candidates(g)
        surf, nrm = hand.surface_points_and_normals(g) if hasattr(hand, "surface_points_and_normals") else (hand.surface_points(g), hand.surface_normals(g))
        if ctx.hand_point_idx is not None:
            surf, nrm = surf[:, ctx.hand_point_idx], nrm[:, ctx.hand_point_idx]
        kp = hand.keypoints(g)
        link_poses = hand.link_poses(g) if ctx.primitives is not None else None
    contacts = torch.gather(cand, 1, contact_idx[..., None].expand(-1, -1, 3))  # (B, k, 3)
    sdf_c, normal_c = obj.sdf_and_normal(contacts)
    e_dis = sdf_c.abs().sum(-1)
    # force closure: || sum_i [n_i ; p_i x n_i] ||^2 written as n^T [I ; skew(p)]
    G = torch.cat([torch.eye(3, device=g.device, dtype=g.dtype).expand(B, contacts.shape[1], 3, 3), skew(contacts)], -1)
    wrench = (normal_c[..., None, :] @ G).squeeze(-2).sum(1)  # (B, 6)
    e_fc = (wrench**2).sum(-1)

    e_pen_hand = torch.relu(-obj.sdf(surf)).sum(-1)
    obj_pts = ctx.object_points[None].expand(B, -1, -1)
    if ctx.primitives is not None:
        depth = torch.relu(-ctx.primitives.sdf(link_poses, obj_pts))
    else:
        d2 = torch.cdist(obj_pts, surf)  # (B, P, H)
        dmin, nn = d2.min(-1)
        h = torch.gather(surf, 1, nn[..., None].expand(-1, -1, 3))
        n_h = torch.gather(nrm, 1, nn[..., None].expand(-1, -1, 3))
        depth = torch.relu(-((obj_pts - h) * n_h).sum(-1)) * (dmin < ctx.pen_radius)
    e_pen = e_pen_hand + depth.sum(-1)

    diff = kp[:, :, None, :] - kp[:, None, :, :]
    dist = torch.sqrt((diff**2).sum(-1) + 1e-12)
    thr = ctx.spen_threshold if ctx.spen_threshold is not None else cfg.spen_threshold
    e_spen = (torch.relu(thr - dist) * ctx.spen_mask).sum((-1, -2))

    q = g[:, 9:]
    e_joints = (torch.relu(q - ctx.upper) + torch.relu(ctx.lower - q)).sum(-1)
    terms = {"fc": e_fc, "dis": e_dis, "pen": e_pen, "spen": e_spen, "joints": e_joints}
    terms["total"] = (
        cfg.w_fc * e_fc + cfg.w_dis * e_dis + cfg.w_pen * e_pen + cfg.w_spen * e_spen + cfg.w_joints * e_joints
    )
    return terms
