"""[SF]²M on the Brownian bridge: training targets, the weighting λ(t), the loss, and σ ↔ entropic ε.

Given a coupled pair (z0, z1) (drawn from the minibatch OT plan of :mod:`g2g.ot`), the reference process
dz = σ dw pinned at both ends is the Brownian bridge with marginals

    p_t(z | z0, z1) = N(μ_t, σ_t² I),   μ_t = (1 − t) z0 + t z1,   σ_t = σ √(t (1 − t)).

Two networks are regressed on it (paper Eq. 4 / appendix Eq. 14):

* the flow v_θ(t, z) on the probability-flow ODE drift u°_t = (σ_t'/σ_t)(z − μ_t) + z1 − z0;
* the score s_θ(t, z) on the *scaled* score (σ²/2) ∇ log p_t = −σ² ε / (2 σ_t), with weight
  λ(t) = 2 σ_t / σ² = 2 √(t(1−t)) / σ, so that λ² ‖s − (σ²/2)∇log p_t‖² = ‖λ s + ε‖² (no division by σ_t).

Because s_θ already carries the factor σ²/2, the learned SDE is dz = (v + s) dt + σ dw (the SDE drift is
u°_t + (g²/2) ∇ log p_t with g = σ) and the probability-flow ODE is dz = v dt; see :mod:`g2g.bridge.samplers`.

Everything takes ``sigma`` as an argument; the one copy of it is the experiment config's ``bridge.sigma``.
Tensors are (B, Z) (any trailing shape works); times are (B,).
"""

from __future__ import annotations

from typing import Literal

import torch
from torch import Tensor

__all__ = [
    "sample_time",
    "bridge_mean",
    "bridge_std",
    "bridge_sample",
    "flow_target",
    "score_target",
    "score_lambda",
    "sf2m_loss",
    "sf2m_targets",
    "entropic_reg_for_sigma",
]


def _pad(t: Tensor, like: Tensor) -> Tensor:
    """(B,) -> (B, 1, ..., 1) so that it broadcasts against ``like``."""
    return t.reshape(t.shape[0], *([1] * (like.dim() - 1)))


def _draw(shape: tuple[int, ...], generator: torch.Generator | None, device: torch.device | None,
          dtype: torch.dtype, normal: bool) -> Tensor:
    """Uniform [0, 1) or standard-normal numbers from ``generator`` (drawn on its device, then moved)."""
    gen_device = generator.device if generator is not None else device
    fn = torch.randn if normal else torch.rand
    out = fn(shape, generator=generator, device=gen_device, dtype=dtype)
    return out.to(device) if device is not None else out


def sample_time(n: int, generator: torch.Generator | None = None, eps: float = 1e-4,
                device: torch.device | str | None = None, dtype: torch.dtype = torch.float32) -> Tensor:
    """(n,) times t = eps + (1 − 2 eps) U, U ~ U[0, 1).

    ``eps`` keeps t off the ends, where the flow target's factor (1−2t)/(2t(1−t)) diverges (its variance
    grows like σ²/(4t)); ``eps = 0`` gives torchcfm's ``torch.rand(n)`` draw exactly.
    """
    if not 0.0 <= eps < 0.5:
        raise ValueError(f"sample_time: eps must be in [0, 0.5), got {eps}")
    u = _draw((n,), generator, torch.device(device) if device is not None else None, dtype, normal=False)
    return eps + (1.0 - 2.0 * eps) * u if eps else u


def bridge_mean(z0: Tensor, z1: Tensor, t: Tensor) -> Tensor:
    """μ_t = (1 − t) z0 + t z1."""
    tt = _pad(t, z0)
    return (1.0 - tt) * z0 + tt * z1


def bridge_std(t: Tensor, sigma: float) -> Tensor:
    """σ_t = σ √(t (1 − t)), shape of ``t``."""
    return sigma * torch.sqrt(t * (1.0 - t))


def bridge_sample(z0: Tensor, z1: Tensor, t: Tensor, sigma: float, noise: Tensor) -> Tensor:
    """z_t = μ_t + σ_t ε, a draw of the Brownian bridge N((1−t) z0 + t z1, σ² t(1−t) I) for noise ε."""
    return bridge_mean(z0, z1, t) + _pad(bridge_std(t, sigma), z0) * noise


def flow_target(zt: Tensor, z0: Tensor, z1: Tensor, t: Tensor) -> Tensor:
    """u°_t = (1 − 2t) / (2 t (1 − t)) · (z_t − μ_t) + z1 − z0, the conditional probability-flow drift.

    The factor is σ_t'/σ_t: with z_t = μ_t + σ_t ε, dz_t/dt = μ_t' + σ_t' ε = z1 − z0 + (σ_t'/σ_t)(z_t − μ_t), and
    σ_t = σ√(t(1−t)) gives σ_t' / σ_t = (1 − 2t) / (2 t (1 − t)). The paper's appendix (Eq. 13) prints the factor
    without the 1/2; that flow would not transport the bridge marginals (it moves the spread as if
    σ_t ∝ t(1−t)), so this follows Tong et al. (2023, Eq. 21) and torchcfm's
    ``SchrodingerBridgeConditionalFlowMatcher``, which have the 1/2. σ cancels, so it is not an argument.
    t must lie strictly inside (0, 1) (see :func:`sample_time`).
    """
    tt = _pad(t, zt)
    return (1.0 - 2.0 * tt) / (2.0 * tt * (1.0 - tt)) * (zt - bridge_mean(z0, z1, t)) + (z1 - z0)


