"""Integrators of the learned bridge from t = 0 (source latents) to t = 1 (target latents); registry kind ``sampler``.

The networks enter as functions ``v_fn(t, z)`` and ``s_fn(t, z)`` with t of shape (B,) and z of shape (B, Z),
returning (B, Z); conditioning (object tokens, contact anchors, the latent slice the bridge acts on) is closed
over by the caller. ``s_fn`` is the *scaled* score network of :mod:`g2g.bridge.sf2m`, trained on
(σ²/2) ∇ log p_t, so:

* ``euler_maruyama`` integrates the SDE dz = (v + s) dt + σ dw (the authors' sampler; 200 steps there);
* ``ode_euler`` / ``ode_heun`` integrate the probability-flow ODE dz = v dt (same marginals, no noise).

All use the uniform grid t_k = k / steps, k = 0..steps (or, with ``fine_steps``, a two-rate one). Euler-type steps
evaluate the networks at t_0..t_{S-1} (never at t = 1); Heun's corrector also evaluates at t_{k+1}, so its last step calls v at t = 1.
``sample`` runs under ``torch.no_grad()`` and is deterministic given ``generator`` (noise is drawn on the
generator's device and moved to z's).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Optional

import torch
from torch import Tensor

from g2g.config import ComponentConfig
from g2g.registry import register
from g2g.relevance import relevant

__all__ = ["SamplerConfig", "EulerMaruyamaConfig", "Sampler", "EulerMaruyama", "ODEEuler", "ODEHeun", "NetFn", "guided_step", "draw_noise"]

NetFn = Callable[[Tensor, Tensor], Tensor]
"""A network as a function: (t (B,), z (B, Z)) -> (B, Z)."""


@dataclass
class SamplerConfig(ComponentConfig):
    """How the bridge is integrated from t = 0 to t = 1."""

    steps: int = 100
    """Integration steps on the uniform grid t_k = k/steps (dt = 1/steps); paper Table 3 sweeps 10, 100, 200."""
    fine_steps: int = relevant(0, neutral=0)
    """Beyond the paper: a two-rate grid. ``steps`` uniform steps to t = 1 - ``fine_span``, then this many finer ones
    to 1 (0 = the uniform grid). The bridge loses nothing at 10 steps, but physics guidance needs many small late
    steps (docs/results/LOG.md, 2026-12-25): e.g. 8 + 10 steps, guiding the last 10."""
    fine_span: float = relevant(0.2, irrelevant_when={"fine_steps": 0})
    """The time the ``fine_steps`` cover, at the end of the grid."""

    def __post_init__(self) -> None:
        if not isinstance(self.steps, int) or self.steps < 1:
            raise ValueError(f"steps must be an integer >= 1, got {self.steps!r}")
        if not isinstance(self.fine_steps, int) or self.fine_steps < 0:
            raise ValueError(f"fine_steps must be an integer >= 0, got {self.fine_steps!r}")
        if not 0.0 < self.fine_span < 1.0:
            raise ValueError(f"fine_span must be in (0, 1), got {self.fine_span!r}")


@dataclass
class EulerMaruyamaConfig(SamplerConfig):
    """Euler–Maruyama for dz = (v + s) dt + σ dw."""

    noise_last_step: bool = True
    """Add σ√dt noise on the last step too (what torchsde's sdeint does); False ends on the drift step alone."""


class Sampler:
    """Common loop: ``sample`` steps ``step`` over the grid and keeps the trajectory on request."""

    needs_score = False
    """Whether ``s_fn`` is required."""

    def __init__(self, cfg: SamplerConfig) -> None:
        self.cfg = cfg

    @staticmethod
    def times(steps: int) -> list[float]:
        """The steps + 1 grid times 0, 1/steps, ..., 1 (python floats: no device syncs in the loop)."""
        return [k / steps for k in range(steps + 1)]

    def total_steps(self, steps: int | None = None) -> int:
        """Steps of one ``sample`` call: the coarse ``steps`` (``cfg.steps`` unless given) plus ``cfg.fine_steps``."""
        return (self.cfg.steps if steps is None else steps) + self.cfg.fine_steps

    def grid(self, steps: int) -> list[float]:
        """The grid of one call with ``steps`` coarse steps: uniform to 1, or (``cfg.fine_steps`` > 0) uniform to
        1 - ``cfg.fine_span`` and then ``fine_steps`` uniform steps to exactly 1."""
        fine = self.cfg.fine_steps
        if not fine:
            return self.times(steps)
        split = 1.0 - self.cfg.fine_span
        return ([split * k / steps for k in range(steps)]
                + [1.0 if k == fine else split + self.cfg.fine_span * k / fine for k in range(fine + 1)])

    @torch.no_grad()
    def sample(self, v_fn: NetFn, s_fn: Optional[NetFn], z0: Tensor, sigma: float,
               generator: torch.Generator | None = None, trajectory: bool = False,
               steps: int | None = None, guide: Callable[[Tensor], Tensor] | None = None, guide_steps: int = 0,
               guide_scale: float = 0.0, noise: Tensor | None = None) -> tuple[Tensor, Tensor | None]:
        """Integrate from z0 (B, Z) at t = 0 to t = 1; returns (z1, trajectory (steps+1, B, Z) or None).

        ``steps`` overrides ``cfg.steps`` (the coarse steps of a two-rate grid) for one call (e.g. ``g2g translate
        --steps``). ``sigma`` is the
        bridge's σ (the experiment's ``bridge.sigma``); the ODE samplers ignore it and ``s_fn``.
        ``guide`` (z -> an energy's gradient, beyond the paper: :mod:`g2g.method.guidance`): after each of the last
        ``guide_steps`` steps, z moves ``guide_scale * dt`` (RMS over dimensions) against it.
        ``noise`` (total steps, B, Z; :meth:`total_steps`): the standard normal draws of the SDE samplers, given instead of drawn from
        ``generator`` step by step (a CUDA graph of the loop, :mod:`g2g.bridge.graphs`, takes them as an input).
        """
        coarse = self.cfg.steps if steps is None else steps
        if not isinstance(coarse, int) or coarse < 1:
            raise ValueError(f"{type(self).__name__}.sample: steps must be an integer >= 1, got {coarse!r}")
        n = self.total_steps(coarse)
        if self.needs_score and s_fn is None:
            raise ValueError(f"{type(self).__name__}.sample needs s_fn (the score network); got None")
        if z0.dim() < 2:
            raise ValueError(f"{type(self).__name__}.sample: z0 must be (B, Z), got shape {tuple(z0.shape)}")
        if noise is not None and tuple(noise.shape) != (n, *z0.shape):
            raise ValueError(f"{type(self).__name__}.sample: noise must be (steps, B, Z) = {(n, *z0.shape)}, "
                             f"got {tuple(noise.shape)}")
        ts = self.grid(coarse)
        z = z0
        traj = [z0] if trajectory else None
        for k in range(n):
            z = self.step(v_fn, s_fn, z, ts[k], ts[k + 1], sigma, generator, last=k == n - 1,
                          noise=None if noise is None else noise[k])
            if guide is not None and k >= n - guide_steps:
                z = guided_step(z, guide, guide_scale * (ts[k + 1] - ts[k]))
            if traj is not None:
                traj.append(z)
        return z, (torch.stack(traj) if traj is not None else None)

    def step(self, v_fn: NetFn, s_fn: Optional[NetFn], z: Tensor, t0: float, t1: float, sigma: float,
             generator: torch.Generator | None, last: bool, noise: Tensor | None = None) -> Tensor:
        """One step from t0 to t1."""
        raise NotImplementedError


def draw_noise(steps: int, shape: tuple[int, ...], generator: torch.Generator | None, device: torch.device,
               dtype: torch.dtype = torch.float32) -> Tensor:
    """(steps, *shape) standard normal draws for ``Sampler.sample(noise=...)``: one call on the generator's device
    (the same distribution as the step-by-step draws, not the same numbers)."""
    dev = generator.device if generator is not None else device
    return torch.randn((steps, *shape), generator=generator, device=dev, dtype=dtype).to(device)


def guided_step(z: Tensor, grad_fn: Callable[[Tensor], Tensor], length: float) -> Tensor:
    """z moved by ``length`` (RMS over dimensions) against ``grad_fn(z)``; rows with zero gradient stay."""
    grad = grad_fn(z)
    rms = grad.square().mean(-1, keepdim=True).sqrt()
    return z - length * torch.where(rms > 0, grad / rms.clamp_min(1e-30), torch.zeros_like(grad))


def _call(fn: NetFn, t: float, z: Tensor, what: str) -> Tensor:
    """fn at time t given as a (B,) tensor like z, with a shape check that names the network."""
    out = fn(torch.full((z.shape[0],), t, device=z.device, dtype=z.dtype), z)
    if out.shape != z.shape:
        raise ValueError(f"{what}(t, z) returned shape {tuple(out.shape)}, expected z's shape {tuple(z.shape)}")
    return out


@register("sampler", "euler_maruyama", config=EulerMaruyamaConfig)
class EulerMaruyama(Sampler):
    """Euler–Maruyama on the learned SDE dz = (v + s) dt + σ dw (the paper's sampler)."""

    needs_score = True

    def step(self, v_fn: NetFn, s_fn: Optional[NetFn], z: Tensor, t0: float, t1: float, sigma: float,
             generator: torch.Generator | None, last: bool, noise: Tensor | None = None) -> Tensor:
        dt = t1 - t0
        assert s_fn is not None
        z_next = z + (_call(v_fn, t0, z, "v_fn") + _call(s_fn, t0, z, "s_fn")) * dt
        if last and not getattr(self.cfg, "noise_last_step", True):
            return z_next
        if noise is None:
            dev = generator.device if generator is not None else z.device
            noise = torch.randn(z.shape, generator=generator, device=dev, dtype=z.dtype).to(z.device)
        return z_next + sigma * math.sqrt(dt) * noise


@register("sampler", "ode_euler", config=SamplerConfig)
class ODEEuler(Sampler):
    """Explicit Euler on the probability-flow ODE dz = v dt."""

    def step(self, v_fn: NetFn, s_fn: Optional[NetFn], z: Tensor, t0: float, t1: float, sigma: float,
             generator: torch.Generator | None, last: bool, noise: Tensor | None = None) -> Tensor:
        return z + _call(v_fn, t0, z, "v_fn") * (t1 - t0)


@register("sampler", "ode_heun", config=SamplerConfig)
class ODEHeun(Sampler):
    """Heun (explicit trapezoid, 2 network calls a step) on the probability-flow ODE dz = v dt."""

    def step(self, v_fn: NetFn, s_fn: Optional[NetFn], z: Tensor, t0: float, t1: float, sigma: float,
             generator: torch.Generator | None, last: bool, noise: Tensor | None = None) -> Tensor:
        dt = t1 - t0
        d0 = _call(v_fn, t0, z, "v_fn")
        d1 = _call(v_fn, t1, z + d0 * dt, "v_fn")
        return z + 0.5 * (d0 + d1) * dt
