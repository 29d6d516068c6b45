"""BridgeCondition: what the bridge backbones (and the diffusion baseline) are conditioned on."""

from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass
class BridgeCondition:
    """Per-sample conditioning of a bridge backbone, batched like the latents.

    object_global (B, Dg): the object's global token;
    object_local (B, M, Dl): local object tokens, xyz (metres, object frame) in the first 3 channels, then features;
    anchors (B, k, 3): contact anchors (metres), farthest-point sample of the object points the source hand touches.
    """

    object_global: torch.Tensor
    object_local: torch.Tensor
    anchors: torch.Tensor

    @classmethod
    def from_tokens(cls, tokens: "ObjectTokens", anchors: torch.Tensor) -> "BridgeCondition":  # noqa: F821
        """From the object encoder's ObjectTokens and anchors (B, k, 3)."""
        return cls(tokens.global_, tokens.local_tokens(), anchors)

    @property
    def batch_size(self) -> int:
        return int(self.object_global.shape[0])

    def to(self, device: torch.device | str | None = None, dtype: torch.dtype | None = None) -> "BridgeCondition":
        """A copy with every tensor moved."""
        return BridgeCondition(*(t.to(device=device, dtype=dtype) for t in (self.object_global, self.object_local, self.anchors)))

    def select(self, index: torch.Tensor | slice) -> "BridgeCondition":
        """Rows ``index`` of every tensor (e.g. one object's rows, or a coupling's permutation)."""
        return BridgeCondition(self.object_global[index], self.object_local[index], self.anchors[index])

    def repeat_interleave(self, repeats: int) -> "BridgeCondition":
        """Each row repeated ``repeats`` times (K samples per condition)."""
        return BridgeCondition(*(t.repeat_interleave(repeats, dim=0) for t in (self.object_global, self.object_local, self.anchors)))

    def detach(self) -> "BridgeCondition":
        """The same tensors, detached (a frozen object encoder)."""
        return BridgeCondition(self.object_global.detach(), self.object_local.detach(), self.anchors.detach())