def score_target(zt: Tensor, z0: Tensor, z1: Tensor, t: Tensor, sigma: float) -> Tensor:
    """∇ log p_t(z_t | z0, z1) = (μ_t − z_t) / σ_t² (paper Eq. 13); s_θ is trained on (σ²/2) times this.

    For reference and tests; training uses the noise form of :func:`sf2m_loss`, which never divides by σ_t.
    """
    return (bridge_mean(z0, z1, t) - zt) / _pad(bridge_std(t, sigma), zt) ** 2


def score_lambda(t: Tensor, sigma: float) -> Tensor:
    """λ(t) = 2 √(t (1 − t)) / σ = 2 σ_t / σ² (paper Eq. 15; torchcfm's ``compute_lambda``)."""
    return 2.0 * torch.sqrt(t * (1.0 - t)) / sigma


def sf2m_loss(v_pred: Tensor, s_pred: Tensor, u_target: Tensor, noise: Tensor, lam: Tensor,
              reduction: Literal["mean", "sum"] = "mean") -> tuple[Tensor, dict[str, Tensor]]:
    """‖v − u°‖² + ‖λ s + ε‖², averaged over the batch; returns (loss, metrics).

    ``reduction = "mean"`` averages over the batch *and* the feature dimensions, as the authors' trainer and
    torchcfm's tutorial do (``torch.mean((v − u)²) + torch.mean((λ s + ε)²)``; their learning rate is tuned for
    it). ``"sum"`` sums over the feature dimensions (the paper's squared norm) and averages over the batch; it is
    Z times larger. ``metrics`` holds detached tensors ``loss``, ``flow_loss``, ``score_loss`` (no host sync).
    """
    if reduction not in ("mean", "sum"):
        raise ValueError(f"sf2m_loss: reduction must be 'mean' or 'sum', got {reduction!r}")
    flow_sq = (v_pred - u_target) ** 2
    score_sq = (_pad(lam, s_pred) * s_pred + noise) ** 2
    if reduction == "mean":
        flow_loss, score_loss = flow_sq.mean(), score_sq.mean()
    else:
        flow_loss = flow_sq.reshape(flow_sq.shape[0], -1).sum(1).mean()
        score_loss = score_sq.reshape(score_sq.shape[0], -1).sum(1).mean()
    loss = flow_loss + score_loss
    metrics = {"loss": loss.detach(), "flow_loss": flow_loss.detach(), "score_loss": score_loss.detach()}
    return loss, metrics


def sf2m_targets(z0: Tensor, z1: Tensor, sigma: float, generator: torch.Generator | None = None,
                 eps: float = 1e-4) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
    """(t, z_t, u°_t, ε, λ_t) for already-coupled rows (z0[k], z1[k]).

    Draws t (see :func:`sample_time`) and then ε ~ N(0, I) shaped like z0, in that order (torchcfm's order:
    with ``eps = 0`` and the same seed it reproduces ``sample_location_and_conditional_flow`` without its OT
    resampling). Then a training step is ``sf2m_loss(v(t, z_t), s(t, z_t), u, ε, λ)``.
    """
    if z0.shape != z1.shape:
        raise ValueError(f"sf2m_targets: z0 {tuple(z0.shape)} and z1 {tuple(z1.shape)} must have the same shape")
    t = sample_time(z0.shape[0], generator, eps, device=z0.device, dtype=z0.dtype)
    noise = _draw(tuple(z0.shape), generator, z0.device, z0.dtype, normal=True)
    zt = bridge_sample(z0, z1, t, sigma, noise)
    u = flow_target(zt, z0, z1, t)
    return t, zt, u, noise, score_lambda(t, sigma)


def entropic_reg_for_sigma(sigma: float, cost_scale: float = 1.0) -> float:
    """The entropic OT regulariser ε that makes the static coupling the Schrödinger bridge of dz = σ dw.

    For Brownian motion with diffusion σ the SB's static problem is entropic OT with cost ‖z0 − z1‖²/2 and
    regulariser σ², i.e. cost ‖z0 − z1‖² with ε = 2σ² (torchcfm: ``OTPlanSampler(reg=2 * sigma**2)``).
    That identity holds only for the *raw squared Euclidean* cost in the space the bridge runs in.
    :func:`g2g.ot.ot_plan` divides the cost matrix by ``scale`` (its max or mean, ``OTConfig.normalise``)
    before Sinkhorn, so the regulariser that corresponds to ε on raw costs is ε / scale: pass the raw cost's
    scale as ``cost_scale`` (1 for ``normalise = "none"``). For the physics costs (contact, GWH, Jacobian) no
    such identity exists and the result is only a σ-tied heuristic. With ``bridge.ot_reg_from_sigma`` on, the
    config sets ``bridge.ot.reg = entropic_reg_for_sigma(bridge.sigma)``; it is unused by ``method = "exact"``
    (the authors' choice).
    """
    if not sigma > 0:
        raise ValueError(f"entropic_reg_for_sigma: sigma must be > 0, got {sigma}")
    if not cost_scale > 0:
        raise ValueError(f"entropic_reg_for_sigma: cost_scale must be > 0, got {cost_scale}")
    return 2.0 * sigma * sigma / cost_scale
