"""Physics-guided sampling (issue 30, beyond the paper; off by default).

In the last ``steps`` steps of the bridge's sampler, each sample's latent also moves down the gradient of the
object-contact energy (:mod:`g2g.method.object_energy`: penetration and contact distance, with the ``[data]``
weights) of the grasp it decodes to, taken through the target decoder (and the object-aware head, when the VAE
has one). It is guidance inside the sampler, not optimisation of the grasp afterwards: the grasp stays the decoder's
output. Each guided step is normalised per sample (the gradient divided by its RMS over the latent dimensions) and
has length ``scale * dt`` in that RMS, so guidance moves a sample by at most ``scale * steps / sampler steps``
(standardised latent units, RMS over dimensions) from where its unguided steps would take it; with
``scale = 1`` and the last 10 of 50 steps (conf/cpu.toml's sampler) that is 0.2, against the unit spread of the
latents.
"""

from __future__ import annotations

from typing import Any, Callable

import torch
from torch import Tensor

from g2g.bridge.samplers import guided_step  # noqa: F401  (the step itself; re-exported)
from g2g.experiment import GuidanceConfig  # noqa: F401  (the config lives in the config tree)


GradFn = Callable[[Tensor], Tensor]
"""z (B, Z) -> dE/dz (B, Z)."""


def energy_gradient(decode: Callable[[Tensor], Tensor], energy: Any, obj: Any) -> GradFn:
    """dE/dz of the contact energy of ``decode(z)`` on ``obj`` (summed over the batch: each row's own gradient)."""

    def grad_fn(z: Tensor) -> Tensor:
        with torch.enable_grad():
            x = z.detach().requires_grad_(True)
            total = energy.terms(obj, decode(x))["total"]
            total = torch.where(torch.isfinite(total), total, torch.zeros_like(total))
            return torch.autograd.grad(total.sum(), x)[0]

    return grad_fn
