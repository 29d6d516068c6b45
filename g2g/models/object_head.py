"""The object-aware head (issue 30, beyond the paper): a small MLP after a hand VAE's decoder that sees the object.

The decoder alone never sees the object, so a decoded grasp may leave its fingers off the surface or bury them.
The head reads the decoded grasp (normalised units) with the object's signed distance and outward normal at the
hand's contact candidates (posed by the hand's FK), and outputs a correction in normalised units. Its last layer
starts at zero, so an untrained head returns the decoder's grasp unchanged. It is trained on the synthesis'
penetration and contact-distance energies (:mod:`g2g.method.object_energy`); the hand and the normalisation are
its VAE's, passed in at each call (the head keeps no copy of them).
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

SDF_SCALE = 100.0
"""Signed distances enter the head in centimetres (a contact is within a few mm of the surface)."""


class ObjectHead(nn.Module):
    """g (B, P) on object ``obj`` -> corrected g (B, P), not yet orthonormalised or clamped (the VAE's ``usable``)."""

    def __init__(self, param_dim: int, num_candidates: int, hidden: list[int], activation: type[nn.Module]) -> None:
        super().__init__()
        dims = [param_dim + 4 * num_candidates, *hidden, param_dim]
        layers: list[nn.Module] = []
        for i, (a, b) in enumerate(zip(dims[:-1], dims[1:])):
            layers.append(nn.Linear(a, b))
            if i < len(dims) - 2:
                layers.append(activation())
        nn.init.zeros_(layers[-1].weight)
        nn.init.zeros_(layers[-1].bias)
        self.net = nn.Sequential(*layers)

    def features(self, vae: Any, obj: Any, g: torch.Tensor) -> torch.Tensor:
        """[normalised g, SDF (cm) and normal at each contact candidate]: (B, P + 4 C)."""
        cand = vae.hand.contact_candidates(g)
        sdf, normal = obj.sdf_and_normal(cand)
        return torch.cat([vae.normalise(g), SDF_SCALE * sdf.to(g.dtype), normal.to(g.dtype).flatten(1)], -1)

    def forward(self, vae: Any, obj: Any, g: torch.Tensor) -> torch.Tensor:
        return vae.denormalise(vae.normalise(g) + self.net(self.features(vae, obj, g)))
