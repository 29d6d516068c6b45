"""Grasp Jacobian: warp kernels vs the analytic pinv relation; point Jacobians on a tiny chain."""

import math

import pytest
import torch

from g2g.geometry import pose_from_g
from g2g.grasp.jacobian import (
    contact_point_jacobians,
    contact_rows,
    grasp_jacobian_analytic,
    grasp_jacobian_warp,
    max_effect,
)

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")  # pytorch_kinematics' torch.jit.script


def _box_contacts(k=12, half=(0.05, 0.04, 0.03), seed=0):
    """k random points on the faces of a box (COM at the origin) with the faces' outward normals.

    (On a sphere the normals are radial, p x n = 0, and rotations are unconstrained.)
    """
    g = torch.Generator().manual_seed(seed)
    h = torch.tensor(half, dtype=torch.float64)
    face = torch.arange(k) % 6
    axis, sign = face // 2, (face % 2) * 2 - 1
    p = (torch.rand(k, 3, generator=g, dtype=torch.float64) * 2 - 1) * h
    p[torch.arange(k), axis] = sign * h[axis]
    n = torch.zeros(k, 3, dtype=torch.float64)
    n[torch.arange(k), axis] = sign.double()
    return p[None], n[None]


def _skew(p):
    x, y, z = p.unbind(-1)
    o = torch.zeros_like(x)
    return torch.stack([o, -z, y, z, o, -x, -y, x, o], -1).reshape(*p.shape, 3)


def test_warp_matches_analytic_pinv():
    torch.manual_seed(0)
    p, n = _box_contacts(16)
    jh = torch.randn(1, 16, 3, 7, dtype=torch.float64) * 0.05
    Jw = grasp_jacobian_warp(p, n, jh, damping=1e-12)
    Ja = grasp_jacobian_analytic(p, n, jh)
    # independent check of the analytic side: pinv(N G^T) N J_hand with G_k = [I; skew(p_k)]
    Gt = torch.cat([torch.eye(3, dtype=torch.float64).expand(16, 3, 3), -_skew(p[0])], dim=-1)  # (K, 3, 6)
    NGt = (n[0, :, None, :] @ Gt).squeeze(1)  # (K, 6)
    NJ = (n[0, :, None, :] @ jh[0]).squeeze(1)  # (K, 7)
    Jref = torch.linalg.pinv(NGt) @ NJ
    assert torch.allclose(Ja[0], Jref, atol=1e-10)
    assert torch.allclose(Jw, Ja, rtol=1e-6, atol=1e-8 * float(Ja.abs().max()))


def test_warp_damped_solution_exact_and_sticking_model():
    torch.manual_seed(1)
    B, K, D = 3, 5, 4
    p = torch.randn(B, K, 3, dtype=torch.float64) * 0.05
    n = torch.nn.functional.normalize(torch.randn(B, K, 3, dtype=torch.float64), dim=-1)
    jh = torch.randn(B, K, 3, D, dtype=torch.float64)
    mask = torch.ones(B, K, dtype=torch.bool)
    mask[1, 3:] = False
    mask[2] = False
    lam = 1e-6
    Jw = grasp_jacobian_warp(p, n, jh, mask, damping=lam)
    # same damped least squares in torch: (A^T A + lam tr/6 I)^-1 A^T D J_hand (fewer than 6 rows: rank-deficient)
    for b in range(2):
        m = mask[b]
        A = contact_rows(p[b, m], n[b, m])[:, 0]  # (k, 6)
        R = (n[b, m][:, None, :] @ jh[b, m]).squeeze(1)
        H = A.T @ A
        H = H + lam * torch.trace(H) / 6 * torch.eye(6, dtype=torch.float64)
        assert torch.allclose(Jw[b], torch.linalg.solve(H, A.T @ R), atol=1e-9)
    assert torch.all(Jw[2] == 0)  # no contacts
    # sticking contacts: J = pinv(G^T) J_hand
    Js = grasp_jacobian_warp(p[:1], n[:1], jh[:1], contact_model="sticking", damping=1e-13)
    Gt = torch.cat([torch.eye(3, dtype=torch.float64).expand(K, 3, 3), -_skew(p[0])], dim=-1).reshape(3 * K, 6)
    assert torch.allclose(Js[0], torch.linalg.pinv(Gt) @ jh[0].reshape(3 * K, D), atol=1e-8)


