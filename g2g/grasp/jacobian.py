"""Grasp Jacobian J (6 x dof) and the manipulability descriptor m = max_j |J[:, j]| (6,).

Quasi-static contact model (object frame, COM at the origin, hand base fixed): joint
velocities qd move the hand's contact points with ``v_k = J_hand[k] qd`` (point
Jacobians, 3 x dof, base excluded). The object twist ``xi = [v; w]`` moves the object's
material point at p_k with ``v + w x p_k = G_k^T xi``, ``G_k = [I; skew(p_k)]``. Contacts
are kept along their normals n_k (``contact_model="normal"``): xi solves, in least squares,

    (N G^T) xi = N J_hand qd,    i.e.  J = pinv(N G^T) N J_hand,

row k of ``N G^T`` being ``[n_k; p_k x n_k]``. ``contact_model="sticking"`` matches all
three velocity components (``J = pinv(G^T) J_hand``). ``J`` maps qd (rad/s) to
``[v (m/s); w (rad/s)]``; ``angular_scale`` may multiply the w rows (e.g. by a length).

:func:`grasp_jacobian_warp` computes it with warp-lang: a kernel builds and
Cholesky-inverts the damped normal matrix ``H = (NG^T)^T (NG^T) + lam I``, a second
kernel maps qd -> xi, and ``wp.Tape`` differentiates xi w.r.t. qd (one backward pass per
twist component: J row by row). :func:`grasp_jacobian_analytic` is the independent
torch ``pinv`` version used to check it.

:func:`contact_point_jacobians` gives J_hand by forward-mode autodiff through the hand's
forward kinematics (``hand.link_pose_tensor``), one tangent per joint.

Well-posed default (:func:`grasp_jacobian_tsvd`, ``JacobianConfig.solver = "tsvd"``): the contact
matrix mixes units (force rows [n; p x n]: 1 and metres), and on round objects some twists are not
constrained by any normal (spinning a sphere or a cylinder about its axis: p x n has no component
there), so ``N G^T`` is rank-deficient up to tessellation noise (singular-value ratios ~1e-10) and
a damped inverse returns noise / damping in those directions. The TSVD solve (1) scales the angular
columns by a length L (default: the RMS distance of the grasp's contacts from the centre of mass),
making both kinds of twist m/s, (2) keeps only the singular values above ``rtol`` (1e-3) times the
largest and (3) maps back. Physically: J gives the least-squares object twist, in the metric
|v|^2 + L^2 |w|^2, that follows the contact normals' motion, and 0 in every twist direction that
the contacts do not constrain (within rtol). An optional Tikhonov ``damping`` (relative to the
largest squared singular value) changes m by at most damping / rtol^2 (0.1 % at the default 1e-9).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import torch
import torch.autograd.forward_ad as fwAD

from g2g.grasp.contacts import compute_contacts

__all__ = [
    "JacobianConfig",
    "contact_point_jacobians",
    "hand_contact_jacobians",
    "contact_rows",
    "grasp_jacobian_analytic",
    "grasp_jacobian_tsvd",
    "grasp_jacobian_warp",
    "grasp_jacobian",
    "max_effect",
    "manipulability",
]


@dataclass
class JacobianConfig:
    """Grasp Jacobian / manipulability options."""

    contact_model: Literal["normal", "sticking"] = "normal"
    """Velocity components matched at each contact: along the normal, or all three."""
    solver: Literal["tsvd", "warp"] = "tsvd"
    """'tsvd': scale-aware truncated SVD (well-posed on round objects; module docstring); 'warp': the damped normal-equation kernels differentiated with wp.Tape."""
    rtol: float = 1e-3
    """TSVD: singular values below rtol x the largest (of the length-scaled contact matrix) are dropped."""
    length_scale: float = 0.0
    """TSVD: length (m) that scales the angular twist columns; 0 = the RMS distance of the grasp's contacts from the centre of mass."""
    damping: float = 1e-9
    """Tikhonov damping: tsvd -- relative to the largest squared singular value (m moves < damping / rtol^2); warp -- of the normal matrix, relative to its mean eigenvalue (trace / 6)."""
    angular_scale: float = 1.0
    """Factor on the angular rows of J (1: rad/rad; a length in m gives m/rad)."""
    device: str = "cpu"
    """Warp device for the kernels ("cpu" or "cuda:0")."""


