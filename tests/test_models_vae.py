"""HandVAE: decode validity, the loss terms against direct computations, ablation switches, learning, FK speed."""

from __future__ import annotations

import time

import pytest
import torch

import g2g.hands as H
from g2g.geometry import make_transform, random_rotations, g_from_pose
from g2g.models.pointnet import PointNetConfig
from g2g.models.pvcnn import PVCNNConfig
from g2g.models.vae import HandVAE, VAEConfig, g_statistics

TINY_PVCNN = PVCNNConfig(name="pvcnn", channels=[8, 16], layers=[1, 1], resolutions=[8, 4], point_mlp=32, head=[16], pooled_blocks=[0])


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def tiny_cfg(**kw) -> VAEConfig:
    return VAEConfig(encoder=TINY_PVCNN, latent_dim=16, encoder_hidden=[64], decoder_hidden=[64, 32], **kw)


@pytest.fixture(scope="module")
def hand() -> H.HandModel:
    return H.load_hand("allegro")


def grasps(hand: H.HandModel, n: int, seed: int = 0) -> torch.Tensor:
    gen = torch.Generator().manual_seed(seed)
    R = random_rotations(n, gen, dtype=torch.float32)
    t = torch.randn(n, 3, generator=gen) * 0.05
    return g_from_pose(make_transform(R, t), hand.random_joints(n, gen))


def observe(hand: H.HandModel, g: torch.Tensor, n_points: int = 128) -> torch.Tensor:
    pts = hand.surface_points(g)
    idx = torch.randperm(pts.shape[1], generator=torch.Generator().manual_seed(0))[:n_points]
    return pts[:, idx].detach()


def test_decode_gives_valid_grasps(hand: H.HandModel) -> None:
    g = grasps(hand, 6)
    vae = HandVAE(tiny_cfg(), hand, *g_statistics(g))
    z = torch.randn(6, 16) * 5  # far out: raw joints beyond the limits
    out = vae.decode(z)
    assert out.shape == (6, hand.param_dim)
    R = torch.stack([out[:, 3:6], out[:, 6:9]], dim=-1)
    assert torch.allclose(R.transpose(1, 2) @ R, torch.eye(2).expand(6, 2, 2), atol=1e-5)
    assert bool(hand.joints_within_limits(out).all())
    mu, logvar = vae.encode(observe(hand, g))
    assert mu.shape == logvar.shape == (6, 16)


def test_loss_terms_match_direct_computation(hand: H.HandModel) -> None:
    g = grasps(hand, 4)
    pts = observe(hand, g)
    cfg = tiny_cfg()
    vae = HandVAE(cfg, hand, *g_statistics(g)).eval()
    with torch.no_grad():
        loss, m = vae.loss(pts, g)
        mu, logvar = vae.encode(pts)
        raw = vae.decode_raw(mu)
        # independent: float64 hand, explicit formulas
        h64 = H.load_hand("allegro", dtype=torch.float64)
        g_hat = (raw * vae.g_std + vae.g_mean).double()
        v_hat, v = h64.mesh_vertices(g_hat), h64.mesh_vertices(g.double())
        mesh = ((v_hat - v) * cfg.mesh_scale).pow(2).sum(-1).mean()
        param = ((raw - (g - vae.g_mean) / vae.g_std) ** 2).mean()
        kl = (0.5 * (mu**2 + logvar.exp() - 1 - logvar).sum(-1)).mean()
    assert torch.allclose(m["mesh"].double(), mesh, rtol=1e-4)
    assert torch.allclose(m["param"], param, rtol=1e-5)
    assert torch.allclose(m["kl"], kl, rtol=1e-5)
    assert torch.allclose(loss.double(), param.double() + cfg.alpha * mesh + cfg.beta * kl.double(), rtol=1e-4)
    assert torch.allclose(m["vertex_error_m"].double(), (v_hat - v).norm(dim=-1).mean(), rtol=1e-4)


def test_ablation_switches(hand: H.HandModel) -> None:
    g = grasps(hand, 4)
    pts = observe(hand, g)
    torch.manual_seed(0)
    vae = HandVAE(tiny_cfg(), hand, *g_statistics(g)).eval()
    with torch.no_grad():
        _, full = vae.loss(pts, g)
        vae.cfg.mesh_loss = False
        loss, m = vae.loss(pts, g)
        assert torch.allclose(loss, full["param"] + vae.cfg.beta * full["kl"])
        vae.cfg.mesh_loss, vae.cfg.param_loss = True, False
        loss, m = vae.loss(pts, g)
        assert torch.allclose(loss, vae.cfg.alpha * full["mesh"] + vae.cfg.beta * full["kl"])
    with pytest.raises(ValueError, match="both off"):
        HandVAE(tiny_cfg(param_loss=False, mesh_loss=False), hand)
    # without the mesh loss, training does not run FK: no mesh metric
    vae2 = HandVAE(tiny_cfg(mesh_loss=False), hand).train()
    assert "mesh" not in vae2.loss(pts, g)[1]


