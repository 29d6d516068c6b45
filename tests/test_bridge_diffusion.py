"""Diffusion math against closed forms: schedules, an exact ε-predictor for point-mass and Gaussian data."""

from __future__ import annotations

import math

import pytest
import torch

from g2g.bridge.diffusion import DiffusionConfig, GaussianDiffusion, betas_for
from g2g.config import field_docs


pytestmark = pytest.mark.usefixtures("one_torch_thread")  # tiny tensors (conftest.py)


def test_config_documented_and_validated() -> None:
    docs = field_docs(DiffusionConfig)
    assert all(docs.get(f) for f in DiffusionConfig.__dataclass_fields__)
    for bad in ({"schedule": "quad"}, {"sampler": "euler"}, {"spacing": "even"}, {"steps": 0}, {"steps": 2000}, {"eta": -1.0}):
        with pytest.raises(ValueError):
            DiffusionConfig(**bad)


def test_schedules() -> None:
    lin = betas_for(DiffusionConfig(schedule="linear"))
    assert lin.shape == (1000,) and float(lin[0]) == pytest.approx(1e-4) and float(lin[-1]) == pytest.approx(0.02)
    cos = GaussianDiffusion(DiffusionConfig(schedule="cosine")).alphas_cumprod
    assert bool((cos[1:] < cos[:-1]).all()) and float(cos[0]) > 0.999 and float(cos[-1]) < 1e-4
    # the cosine schedule's ᾱ is cos²((i+1)/T + s)/(1+s) π/2) / cos²(s/(1+s) π/2) where betas are not clipped
    i, s = 499, 0.008
    ref = math.cos(((i + 1) / 1000 + s) / (1 + s) * math.pi / 2) ** 2 / math.cos(s / (1 + s) * math.pi / 2) ** 2
    assert float(cos[i]) == pytest.approx(ref, rel=1e-9)
    every = list(range(999, -1, -1))
    for spacing, ten in (("leading", list(range(900, -1, -100))), ("linspace", [999, 888, 777, 666, 555, 444, 333, 222, 111, 0]),
                         ("trailing", list(range(999, 0, -100)))):
        d = GaussianDiffusion(DiffusionConfig(spacing=spacing))
        assert d.timesteps(10).tolist() == ten, spacing
        assert d.timesteps(1000).tolist() == every, spacing
        assert len(d.timesteps(7)) == 7 and len(set(d.timesteps(333).tolist())) == 333, spacing


def _gaussian_eps(d: GaussianDiffusion, m: float, s: float):
    """The exact E[ε | x_i] for data N(m, s²): √(1-ā)(x - √ā m) / (ā s² + 1 - ā)."""

    def eps_fn(t, x):
        i = (t * d.T).round().long() - 1 if d.cfg.time_input == "continuous" else t.round().long()
        a = d.alphas_cumprod[i].to(x.dtype)[:, None]
        return (1 - a).sqrt() * (x - a.sqrt() * m) / (a * s * s + 1 - a)

    return eps_fn


def test_point_mass_oracle_has_zero_loss_and_samples_exactly() -> None:
    d = GaussianDiffusion(DiffusionConfig(steps=10))
    c = 0.7
    eps_fn = _gaussian_eps(d, c, 0.0)  # s = 0: the exact noise, (x - √ā c)/√(1 - ā)
    x0 = torch.full((256, 2), c, dtype=torch.float64)
    loss, m = d.loss(eps_fn, x0, torch.Generator().manual_seed(0))
    assert float(loss) < 1e-18 and set(m) == {"loss"}
    for sampler in ("ddim", "ddpm"):
        d.cfg.sampler = sampler
        x, traj = d.sample(eps_fn, (64, 2), torch.Generator().manual_seed(1), trajectory=True, dtype=torch.float64)
        torch.testing.assert_close(x, torch.full_like(x, c))
        assert traj.shape == (11, 64, 2) and torch.equal(traj[-1], x)


@pytest.mark.parametrize("sampler,steps", [("ddpm", 100), ("ddim", 100)])
def test_exact_predictor_recovers_gaussian_data(sampler: str, steps: int) -> None:
    d = GaussianDiffusion(DiffusionConfig(sampler=sampler, steps=steps))
    x, _ = d.sample(_gaussian_eps(d, 2.0, 0.5), (10000, 1), torch.Generator().manual_seed(2), dtype=torch.float64)
    assert float(x.mean()) == pytest.approx(2.0, abs=0.03)
    assert float(x.std()) == pytest.approx(0.5, abs=0.03)


def test_ddim_is_the_analytic_linear_map_for_gaussian_data() -> None:
    """For centred Gaussian data DDIM (eta 0) is x_prev = g x with g = (√ā_prev √ā s² + √(1-ā_prev) √(1-ā)) / v,
    v = ā s² + 1 - ā; with 10 steps the product of the gains visibly shrinks the spread (discretisation)."""
    s = 0.5
    d = GaussianDiffusion(DiffusionConfig(sampler="ddim", steps=10))
    x, traj = d.sample(_gaussian_eps(d, 0.0, s), (512, 1), torch.Generator().manual_seed(2), trajectory=True,
                       dtype=torch.float64)
    abar = d.alphas_cumprod.tolist()
    taus = d.timesteps(10).tolist()
    gain = 1.0
    for k, i in enumerate(taus):
        a, ap = abar[i], (abar[taus[k + 1]] if k + 1 < len(taus) else 1.0)
        gain *= (math.sqrt(ap * a) * s * s + math.sqrt((1 - ap) * (1 - a))) / (a * s * s + 1 - a)
    torch.testing.assert_close(x, gain * traj[0])
    assert 0.6 < gain / s < 0.95  # 10 DDIM steps under-disperse; 100 steps do not (test above)


def test_ddpm_equals_ddim_with_eta_one_and_index_time() -> None:
    a = GaussianDiffusion(DiffusionConfig(sampler="ddpm", steps=25, time_input="index"))
    b = GaussianDiffusion(DiffusionConfig(sampler="ddim", eta=1.0, steps=25, time_input="index"))
    seen = []

    def eps_fn(t, x):
        seen.append(t)
        return _gaussian_eps(a, 1.0, 0.3)(t, x)

    xa, _ = a.sample(eps_fn, (32, 3), torch.Generator().manual_seed(3), dtype=torch.float64)
    xb, _ = b.sample(_gaussian_eps(b, 1.0, 0.3), (32, 3), torch.Generator().manual_seed(3), dtype=torch.float64)
    torch.testing.assert_close(xa, xb)
    assert float(seen[0][0]) == float(a.timesteps(25)[0]) == 960.0 and float(seen[-1][0]) == 0.0
    c = GaussianDiffusion(DiffusionConfig(sampler="ddim", eta=0.0, steps=25, time_input="index"))
    xc, _ = c.sample(_gaussian_eps(c, 1.0, 0.3), (32, 3), torch.Generator().manual_seed(3), dtype=torch.float64)
    assert not torch.allclose(xa, xc)


def test_clip_and_bad_shapes() -> None:
    d = GaussianDiffusion(DiffusionConfig(steps=5, clip=0.5))
    x, _ = d.sample(_gaussian_eps(d, 2.0, 0.0), (8, 2), torch.Generator().manual_seed(0), dtype=torch.float64)
    assert float(x.max()) <= 0.5 + 1e-12
    with pytest.raises(ValueError, match="shape"):
        d.loss(lambda t, x: x[:, :1], torch.zeros(4, 2))
    with pytest.raises(ValueError, match="steps"):
        d.sample(lambda t, x: x, (4, 2), steps=0)