_WP = None


def _warp():
    """Import warp, initialise it quietly once, and load the kernels module."""
    global _WP
    if _WP is None:
        import warp as wp

        wp.config.quiet = True
        wp.init()
        from g2g.grasp import _warp_kernels as kernels  # heavy: warp

        _WP = (wp, kernels)
    return _WP


# ----------------------------------------------------------------------------- hand point Jacobians


def contact_point_jacobians(hand: Any, g: torch.Tensor, link_index: torch.Tensor, local_points: torch.Tensor) -> torch.Tensor:
    """Point Jacobians d p / d q (B, K, 3, dof) of points fixed on hand links, in the object frame.

    ``g`` (B, 9 + dof) grasps; ``link_index`` (B, K) or (K,) indices into
    ``hand.link_names``; ``local_points`` (B, K, 3) or (K, 3) in their link frames. The
    palm pose (first 9 entries of g) is held fixed. Forward-mode autodiff through
    ``hand.link_pose_tensor`` (one pass per joint); falls back to reverse mode.
    """
    g = torch.as_tensor(g)
    B = g.shape[0]
    dof = g.shape[1] - 9
    dtype = torch.float64
    g = g.detach().to(dtype)
    li = torch.as_tensor(link_index, device=g.device).long()
    if li.ndim == 1:
        li = li[None].expand(B, -1)
    lp = torch.as_tensor(local_points, device=g.device).to(dtype)
    if lp.ndim == 2:
        lp = lp[None].expand(B, -1, -1)
    K = li.shape[1]
    li = li.clamp_min(0)
    bi = torch.arange(B, device=g.device)[:, None].expand(B, K)

    def points_from_T(T: torch.Tensor) -> torch.Tensor:  # (B, L, 4, 4) -> (B, K, 3)
        Tk = T[bi, li]  # (B, K, 4, 4)
        return (Tk[..., :3, :3] @ lp[..., None]).squeeze(-1) + Tk[..., :3, 3]

    out = torch.zeros(B, K, 3, dof, dtype=dtype, device=g.device)
    if K == 0 or dof == 0 or B == 0:
        return out
    try:
        for j in range(dof):
            tangent = torch.zeros_like(g)
            tangent[:, 9 + j] = 1.0
            with fwAD.dual_level():
                gd = fwAD.make_dual(g, tangent)
                T = hand.link_pose_tensor(gd)
                dT = fwAD.unpack_dual(T).tangent
            if dT is None:
                continue  # no link depends on this joint
            dTk = dT[bi, li]
            out[..., j] = (dTk[..., :3, :3] @ lp[..., None]).squeeze(-1) + dTk[..., :3, 3]
        return out
    except (RuntimeError, NotImplementedError):
        pass
    gq = g.clone().requires_grad_(True)
    p = points_from_T(hand.link_pose_tensor(gq).to(dtype)).sum(0)  # (K, 3): grasps are independent
    for k in range(K):
        for c in range(3):
            (grad,) = torch.autograd.grad(p[k, c], gq, retain_graph=True, allow_unused=True)
            if grad is not None:
                out[:, k, c] = grad[:, 9:]
    return out


def hand_contact_jacobians(hand: Any, g: torch.Tensor, point_index: torch.Tensor, link_index: torch.Tensor | None = None) -> torch.Tensor:
    """Point Jacobians (B, K, 3, dof) of hand surface points ``point_index`` (B, K) (e.g. GraspContacts.point_index)."""
    idx = torch.as_tensor(point_index).long()
    local = hand.surface_points_local.to(torch.float64)[idx]  # (B, K, 3)
    if link_index is None:
        link_index = hand.surface_point_link[idx]
    return contact_point_jacobians(hand, g, link_index, local)


# ----------------------------------------------------------------------------- grasp Jacobian


def _directions(normals: torch.Tensor, contact_model: str) -> torch.Tensor:
    """(B, K, 3) normals -> (B, K, C, 3) constraint directions."""
    if contact_model == "normal":
        return torch.nn.functional.normalize(normals, dim=-1)[..., None, :]
    if contact_model == "sticking":
        eye = torch.eye(3, dtype=normals.dtype, device=normals.device)
        return eye.expand(*normals.shape[:-1], 3, 3)
    raise ValueError(f"unknown contact_model {contact_model!r}; allowed: 'normal', 'sticking'")


