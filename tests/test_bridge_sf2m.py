"""[SF]²M targets and loss: checked against torchcfm, autograd and finite differences."""

from __future__ import annotations

import pytest
import torch

from g2g.bridge import sf2m

SIGMA = 0.3


pytestmark = pytest.mark.usefixtures("one_torch_thread")  # tiny tensors (conftest.py)


def _pairs(dtype: torch.dtype = torch.float64, b: int = 64, z: int = 5) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(3)
    return torch.randn(b, z, generator=g, dtype=dtype), 2.0 + torch.randn(b, z, generator=g, dtype=dtype)


def _times(b: int = 64) -> torch.Tensor:
    return torch.linspace(0.01, 0.99, b, dtype=torch.float64)


@pytest.fixture(scope="module")
def cfm():
    tc = pytest.importorskip(
        "torchcfm.conditional_flow_matching",
        reason="torchcfm is not installed (CI: pip install --no-deps torchcfm==1.0.7 after the torch pin)",
    )
    return tc


def test_bridge_pieces_match_torchcfm(cfm) -> None:
    fm = cfm.SchrodingerBridgeConditionalFlowMatcher(sigma=SIGMA, ot_method="exact")
    x0, x1 = _pairs()
    t = _times()
    eps = torch.randn(x0.shape, generator=torch.Generator().manual_seed(4), dtype=x0.dtype)
    torch.testing.assert_close(sf2m.bridge_mean(x0, x1, t), fm.compute_mu_t(x0, x1, t))
    torch.testing.assert_close(sf2m.bridge_std(t, SIGMA), fm.compute_sigma_t(t))
    xt = sf2m.bridge_sample(x0, x1, t, SIGMA, eps)
    torch.testing.assert_close(xt, fm.sample_xt(x0, x1, t, eps))
    # torchcfm adds 1e-8 to the denominators of u_t and lambda_t: compare relatively
    torch.testing.assert_close(sf2m.flow_target(xt, x0, x1, t), fm.compute_conditional_flow(x0, x1, t, xt),
                               rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(sf2m.score_lambda(t, SIGMA), fm.compute_lambda(t), rtol=1e-6, atol=0)
    assert sf2m.entropic_reg_for_sigma(SIGMA) == pytest.approx(fm.ot_sampler.reg)


def test_sf2m_targets_reproduce_torchcfm_draws(cfm) -> None:
    """Same seed -> the same t, x_t, u_t, eps as torchcfm's sampler (its OT resampling bypassed)."""
    fm = cfm.SchrodingerBridgeConditionalFlowMatcher(sigma=SIGMA, ot_method="exact")
    x0, x1 = _pairs(torch.float32)
    torch.manual_seed(11)
    t_ref, xt_ref, ut_ref, eps_ref = cfm.ConditionalFlowMatcher.sample_location_and_conditional_flow(
        fm, x0, x1, return_noise=True)
    t, xt, u, noise, lam = sf2m.sf2m_targets(x0, x1, SIGMA, torch.Generator().manual_seed(11), eps=0.0)
    torch.testing.assert_close(t, t_ref)
    torch.testing.assert_close(noise, eps_ref)
    torch.testing.assert_close(xt, xt_ref)
    torch.testing.assert_close(u, ut_ref, rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(lam, fm.compute_lambda(t_ref), rtol=1e-5, atol=0)


def test_flow_target_is_the_time_derivative_of_the_bridge() -> None:
    """d/dt (mu_t + sigma_t eps) by central differences equals u_t; the paper's factor without 1/2 does not."""
    x0, x1 = _pairs()
    eps = torch.randn(x0.shape, generator=torch.Generator().manual_seed(5), dtype=x0.dtype)
    t = _times()
    h = 1e-6
    deriv = (sf2m.bridge_sample(x0, x1, t + h, SIGMA, eps) - sf2m.bridge_sample(x0, x1, t - h, SIGMA, eps)) / (2 * h)
    xt = sf2m.bridge_sample(x0, x1, t, SIGMA, eps)
    u = sf2m.flow_target(xt, x0, x1, t)
    torch.testing.assert_close(u, deriv, rtol=1e-5, atol=1e-5)
    tt = t[:, None]
    paper_u = (1 - 2 * tt) / (tt * (1 - tt)) * (xt - sf2m.bridge_mean(x0, x1, t)) + x1 - x0
    assert (paper_u - deriv).abs().max() > 0.1


def test_score_target_is_the_gradient_of_the_log_density_and_the_noise_form_agrees() -> None:
    x0, x1 = _pairs()
    t = _times()
    eps = torch.randn(x0.shape, generator=torch.Generator().manual_seed(6), dtype=x0.dtype)
    xt = sf2m.bridge_sample(x0, x1, t, SIGMA, eps).requires_grad_(True)
    dist = torch.distributions.Normal(sf2m.bridge_mean(x0, x1, t), sf2m.bridge_std(t, SIGMA)[:, None])
    (grad,) = torch.autograd.grad(dist.log_prob(xt).sum(), xt)
    score = sf2m.score_target(xt.detach(), x0, x1, t, SIGMA)
    torch.testing.assert_close(score, grad)
    # lambda^2 |s - (sigma^2/2) score|^2 == |lambda s + eps|^2 for any s (the paper's simplification)
    s = torch.randn(x0.shape, generator=torch.Generator().manual_seed(7), dtype=x0.dtype)
    lam = sf2m.score_lambda(t, SIGMA)[:, None]
    torch.testing.assert_close((lam * (s - SIGMA**2 / 2 * score)) ** 2, (lam * s + eps) ** 2)


def test_loss_is_zero_at_the_targets_and_reductions_differ_by_dim() -> None:
    x0, x1 = _pairs(torch.float32)
    t, xt, u, noise, lam = sf2m.sf2m_targets(x0, x1, SIGMA, torch.Generator().manual_seed(8))
    assert t.min() >= 1e-4 and t.max() <= 1 - 1e-4
    loss, m = sf2m.sf2m_loss(u, -noise / lam[:, None], u, noise, lam)
    assert float(loss) < 1e-10 and set(m) == {"loss", "flow_loss", "score_loss"}
    v = torch.zeros_like(u)
    s = torch.zeros_like(u)
    loss_mean, m_mean = sf2m.sf2m_loss(v, s, u, noise, lam)
    loss_sum, _ = sf2m.sf2m_loss(v, s, u, noise, lam, reduction="sum")
    assert float(m_mean["flow_loss"]) == pytest.approx(float((u**2).mean()))
    assert float(m_mean["score_loss"]) == pytest.approx(float((noise**2).mean()))
    assert float(loss_sum) == pytest.approx(float(loss_mean) * x0.shape[1], rel=1e-5)
    assert not m_mean["loss"].requires_grad


def test_generator_determinism_and_bad_arguments() -> None:
    x0, x1 = _pairs(torch.float32)
    a = sf2m.sf2m_targets(x0, x1, SIGMA, torch.Generator().manual_seed(1))
    b = sf2m.sf2m_targets(x0, x1, SIGMA, torch.Generator().manual_seed(1))
    for p, q in zip(a, b):
        torch.testing.assert_close(p, q)
    with pytest.raises(ValueError, match="same shape"):
        sf2m.sf2m_targets(x0, x1[:3], SIGMA)
    with pytest.raises(ValueError, match="eps"):
        sf2m.sample_time(4, eps=0.7)
    with pytest.raises(ValueError, match="sigma"):
        sf2m.entropic_reg_for_sigma(0.0)
    assert sf2m.entropic_reg_for_sigma(0.1, cost_scale=4.0) == pytest.approx(0.005)