@pytest.mark.parametrize("encoder", [TINY_PVCNN, PointNetConfig(name="pointnet", channels=[16, 32])])
def test_vae_learns_a_few_grasps(hand: H.HandModel, encoder) -> None:
    torch.manual_seed(0)
    g = grasps(hand, 8, seed=3)
    pts = observe(hand, g)
    vae = HandVAE(VAEConfig(encoder=encoder, latent_dim=16, encoder_hidden=[64], decoder_hidden=[64, 64]), hand, *g_statistics(g))
    vae.eval()
    with torch.no_grad():
        before = vae.loss(pts, g)[1]
    opt = torch.optim.Adam(vae.parameters(), lr=3e-3)
    vae.train()
    for _ in range(150):
        loss, _ = vae.loss(pts, g)
        opt.zero_grad()
        loss.backward()
        opt.step()
    vae.eval()
    with torch.no_grad():
        after = vae.loss(pts, g)[1]
    assert after["param"] < 0.2 * before["param"], (before, after)
    assert after["vertex_error_m"] < 0.5 * before["vertex_error_m"], (before, after)


def test_moves_with_to_and_saves_only_its_weights(hand: H.HandModel) -> None:
    g = grasps(hand, 3)
    mean, std = g_statistics(g)
    vae = HandVAE(tiny_cfg(), hand, mean, std).eval()
    keys = set(vae.state_dict())
    assert {"g_mean", "g_std"} <= keys and not any(k.startswith("hand.") for k in keys)
    other = HandVAE(tiny_cfg(), hand).eval()
    other.load_state_dict(vae.state_dict())
    z = torch.randn(3, 16)
    assert torch.equal(other.decode(z), vae.decode(z))
    vae.double()
    assert vae.hand.dtype == torch.float64 and vae.decode(z.double()).dtype == torch.float64
    assert hand.dtype == torch.float32  # the caller's hand was copied, not moved


def test_batched_fk_loss_is_fast_on_cpu(hand: H.HandModel) -> None:
    """Mesh-vertex FK of a B=64 batch, forward and backward, takes well under a second of CPU."""
    g = grasps(hand, 64).requires_grad_(True)
    hand.mesh_vertices(g).sum().backward()  # warm-up
    t0 = time.process_time()
    for _ in range(3):
        hand.mesh_vertices(g).square().sum().backward()
    per_call = (time.process_time() - t0) / 3
    assert per_call < 1.0, per_call


def test_grasp_errors_against_an_independent_computation() -> None:
    """Parameter L2 and its standard error by numpy, the rotation error by scipy's rotation angle."""
    import numpy as np
    from scipy.spatial.transform import Rotation

    from g2g.geometry import matrix_to_rot6d
    from g2g.method.vae_stage import grasp_errors

    rng = np.random.default_rng(3)
    n, dof = 40, 16
    R1, R2 = Rotation.random(n, random_state=1), Rotation.random(n, random_state=2)
    t1, t2 = rng.normal(size=(n, 3)) * 0.05, rng.normal(size=(n, 3)) * 0.05
    q1, q2 = rng.uniform(-1, 1, size=(n, dof)), rng.uniform(-1, 1, size=(n, dof))
    g1 = np.concatenate([t1, matrix_to_rot6d(torch.as_tensor(R1.as_matrix())).numpy(), q1], 1)
    g2 = np.concatenate([t2, matrix_to_rot6d(torch.as_tensor(R2.as_matrix())).numpy(), q2], 1)
    e = grasp_errors(torch.as_tensor(g1), torch.as_tensor(g2))
    l2 = np.linalg.norm(g1 - g2, axis=1)
    assert e["n"] == n
    assert e["param_l2"] == pytest.approx(l2.mean(), rel=1e-12)
    assert e["param_l2_se"] == pytest.approx(l2.std(ddof=1) / np.sqrt(n), rel=1e-12)
    assert e["translation_m"] == pytest.approx(np.linalg.norm(t1 - t2, axis=1).mean(), rel=1e-12)
    assert e["rotation_rad"] == pytest.approx((R1.inv() * R2).magnitude().mean(), rel=1e-9)
    assert e["joints_rad"] == pytest.approx(np.abs(q1 - q2).mean(), rel=1e-12)
