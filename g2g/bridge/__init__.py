"""The latent Schrödinger bridge: [SF]²M targets and loss, SDE/ODE samplers, and the diffusion baseline's math.

Everything here is generic over the networks: a network enters as a function ``f(t (B,), z (B, Z)) -> (B, Z)``,
so the same code serves the U-ViT on VAE latents and a small MLP on a 2-D toy. Modules (torch only, cheap to
import; the registry imports :mod:`g2g.bridge.samplers` for the ``sampler`` kind):

* :mod:`g2g.bridge.sf2m` — Brownian-bridge samples, flow and score targets, λ(t), the loss, σ ↔ entropic ε;
* :mod:`g2g.bridge.samplers` — registered samplers ``euler_maruyama``, ``ode_euler``, ``ode_heun``;
* :mod:`g2g.bridge.diffusion` — :class:`DiffusionConfig` and :class:`GaussianDiffusion` (DDPM/DDIM).
"""
