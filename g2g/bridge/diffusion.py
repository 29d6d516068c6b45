"""The diffusion baseline's math: a Gaussian (DDPM) forward process, the ε-prediction loss, DDIM/DDPM sampling.

The paper's generative baseline models target-hand latents from noise, conditioned on the object and the
source contact anchors (its Table 3 sweeps the step count with the bridge's). The network enters as
``eps_fn(t (B,), x_t) -> ε̂`` with conditioning closed over by the caller, exactly like the bridge's ``v_fn``.
What ``t`` holds is :attr:`DiffusionConfig.time_input`: the continuous time (i + 1) / T in (0, 1] (default, so
the bridge's U-ViT, which scales time by 1000, sees ≈ the step index) or the float index i in [0, T − 1].

Forward process over integer steps i = 0..T−1: x_i = √ᾱ_i x_0 + √(1 − ᾱ_i) ε. Sampling walks a strided
subsequence τ_1 > ... > τ_S of the T training steps (``DiffusionConfig.spacing``) and finishes at
ᾱ = 1, so the last update returns the predicted x_0 without noise. ``ddpm`` is the ancestral sampler of the
strided chain (posterior variance β̃); ``ddim`` is Song et al.'s sampler with noise η·β̃ (η = 0 deterministic,
η = 1 equals ``ddpm``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Literal

import torch
from torch import Tensor

__all__ = ["DiffusionConfig", "GaussianDiffusion", "EpsFn", "betas_for"]

EpsFn = Callable[[Tensor, Tensor], Tensor]
"""The noise predictor as a function: (t (B,), x_t) -> ε̂ shaped like x_t."""


@dataclass
class DiffusionConfig:
    """Noise schedule, training steps and sampler of the diffusion baseline."""

    schedule: Literal["cosine", "linear"] = "cosine"
    """Noise schedule: 'cosine' (Nichol & Dhariwal 2021) or 'linear' betas (Ho et al. 2020)."""
    train_timesteps: int = 1000
    """Number T of discrete forward-process steps the model is trained on."""
    beta_start: float = 1e-4
    """First beta of the 'linear' schedule."""
    beta_end: float = 0.02
    """Last beta of the 'linear' schedule."""
    cosine_s: float = 0.008
    """Offset s of the 'cosine' schedule (keeps the first betas from vanishing)."""
    prediction: Literal["eps"] = "eps"
    """What the network predicts: the added noise ε (the only target implemented)."""
    time_input: Literal["continuous", "index"] = "continuous"
    """What the network's t holds: 'continuous' (i + 1)/T in (0, 1], or 'index' i as a float in [0, T-1]."""
    sampler: Literal["ddim", "ddpm"] = "ddim"
    """Reverse process: 'ddim' (noise scaled by eta) or 'ddpm' (ancestral, posterior variance)."""
    steps: int = 100
    """Sampling steps, a strided subset of the train_timesteps (paper Table 3: 10, 100, 200)."""
    spacing: Literal["leading", "linspace", "trailing"] = "leading"
    """Which steps: 'leading' 0, c, .., (S-1)c with c = T//S (DDIM paper); 'linspace' T-1 .. 0 evenly;
    'trailing' T-1, T-1-T/S, ... (starts at the noisiest step; see GaussianDiffusion.timesteps)."""
    eta: float = 0.0
    """DDIM noise scale: 0 deterministic, 1 equals DDPM's posterior variance (unused by 'ddpm')."""
    clip: float = 0.0
    """Clamp the predicted x_0 to [-clip, clip] at every step; 0 turns clipping off (latents are unbounded)."""

    def __post_init__(self) -> None:
        if self.schedule not in ("cosine", "linear"):
            raise ValueError(f"schedule must be 'cosine' or 'linear', got {self.schedule!r}")
        if self.prediction != "eps":
            raise ValueError(f"prediction must be 'eps', got {self.prediction!r}")
        if self.time_input not in ("continuous", "index"):
            raise ValueError(f"time_input must be 'continuous' or 'index', got {self.time_input!r}")
        if self.spacing not in ("leading", "linspace", "trailing"):
            raise ValueError(f"spacing must be 'leading', 'linspace' or 'trailing', got {self.spacing!r}")
        if self.sampler not in ("ddim", "ddpm"):
            raise ValueError(f"sampler must be 'ddim' or 'ddpm', got {self.sampler!r}")
        if not isinstance(self.train_timesteps, int) or self.train_timesteps < 2:
            raise ValueError(f"train_timesteps must be an integer >= 2, got {self.train_timesteps!r}")
        if not isinstance(self.steps, int) or not 1 <= self.steps <= self.train_timesteps:
            raise ValueError(f"steps must be an integer in [1, train_timesteps={self.train_timesteps}], got {self.steps!r}")
        if not 0 < self.beta_start < self.beta_end < 1:
            raise ValueError(f"need 0 < beta_start < beta_end < 1, got {self.beta_start}, {self.beta_end}")
        if not self.eta >= 0:
            raise ValueError(f"eta must be >= 0, got {self.eta}")
        if not self.clip >= 0:
            raise ValueError(f"clip must be >= 0 (0 = off), got {self.clip}")