def contact_rows(points: torch.Tensor, normals: torch.Tensor, contact_model: str = "normal") -> torch.Tensor:
    """Rows of (D G^T): (B, K, C, 6) with row [d; p x d] per constraint direction d."""
    d = _directions(normals, contact_model)
    p = points[..., None, :].expand_as(d)
    return torch.cat([d, torch.cross(p, d, dim=-1)], dim=-1)


def grasp_jacobian_analytic(
    points: torch.Tensor,
    normals: torch.Tensor,
    J_hand: torch.Tensor,
    mask: torch.Tensor | None = None,
    contact_model: str = "normal",
    rcond: float = 1e-10,
) -> torch.Tensor:
    """J = pinv(D G^T) D J_hand in torch float64: (B, K, 3), (B, K, 3), (B, K, 3, dof) -> (B, 6, dof)."""
    _, _, A, R = _contact_system(points, normals, J_hand, mask, contact_model)
    return torch.linalg.pinv(A, rtol=rcond) @ R


def _contact_system(points: torch.Tensor, normals: torch.Tensor, J_hand: torch.Tensor, mask: torch.Tensor | None,
                    contact_model: str) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """The float64 contact constraints A xi = R q of both solvers: (points, valid (B, K), A (B, K*C, 6),
    R (B, K*C, dof)), rows of masked-out contacts zeroed."""
    pts = points.to(torch.float64)
    nrm = normals.to(torch.float64)
    B, K = pts.shape[:2]
    rows = contact_rows(pts, nrm, contact_model)  # (B, K, C, 6)
    rhs = _directions(nrm, contact_model) @ J_hand.to(torch.float64)  # (B, K, C, dof): d . (J_hand q)
    valid = torch.ones(B, K, dtype=torch.float64) if mask is None else mask.to(torch.float64)
    rows = rows * valid[..., None, None]
    rhs = rhs * valid[..., None, None]
    C = rows.shape[2]
    return pts, valid, rows.reshape(B, K * C, 6), rhs.reshape(B, K * C, -1)


def grasp_jacobian_tsvd(
    points: torch.Tensor,
    normals: torch.Tensor,
    J_hand: torch.Tensor,
    mask: torch.Tensor | None = None,
    contact_model: str = "normal",
    rtol: float = 1e-3,
    length_scale: float = 0.0,
    damping: float = 0.0,
) -> torch.Tensor:
    """J (B, 6, dof) by the scale-aware truncated SVD (module docstring); inputs as grasp_jacobian_analytic."""
    pts, valid, A, R = _contact_system(points, normals, J_hand, mask, contact_model)
    B = pts.shape[0]
    if length_scale > 0:
        L = torch.full((B,), float(length_scale), dtype=torch.float64)
    else:
        r2 = (pts.pow(2).sum(-1) * valid).sum(1) / valid.sum(1).clamp_min(1)
        L = r2.sqrt().clamp_min(1e-6)
    scale = torch.ones(B, 6, dtype=torch.float64)
    scale[:, 3:] = 1.0 / L[:, None]
    A = A * scale[:, None, :]  # columns for xi_s = [v; L w]
    U, S, Vh = torch.linalg.svd(A, full_matrices=False)  # S: (B, min(KC, 6))
    smax = S.amax(-1, keepdim=True)
    keep = (S > rtol * smax) & (smax > 0)
    inv = torch.where(keep, S / (S * S + damping * smax * smax).clamp_min(1e-300), torch.zeros_like(S))
    Xs = Vh.transpose(-1, -2) @ (inv[..., None] * (U.transpose(-1, -2) @ R))  # (B, 6, dof)
    return Xs * scale[..., None]  # w = (L w) / L


