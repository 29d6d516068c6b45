"""What the registry kinds ``point_encoder`` and ``bridge_net`` promise, as Protocols the tests check every entry against.

* a **point encoder** (``[vae.encoder]``) is built as ``cls(cfg)`` and maps a hand's point cloud
  ``(B, N, 3)`` to one feature ``(B, out_dim)``;
* a **bridge net** (``[bridge.backbone]``, ``[diffusion.backbone]``) is built as
  ``cls(cfg, latent_dim=Z, object_global_dim=Dg, object_local_dim=Dl, num_anchors=K, num_outputs=n)`` and maps
  ``(t (B,) or a scalar, z (B, Z), cond: BridgeCondition)`` to ``(B, num_outputs, Z)``.

How to add one: docs/add_a_backbone.md.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import torch

from g2g.models.condition import BridgeCondition


@runtime_checkable
class PointEncoder(Protocol):
    """Hand point cloud -> one feature vector; the VAE's encoder reads ``out_dim`` to size its head."""

    out_dim: int
    """Width of the returned feature."""

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        """(B, N, 3) points (metres, hand frame) -> (B, out_dim)."""
        ...


@runtime_checkable
class BridgeNet(Protocol):
    """The network of the bridge (and of the diffusion baseline): time, latent and object condition -> outputs."""

    latent_dim: int
    """Z, the width of the latent it reads and of each output."""
    num_outputs: int
    """How many (B, Z) outputs it returns (the bridge's shared trunk: 2, drift and score)."""

    def forward(self, t: torch.Tensor | float, z: torch.Tensor, cond: BridgeCondition) -> torch.Tensor:
        """t (B,) in [0, 1] or a scalar, z (B, Z), cond batched like z -> (B, num_outputs, Z)."""
        ...
