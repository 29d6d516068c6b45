"""Samplers against closed forms: exact integrals, convergence orders, and a Gaussian path whose SDE is known."""

from __future__ import annotations

import math

import pytest
import torch

from g2g import registry
from g2g.bridge.samplers import EulerMaruyamaConfig, SamplerConfig
from g2g.config import make_component_config


pytestmark = pytest.mark.usefixtures("one_torch_thread")  # tiny tensors (conftest.py)


def _sampler(name: str, **fields):
    cfg = make_component_config("sampler", name)
    for k, v in fields.items():
        setattr(cfg, k, v)
    return registry.build("sampler", cfg)


def test_registered_with_documented_steps() -> None:
    assert {"euler_maruyama", "ode_euler", "ode_heun"} <= set(registry.names("sampler"))
    assert isinstance(make_component_config("sampler", "euler_maruyama"), EulerMaruyamaConfig)
    assert make_component_config("sampler", "ode_heun").steps == 100
    with pytest.raises(ValueError, match="steps"):
        SamplerConfig(steps=0)


def test_ode_integrals_exact_where_the_scheme_is() -> None:
    z0 = torch.zeros(3, 2, dtype=torch.float64)
    c = torch.tensor([1.0, -2.0], dtype=torch.float64)
    const = lambda t, z: c.expand_as(z)  # noqa: E731
    linear = lambda t, z: t[:, None] * c  # noqa: E731
    for name in ("ode_euler", "ode_heun"):
        z1, _ = _sampler(name, steps=7).sample(const, None, z0, 0.1)
        torch.testing.assert_close(z1, z0 + c)
    heun, _ = _sampler("ode_heun", steps=7).sample(linear, None, z0, 0.1)
    euler, _ = _sampler("ode_euler", steps=7).sample(linear, None, z0, 0.1)
    torch.testing.assert_close(heun, (z0 + c / 2))  # trapezoid is exact on linear integrands
    torch.testing.assert_close(euler, z0 + c * 6 / 14)  # left Riemann sum: (S-1)/(2S)


def test_convergence_orders() -> None:
    """dz = -z dt: Euler error halves when steps double, Heun's quarters."""
    z0 = torch.ones(1, 1, dtype=torch.float64)
    decay = lambda t, z: -z  # noqa: E731
    exact = math.exp(-1.0)
    for name, order in (("ode_euler", 1), ("ode_heun", 2)):
        e = [abs(float(_sampler(name, steps=n).sample(decay, None, z0, 0.0)[0]) - exact) for n in (20, 40)]
        assert e[0] / e[1] == pytest.approx(2**order, rel=0.1)


def test_euler_maruyama_noise_scale_determinism_and_trajectory() -> None:
    z0 = torch.zeros(10000, 2)
    zero = lambda t, z: torch.zeros_like(z)  # noqa: E731
    em = _sampler("euler_maruyama", steps=10)
    z1, traj = em.sample(zero, zero, z0, 0.5, generator=torch.Generator().manual_seed(0), trajectory=True)
    assert traj is not None and traj.shape == (11, 10000, 2)
    assert torch.equal(traj[0], z0) and torch.equal(traj[-1], z1)
    assert float(z1.var()) == pytest.approx(0.25, rel=0.03)  # Brownian motion: Var = sigma^2 t
    again, none = em.sample(zero, zero, z0, 0.5, generator=torch.Generator().manual_seed(0))
    assert none is None and torch.equal(again, z1)
    other, _ = em.sample(zero, zero, z0, 0.5, generator=torch.Generator().manual_seed(1))
    assert not torch.equal(other, z1)
    quiet = _sampler("euler_maruyama", steps=10, noise_last_step=False)
    zq, tq = quiet.sample(zero, zero, z0, 0.5, generator=torch.Generator().manual_seed(0), trajectory=True)
    assert torch.equal(zq, tq[-2]) and float(zq.var()) == pytest.approx(0.25 * 0.9, rel=0.03)
    with pytest.raises(ValueError, match="s_fn"):
        em.sample(zero, None, z0, 0.5)
    with pytest.raises(ValueError, match="shape"):
        em.sample(lambda t, z: z[:, :1], zero, z0, 0.5)
    assert em.sample(zero, zero, z0[:4], 0.5, steps=3, trajectory=True)[1].shape == (4, 4, 2)