def grasp_jacobian_warp(
    points: torch.Tensor,
    normals: torch.Tensor,
    J_hand: torch.Tensor,
    mask: torch.Tensor | None = None,
    contact_model: str = "normal",
    damping: float = 1e-9,
    device: str = "cpu",
) -> torch.Tensor:
    """J (B, 6, dof) of the quasi-static contact model, by warp kernels differentiated with wp.Tape.

    Inputs as :func:`grasp_jacobian_analytic`. Grasps with no contacts get J = 0.
    """
    wp, kern = _warp()
    B, K = points.shape[:2]
    dof = J_hand.shape[-1]
    if B == 0:
        return torch.zeros(0, 6, dof, dtype=torch.float64)
    dirs = _directions(normals.to(torch.float64), contact_model).contiguous()
    if mask is None:
        mask = torch.ones(B, K, dtype=torch.bool)
    np_pts = points.detach().to(torch.float64).cpu().contiguous().numpy()
    np_dirs = dirs.detach().cpu().contiguous().numpy()
    np_mask = mask.detach().cpu().to(torch.int32).contiguous().numpy()
    np_jh = J_hand.detach().to(torch.float64).cpu().contiguous().numpy()
    w_pts = wp.array(np_pts, dtype=wp.float64, device=device)
    w_dirs = wp.array(np_dirs, dtype=wp.float64, device=device)
    w_mask = wp.array(np_mask, dtype=wp.int32, device=device)
    w_jh = wp.array(np_jh, dtype=wp.float64, device=device)
    hinv = wp.zeros(B, dtype=kern.mat66d, device=device)
    wp.launch(kern.normal_matrix_inverse, dim=B, inputs=[w_pts, w_dirs, w_mask, wp.float64(damping)], outputs=[hinv], device=device)
    qd = wp.zeros((B, dof), dtype=wp.float64, device=device, requires_grad=True)
    xi = wp.zeros(B, dtype=kern.vec6d, device=device, requires_grad=True)
    tape = wp.Tape()
    with tape:
        wp.launch(kern.object_twist, dim=B, inputs=[qd, w_jh, w_pts, w_dirs, w_mask, hinv], outputs=[xi], device=device)
    J = np.zeros((B, 6, dof))
    for i in range(6):
        seed = np.zeros((B, 6))
        seed[:, i] = 1.0
        tape.backward(grads={xi: wp.array(seed, dtype=kern.vec6d, device=device)})
        J[:, i, :] = qd.grad.numpy()
        tape.zero()
    J[np_mask.sum(1) == 0] = 0.0
    return torch.from_numpy(J)


def max_effect(J: torch.Tensor, angular_scale: float = 1.0) -> torch.Tensor:
    """m = max_j |J[..., :, j]| (..., 6): per twist component, the largest effect of any joint."""
    m = J.abs().amax(dim=-1) if J.shape[-1] > 0 else torch.zeros(J.shape[:-1], dtype=J.dtype)
    if angular_scale != 1.0:
        m = torch.cat([m[..., :3], m[..., 3:] * angular_scale], dim=-1)
    return m


def grasp_jacobian(hand: Any, g: torch.Tensor, contacts: Any, config: JacobianConfig | None = None) -> torch.Tensor:
    """J (B, 6, dof) of grasps g given their :class:`g2g.grasp.contacts.GraspContacts` (warp)."""
    cfg = config or JacobianConfig()
    jh = hand_contact_jacobians(hand, g, contacts.point_index, contacts.link_index)
    if cfg.solver == "tsvd":
        return grasp_jacobian_tsvd(contacts.hand_points, contacts.normals, jh, contacts.mask, cfg.contact_model,
                                   cfg.rtol, cfg.length_scale, cfg.damping)
    if cfg.solver != "warp":
        raise ValueError(f"JacobianConfig.solver: unknown {cfg.solver!r}; allowed: 'tsvd', 'warp'")
    return grasp_jacobian_warp(
        contacts.hand_points, contacts.normals, jh, contacts.mask, cfg.contact_model, cfg.damping, cfg.device
    )


def manipulability(
    hand: Any, obj: Any, g: torch.Tensor, config: JacobianConfig | None = None, contact_config: Any = None, contacts: Any = None
) -> torch.Tensor:
    """The paper's descriptor m = max_j |J_j| (B, 6) of grasps g (B, 9 + dof) of ``hand`` on ``obj``.

    Contacts come from :func:`g2g.grasp.contacts.compute_contacts` (``contact_config``)
    unless given. Grasps without contacts get m = 0.
    """
    cfg = config or JacobianConfig()
    if contacts is None:
        contacts = compute_contacts(hand, obj, g, contact_config)
    return max_effect(grasp_jacobian(hand, g, contacts, cfg), cfg.angular_scale)
