"""2-D toy: [SF]²M with exact minibatch OT (g2g.ot) moves one Gaussian mixture onto another and keeps the OT
pairing; independent couplings reach the marginal but not the pairing; untrained nets reach neither. The diffusion
baseline learns the target mixture from noise.

Source modes (0, ±1); target modes (3, 1) and (-3, -1). Squared-Euclidean OT sends the top source mode to (3, 1)
(cost 9 against 13), the bottom one to (-3, -1). Under the independent coupling half of each source mode's pairs
go to each target mode, and the learned transport splits each mode about evenly (measured ≈ 0.5).
"""

from __future__ import annotations

import pytest
import torch
from torch import nn

from g2g.bridge import sf2m
from g2g.bridge.diffusion import DiffusionConfig, GaussianDiffusion
from g2g.bridge.samplers import EulerMaruyama, EulerMaruyamaConfig, ODEHeun, SamplerConfig
from g2g.ot import OTConfig, ot_plan, sample_pairs, uniform_plan

SRC = torch.tensor([[0.0, 1.0], [0.0, -1.0]])
TGT = torch.tensor([[3.0, 1.0], [-3.0, -1.0]])  # TGT[k] is the OT partner of SRC[k]
STD = 0.15
SIGMA = 0.2
TRAIN_STEPS = 500
BATCH = 128


pytestmark = pytest.mark.usefixtures("one_torch_thread")  # tiny tensors (conftest.py)


def draw(centres: torch.Tensor, n: int, g: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """n points of the equal-weight mixture around ``centres``, and each point's mode index."""
    k = torch.randint(0, centres.shape[0], (n,), generator=g)
    return centres[k] + STD * torch.randn(n, 2, generator=g), k


def mlp() -> nn.Module:
    return nn.Sequential(nn.Linear(3, 64), nn.SiLU(), nn.Linear(64, 64), nn.SiLU(), nn.Linear(64, 2))


def as_fn(net: nn.Module):
    return lambda t, z: net(torch.cat([z, t[:, None]], 1))


def mmd(x: torch.Tensor, y: torch.Tensor) -> float:
    """Biased MMD² with a sum of RBF kernels (bandwidths 0.25, 1, 4)."""
    xy = torch.cat([x, y])
    d2 = torch.cdist(xy, xy) ** 2
    k = sum(torch.exp(-d2 / (2 * h * h)) for h in (0.25, 1.0, 4.0))
    n = x.shape[0]
    return float(k[:n, :n].mean() + k[n:, n:].mean() - 2 * k[:n, n:].mean())


def train_bridge(coupling: str, seed: int = 0) -> tuple[nn.Module, nn.Module]:
    torch.manual_seed(seed)
    g = torch.Generator().manual_seed(seed)
    v, s = mlp(), mlp()
    opt = torch.optim.Adam([*v.parameters(), *s.parameters()], lr=3e-3)
    ot_cfg = OTConfig(method="exact")
    for _ in range(TRAIN_STEPS):
        z0, _ = draw(SRC, BATCH, g)
        z1, _ = draw(TGT, BATCH, g)
        plan = ot_plan(torch.cdist(z0, z1) ** 2, ot_cfg)[0] if coupling == "ot" else uniform_plan(BATCH, BATCH)
        i, j = sample_pairs(plan, BATCH, generator=g)
        t, zt, u, eps, lam = sf2m.sf2m_targets(z0[i], z1[j], SIGMA, g)
        x = torch.cat([zt, t[:, None]], 1)
        loss, _ = sf2m.sf2m_loss(v(x), s(x), u, eps, lam)
        opt.zero_grad()
        loss.backward()
        opt.step()
    return v, s


@pytest.fixture(scope="module")
def evaluation():
    g = torch.Generator().manual_seed(123)
    z0, mode = draw(SRC, 1000, g)
    ref, _ = draw(TGT, 1000, g)
    return z0, mode, ref, mmd(z0, ref)


def transport(v: nn.Module, s: nn.Module, z0: torch.Tensor) -> dict[str, torch.Tensor]:
    em = EulerMaruyama(EulerMaruyamaConfig(steps=100))
    heun = ODEHeun(SamplerConfig(steps=50))
    return {
        "euler_maruyama": em.sample(as_fn(v), as_fn(s), z0, SIGMA, generator=torch.Generator().manual_seed(7))[0],
        "ode_heun": heun.sample(as_fn(v), None, z0, SIGMA)[0],
    }


def pairing(z1: torch.Tensor, mode: torch.Tensor) -> float:
    """Fraction of samples that end nearest the OT partner of the mode they started in."""
    return float((torch.cdist(z1, TGT).argmin(1) == mode).float().mean())


@pytest.fixture(scope="module")
def ot_samples(evaluation):
    return transport(*train_bridge("ot"), evaluation[0])


def test_ot_bridge_reaches_the_target_and_follows_the_ot_pairing(ot_samples, evaluation) -> None:
    _, mode, ref, identity = evaluation
    for name, z1 in ot_samples.items():
        assert mmd(z1, ref) < 0.15 * identity, name  # measured 0.05 x identity (MMD² 0.09 vs 1.76)
        assert pairing(z1, mode) > 0.9, name  # measured 0.98


def test_untrained_nets_do_not_reach_the_target(evaluation) -> None:
    z0, _, ref, identity = evaluation
    torch.manual_seed(0)
    for name, z1 in transport(mlp(), mlp(), z0).items():
        assert mmd(z1, ref) > 0.5 * identity, name  # they barely move: 0.92-1.0 x identity


def test_independent_couplings_reach_the_marginal_but_lose_the_pairing(evaluation) -> None:
    z0, mode, ref, identity = evaluation
    for name, z1 in transport(*train_bridge("independent"), z0).items():
        assert mmd(z1, ref) < 0.3 * identity, name  # measured 0.10 x identity
        assert pairing(z1, mode) < 0.75, name  # measured 0.48: each source mode splits


def test_diffusion_learns_the_target_mixture_from_noise(evaluation) -> None:
    _, _, ref, _ = evaluation
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(0)
    diffusion = GaussianDiffusion(DiffusionConfig())
    net = mlp()
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    for _ in range(TRAIN_STEPS):
        loss, _ = diffusion.loss(as_fn(net), draw(TGT, BATCH, g)[0], g)
        opt.zero_grad()
        loss.backward()
        opt.step()
    noise = mmd(torch.randn(1000, 2, generator=torch.Generator().manual_seed(1)), ref)

    def sample(sampler: str, steps: int, model: nn.Module = net) -> float:
        diffusion.cfg.sampler = sampler
        x, _ = diffusion.sample(as_fn(model), (1000, 2), torch.Generator().manual_seed(5), steps=steps)
        return mmd(x, ref)

    assert sample("ddim", 100) < 0.15 * noise  # measured 0.07 x noise
    assert sample("ddpm", 100) < 0.15 * noise  # 0.02 x noise
    assert sample("ddim", 10) < 0.3 * noise  # 10 steps still land on the mixture here (0.05 x noise)
    assert sample("ddim", 100, mlp()) > 0.5 * noise  # untrained control