def betas_for(cfg: DiffusionConfig) -> Tensor:
    """(T,) float64 betas of the configured schedule."""
    T = cfg.train_timesteps
    if cfg.schedule == "linear":
        return torch.linspace(cfg.beta_start, cfg.beta_end, T, dtype=torch.float64)
    steps = torch.arange(T + 1, dtype=torch.float64) / T
    f = torch.cos((steps + cfg.cosine_s) / (1 + cfg.cosine_s) * math.pi / 2) ** 2
    abar = f / f[0]
    return (1 - abar[1:] / abar[:-1]).clamp(max=0.999)


def _pad(a: Tensor, like: Tensor) -> Tensor:
    return a.reshape(a.shape[0], *([1] * (like.dim() - 1)))


class GaussianDiffusion:
    """Schedule tables plus ``loss`` (training) and ``sample`` (DDIM / DDPM) for any ε-network function."""

    def __init__(self, cfg: DiffusionConfig | None = None) -> None:
        self.cfg = cfg or DiffusionConfig()
        self.betas = betas_for(self.cfg)
        self.alphas_cumprod = torch.cumprod(1.0 - self.betas, 0)  # ᾱ_i, (T,) float64 on the CPU

    @property
    def T(self) -> int:
        return self.cfg.train_timesteps

    def model_time(self, i: Tensor, dtype: torch.dtype = torch.float32) -> Tensor:
        """The network's time input for integer steps ``i`` (see ``DiffusionConfig.time_input``)."""
        return ((i + 1).to(dtype) / self.T) if self.cfg.time_input == "continuous" else i.to(dtype)

    def _abar(self, i: Tensor, like: Tensor) -> Tensor:
        return self.alphas_cumprod.to(like.device)[i.to(like.device)].to(like.dtype)

    def q_sample(self, x0: Tensor, i: Tensor, noise: Tensor) -> Tensor:
        """x_i = √ᾱ_i x_0 + √(1 − ᾱ_i) ε for integer steps ``i`` (B,)."""
        abar = _pad(self._abar(i, x0), x0)
        return abar.sqrt() * x0 + (1 - abar).sqrt() * noise

    def loss(self, eps_fn: EpsFn, x0: Tensor, generator: torch.Generator | None = None,
             reduction: Literal["mean", "sum"] = "mean") -> tuple[Tensor, dict[str, Tensor]]:
        """‖ε̂(t, x_i) − ε‖² with i ~ U{0..T−1}, ε ~ N(0, I); returns (loss, metrics).

        ``reduction`` as in :func:`g2g.bridge.sf2m.sf2m_loss` ('mean' over batch and features, 'sum' over features
        then mean over the batch). ``metrics``: detached ``loss``.
        """
        if reduction not in ("mean", "sum"):
            raise ValueError(f"GaussianDiffusion.loss: reduction must be 'mean' or 'sum', got {reduction!r}")
        dev = generator.device if generator is not None else x0.device
        i = torch.randint(0, self.T, (x0.shape[0],), generator=generator, device=dev).to(x0.device)
        noise = torch.randn(x0.shape, generator=generator, device=dev, dtype=x0.dtype).to(x0.device)
        xt = self.q_sample(x0, i, noise)
        pred = eps_fn(self.model_time(i, x0.dtype), xt)
        if pred.shape != x0.shape:
            raise ValueError(f"eps_fn(t, x) returned shape {tuple(pred.shape)}, expected {tuple(x0.shape)}")
        sq = (pred - noise) ** 2
        loss = sq.mean() if reduction == "mean" else sq.reshape(sq.shape[0], -1).sum(1).mean()
        return loss, {"loss": loss.detach()}

    def timesteps(self, steps: int) -> Tensor:
        """The strided steps τ_1 > ... > τ_S (long) of ``cfg.spacing``; sampling starts at τ_1 from N(0, I).

        'linspace' and 'trailing' start at T−1, where the cosine schedule's clipped last beta leaves
        ᾱ ≈ 2e-9: an ε̂ error δ there moves x by about δ·√(ᾱ_next/ᾱ_{T−1}) (≈ 300 δ for 100 steps), so a
        network that is not exact at t = 1 derails deterministic DDIM. 'leading' (the DDIM paper's
        0, c, ..., (S−1)c) starts at ᾱ ≈ 2e-4 for 100 steps and avoids that; with few steps it starts at a
        less noisy step (ᾱ ≈ 0.02 at i = 900 for 10 steps), a small mismatch with x_T ~ N(0, I).
        """
        if not isinstance(steps, int) or not 1 <= steps <= self.T:
            raise ValueError(f"diffusion steps must be an integer in [1, {self.T}], got {steps!r}")
        T = self.T
        if self.cfg.spacing == "leading":
            return (torch.arange(steps - 1, -1, -1) * (T // steps)).long()
        if self.cfg.spacing == "trailing":
            return (torch.arange(T, 0, -T / steps, dtype=torch.float64).round().long() - 1)[:steps]
        if steps == 1:
            return torch.tensor([T - 1])
        return torch.linspace(T - 1, 0, steps, dtype=torch.float64).round().long()

    @torch.no_grad()
    def sample(self, eps_fn: EpsFn, shape: tuple[int, ...], generator: torch.Generator | None = None,
               steps: int | None = None, trajectory: bool = False, device: torch.device | str | None = None,
               dtype: torch.dtype = torch.float32) -> tuple[Tensor, Tensor | None]:
        """Draw x_T ~ N(0, I) of ``shape`` and denoise it in ``steps`` (default ``cfg.steps``) strided steps.

        Returns (x_0, trajectory (steps + 1, *shape) from x_T to x_0, or None). Deterministic given
        ``generator`` (noise is drawn on its device, then moved to ``device``).
        """
        n = self.cfg.steps if steps is None else steps
        taus = self.timesteps(n).tolist()
        abar = self.alphas_cumprod.tolist()
        gen_dev = generator.device if generator is not None else device
        out_dev = torch.device(device) if device is not None else (generator.device if generator is not None
                                                                     else torch.device("cpu"))

        def randn() -> Tensor:
            return torch.randn(shape, generator=generator, device=gen_dev, dtype=dtype).to(out_dev)

        x = randn()
        traj = [x] if trajectory else None
        for k, i in enumerate(taus):
            a_t = abar[i]
            a_prev = abar[taus[k + 1]] if k + 1 < len(taus) else 1.0
            t_in = self.model_time(torch.full((shape[0],), i, device=out_dev, dtype=torch.long), dtype)
            eps = eps_fn(t_in, x)
            if eps.shape != x.shape:
                raise ValueError(f"eps_fn(t, x) returned shape {tuple(eps.shape)}, expected {tuple(x.shape)}")
            x0 = (x - math.sqrt(1 - a_t) * eps) / math.sqrt(a_t)
            if self.cfg.clip > 0:
                x0 = x0.clamp(-self.cfg.clip, self.cfg.clip)
                eps = (x - math.sqrt(a_t) * x0) / math.sqrt(1 - a_t)
            # posterior variance of the strided chain: (1 - ā_prev)/(1 - ā_t) · (1 - ā_t/ā_prev)
            var_post = (1 - a_prev) / (1 - a_t) * (1 - a_t / a_prev)
            if self.cfg.sampler == "ddpm":
                beta = 1 - a_t / a_prev
                mean = (math.sqrt(a_prev) * beta / (1 - a_t)) * x0 + (math.sqrt(a_t / a_prev) * (1 - a_prev) / (1 - a_t)) * x
                std = math.sqrt(max(var_post, 0.0))
            else:
                std = self.cfg.eta * math.sqrt(max(var_post, 0.0))
                mean = math.sqrt(a_prev) * x0 + math.sqrt(max(1 - a_prev - std * std, 0.0)) * eps
            x = mean + std * randn() if std > 0 else mean
            if traj is not None:
                traj.append(x)
        return x, (torch.stack(traj) if traj is not None else None)
