"""What the bridge networks are conditioned on: object tokens and the source grasp's contact anchors."""

from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass
class BridgeCondition:
    """Per-row condition of a bridge/diffusion network call (B rows)."""

    object_global: torch.Tensor
    """(B, Dg) the object's global token."""
    object_local: torch.Tensor
    """(B, M, Dl) local object tokens: centre xyz followed by the token's features."""
    anchors: torch.Tensor
    """(B, k, 3) contact anchors of the source grasp (object frame)."""