def _gaussian_path(a: float, b: float, m: float, sigma: float):
    """Independent coupling N(0, a²) -> N(m, b²) under the Brownian bridge: every marginal is Gaussian,
    mean t m and variance (1-t)² a² + t² b² + σ² t(1-t), so its flow and scaled score are closed forms."""

    def var(t):
        return (1 - t) ** 2 * a * a + t * t * b * b + sigma**2 * t * (1 - t)

    def dvar(t):
        return -2 * (1 - t) * a * a + 2 * t * b * b + sigma**2 * (1 - 2 * t)

    def v(t, z):
        t = t[:, None]
        return m + dvar(t) / (2 * var(t)) * (z - t * m)

    def s(t, z):
        t = t[:, None]
        return -(sigma**2) / 2 * (z - t * m) / var(t)

    return v, s


@pytest.mark.parametrize("name", ["euler_maruyama", "ode_euler", "ode_heun"])
def test_samplers_transport_a_known_gaussian_path(name: str) -> None:
    """With the exact v and (σ²/2)-scaled score, SDE (drift v + s) and ODE (drift v) both land on N(m, b²)."""
    a, b, m, sigma = 1.0, 0.5, 3.0, 1.0
    v, s = _gaussian_path(a, b, m, sigma)
    g = torch.Generator().manual_seed(0)
    z0 = a * torch.randn(10000, 1, generator=g, dtype=torch.float64)
    z1, _ = _sampler(name, steps=200).sample(v, s, z0, sigma, generator=g)
    assert float(z1.mean()) == pytest.approx(m, abs=0.02)
    assert float(z1.var()) == pytest.approx(b * b, abs=0.02)
    if name == "euler_maruyama":  # the score term matters: drift v alone with noise σ overshoots the variance
        z_wrong, _ = _sampler(name, steps=200).sample(v, lambda t, z: torch.zeros_like(z), z0, sigma, generator=g)
        assert float(z_wrong.var()) > b * b + 0.1


def test_two_rate_grid_integrates_on_its_own_times() -> None:
    """fine_steps: 4 steps to t = 0.8, then 5 to 1. A left Riemann sum of v = t c on that grid is
    0.2 (0 + 0.2 + 0.4 + 0.6) + 0.04 (0.8 + 0.84 + 0.88 + 0.92 + 0.96) = 0.416; Heun stays exact (c / 2)."""
    z0 = torch.zeros(3, 2, dtype=torch.float64)
    c = torch.tensor([1.0, -2.0], dtype=torch.float64)
    linear = lambda t, z: t[:, None] * c  # noqa: E731
    euler = _sampler("ode_euler", steps=4, fine_steps=5, fine_span=0.2)
    assert euler.total_steps() == 9 and euler.grid(4)[-1] == 1.0
    z1, traj = euler.sample(linear, None, z0, 0.1, trajectory=True)
    torch.testing.assert_close(z1, z0 + 0.416 * c)
    assert traj.shape == (10, 3, 2)
    torch.testing.assert_close(_sampler("ode_heun", steps=4, fine_steps=5).sample(linear, None, z0, 0.1)[0], z0 + c / 2)
    uniform = _sampler("ode_euler", steps=7)
    assert uniform.grid(7) == uniform.times(7) and uniform.total_steps(3) == 3  # fine_steps = 0: the paper's grid
    with pytest.raises(ValueError, match="fine_span"):
        SamplerConfig(steps=4, fine_steps=2, fine_span=1.0)
    with pytest.raises(ValueError, match="fine_steps"):
        SamplerConfig(steps=4, fine_steps=-1)


def test_guidance_on_a_two_rate_grid_takes_the_fine_steps() -> None:
    """Guiding the last 5 steps of 4 + 5 moves z by scale x (5 x 0.04) against a unit gradient, not scale x 5 x 0.2."""
    z0 = torch.zeros(2, 3, dtype=torch.float64)
    zero = lambda t, z: torch.zeros_like(z)  # noqa: E731
    ones = lambda z: torch.ones_like(z)  # noqa: E731
    s = _sampler("ode_euler", steps=4, fine_steps=5, fine_span=0.2)
    z1, _ = s.sample(zero, None, z0, 0.0, guide=ones, guide_steps=5, guide_scale=2.0)
    torch.testing.assert_close(z1, z0 - 2.0 * 0.2)
    em = _sampler("euler_maruyama", steps=4, fine_steps=5)
    noise = torch.zeros(9, 2, 3, dtype=torch.float64)
    assert em.sample(zero, zero, z0, 0.1, noise=noise)[0].shape == z0.shape
    with pytest.raises(ValueError, match="noise"):
        em.sample(zero, zero, z0, 0.1, noise=noise[:4])
