"""Well-posed grasp Jacobian (scale-aware truncated SVD) on boxes, cylinders and spheres.

* independent check: finite differences of the quasi-static model -- move the hand's contact points
  by a small joint step, find (Gauss-Newton on the object's SDF, finite-differenced in the object's
  pose, same truncation) the small object motion that keeps every contact gap as it was, divide by
  the step;
* m does not depend on the damping constant (< 1 % from 0 to 1e-9) and is finite on round objects,
  where the unconstrained spins get exactly 0.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from g2g.grasp.jacobian import grasp_jacobian_tsvd, max_effect


def box_sdf(p, h=(0.05, 0.035, 0.025)):
    q = p.abs() - torch.tensor(h, dtype=p.dtype)
    return torch.clamp(q, min=0).norm(dim=-1) + torch.clamp(q.amax(-1), max=0)


def cyl_sdf(p, r=0.03, half=0.06):  # axis x
    dr = torch.sqrt(p[..., 1] ** 2 + p[..., 2] ** 2) - r
    dx = p[..., 0].abs() - half
    return torch.clamp(torch.maximum(dr, dx), max=0) + torch.sqrt(torch.clamp(dr, min=0) ** 2 + torch.clamp(dx, min=0) ** 2)


def sphere_sdf(p, r=0.04):
    return p.norm(dim=-1) - r


def _contacts(kind: str, k: int, seed: int):
    """k surface points with outward normals (away from edges), float64."""
    rng = np.random.default_rng(seed)
    if kind == "sphere":
        n = rng.normal(size=(k, 3))
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        return 0.04 * n, n
    if kind == "cylinder":
        th = rng.uniform(0, 2 * math.pi, k)
        n = np.stack([np.zeros(k), np.cos(th), np.sin(th)], 1)
        p = 0.03 * n
        p[:, 0] = rng.uniform(-0.045, 0.045, k)
        return p, n
    h = np.array([0.05, 0.035, 0.025])
    face = np.arange(k) % 6
    ax, sg = face // 2, np.where(face % 2, 1.0, -1.0)
    p = rng.uniform(-0.7, 0.7, (k, 3)) * h
    p[np.arange(k), ax] = sg * h[ax]
    n = np.zeros((k, 3))
    n[np.arange(k), ax] = sg
    return p, n


SDF = {"box": box_sdf, "cylinder": cyl_sdf, "sphere": sphere_sdf}


def _rotvec(w):
    th = np.linalg.norm(w)
    if th < 1e-15:
        return np.eye(3)
    k = w / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * K @ K


def _fd_jacobian(sdf, p, jh, rtol=1e-3, eps=1e-6, h=1e-6):
    """Quasi-static model by finite differences: J[:, j] = (object twist keeping the gaps) / eps."""
    L = math.sqrt((p ** 2).sum(1).mean())

    def gaps(xi_s, pts):  # object moved by xi_s = [v, L w]: hand points seen in the moved object frame
        v, w = xi_s[:3], xi_s[3:] / L
        Rm = _rotvec(w)
        local = (pts - v) @ Rm  # R^T (x - v), row vectors
        return sdf(torch.tensor(local)).numpy()

    D = np.zeros((len(p), 6))
    for i in range(6):
        e = np.zeros(6)
        e[i] = h
        D[:, i] = (gaps(e, p) - gaps(-e, p)) / (2 * h)
    U, S, Vt = np.linalg.svd(D, full_matrices=False)
    keep = S > rtol * S.max()
    pinv = (Vt[keep].T / S[keep]) @ U[:, keep].T
    J = np.zeros((6, jh.shape[-1]))
    for j in range(jh.shape[-1]):
        moved = p + eps * jh[:, :, j]
        xi_s = -pinv @ gaps(np.zeros(6), moved)  # one Gauss-Newton step from the unmoved object
        J[:, j] = np.concatenate([xi_s[:3], xi_s[3:] / L]) / eps
    return J


@pytest.mark.parametrize("kind", ["box", "cylinder", "sphere"])
def test_tsvd_matches_finite_differences_of_the_quasi_static_model(kind):
    for seed in range(3):
        p, n = _contacts(kind, 8, seed)
        jh = np.random.default_rng(10 + seed).normal(size=(8, 3, 5)) * 0.05
        J = grasp_jacobian_tsvd(torch.tensor(p)[None], torch.tensor(n)[None], torch.tensor(jh)[None])[0].numpy()
        Jfd = _fd_jacobian(SDF[kind], p, jh)
        assert np.abs(J - Jfd).max() < 1e-3 * np.abs(J).max(), (kind, seed)


@pytest.mark.parametrize("kind", ["box", "cylinder", "sphere"])
def test_m_is_finite_and_independent_of_damping(kind):
    p, n = _contacts(kind, 10, 1)
    p = p + np.random.default_rng(0).normal(size=p.shape) * 1e-9  # tessellation-like noise
    jh = torch.tensor(np.random.default_rng(5).normal(size=(1, 10, 3, 6)) * 0.05)
    P, N = torch.tensor(p)[None], torch.tensor(n)[None]
    ms = [max_effect(grasp_jacobian_tsvd(P, N, jh, damping=d)) for d in (0.0, 1e-12, 1e-9)]
    for m in ms:
        assert torch.isfinite(m).all()
        assert torch.allclose(m, ms[0], rtol=1e-2, atol=1e-12)
    m = ms[0][0]
    if kind == "sphere":  # no normal constrains a rotation: no spin
        assert m[3:].abs().max() < 1e-5 * m[:3].min()  # noise level only (was noise / damping)
    if kind == "cylinder":  # spin about the axis (x) is unconstrained
        assert m[3] < 1e-5 * m[4:].min()  # noise-level leak of the perturbed normals only
    if kind == "box":
        assert m.min() > 0