def test_hand_computed_translation_and_rotation():
    p, n = _box_contacts(20)
    K = p.shape[1]
    # joint 0-2 move every contact point along x, y, z; joint 3 rotates all of them about z
    jh = torch.zeros(1, K, 3, 4, dtype=torch.float64)
    jh[0, :, :, :3] = torch.eye(3, dtype=torch.float64)
    jh[0, :, :, 3] = torch.cross(torch.tensor([0, 0, 1.0], dtype=torch.float64).expand(K, 3), p[0], dim=-1)
    J = grasp_jacobian_warp(p, n, jh)
    expect = torch.zeros(6, 4, dtype=torch.float64)
    expect[:3, :3] = torch.eye(3)
    expect[5, 3] = 1.0
    assert torch.allclose(J[0], expect, atol=1e-6)
    m = max_effect(J)
    assert torch.allclose(m[0], torch.tensor([1.0, 1, 1, 0, 0, 1], dtype=torch.float64), atol=1e-6)
    assert torch.allclose(max_effect(J, angular_scale=0.1)[0, 3:], torch.tensor([0, 0, 0.1], dtype=torch.float64), atol=1e-6)


URDF = """<?xml version="1.0"?>
<robot name="two_link">
  <link name="base"/>
  <link name="l1"/>
  <link name="l2"/>
  <joint name="j1" type="revolute">
    <parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/>
  </joint>
  <joint name="j2" type="revolute">
    <parent link="l1"/><child link="l2"/>
    <origin xyz="0.1 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/>
  </joint>
</robot>
"""


class _TinyHand:
    """A two-link planar arm behind the HandModel interface the Jacobian code uses."""

    def __init__(self):
        import pytorch_kinematics as pk

        self.chain = pk.build_chain_from_urdf(URDF).to(dtype=torch.float64)
        self.link_names = [self.chain.idx_to_frame[i] for i in range(len(self.chain.idx_to_frame))]

    def link_pose_tensor(self, g):
        root = pose_from_g(g[:, :9])
        local = self.chain.forward_kinematics_tensor(g[:, 9:]).permute(1, 0, 2, 3)
        return root[:, None] @ local


def test_contact_point_jacobians_tiny_chain():
    hand = _TinyHand()
    q1, q2 = 0.3, -0.7
    g = torch.tensor([[0.0, 0, 0, 1, 0, 0, 0, 1, 0, q1, q2]], dtype=torch.float64)  # identity palm pose
    l2 = hand.link_names.index("l2")
    l1 = hand.link_names.index("l1")
    local = torch.tensor([[0.05, 0.0, 0.0], [0.04, 0.0, 0.0]], dtype=torch.float64)
    J = contact_point_jacobians(hand, g, torch.tensor([l2, l1]), local)
    s1, c1, s12, c12 = math.sin(q1), math.cos(q1), math.sin(q1 + q2), math.cos(q1 + q2)
    tip = torch.tensor([[-0.1 * s1 - 0.05 * s12, -0.05 * s12], [0.1 * c1 + 0.05 * c12, 0.05 * c12], [0, 0]], dtype=torch.float64)
    mid = torch.tensor([[-0.04 * s1, 0], [0.04 * c1, 0], [0, 0]], dtype=torch.float64)
    assert J.shape == (1, 2, 3, 2)
    assert torch.allclose(J[0, 0], tip, atol=1e-12)
    assert torch.allclose(J[0, 1], mid, atol=1e-12)
    # a rotated, shifted palm rotates the Jacobian columns (object frame) and ignores the shift
    R = torch.tensor([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]], dtype=torch.float64)
    g2 = g.clone()
    g2[0, :3] = torch.tensor([0.3, 0.2, 0.1])
    g2[0, 3:9] = torch.cat([R[:, 0], R[:, 1]])
    J2 = contact_point_jacobians(hand, g2, torch.tensor([l2, l1]), local)
    assert torch.allclose(J2[0, 0], R @ tip, atol=1e-12)


def test_tiny_chain_object_jacobian_end_to_end():
    """Tip of the arm pushing a contact along its normal moves the object by the tip's normal velocity."""
    hand = _TinyHand()
    g = torch.tensor([[0.0, 0, 0, 1, 0, 0, 0, 1, 0, 0.0, 0.0]], dtype=torch.float64)
    l2 = hand.link_names.index("l2")
    local = torch.tensor([[0.05, 0.0, 0.0]], dtype=torch.float64)
    jh = contact_point_jacobians(hand, g, torch.tensor([l2]), local)  # tip at (0.15, 0, 0)
    # one contact at the tip with the object's outward normal -y: both joints push along +y
    p = torch.tensor([[[0.15, 0.0, 0.0]]], dtype=torch.float64)
    n = torch.tensor([[[0.0, -1.0, 0.0]]], dtype=torch.float64)
    Jw = grasp_jacobian_warp(p, n, jh, damping=1e-9)
    Ja = grasp_jacobian_analytic(p, n, jh)
    assert torch.allclose(Jw, Ja, atol=1e-6)
    # min-norm twist with n.(v + w x p) = tip velocity along n = -[0.15, 0.05]
    row = contact_rows(p, n)[0, 0, 0]
    expect = row[:, None] * torch.tensor([[-0.15, -0.05]], dtype=torch.float64) / row.dot(row)
    assert torch.allclose(Ja[0], expect, atol=1e-12)
