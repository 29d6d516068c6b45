"""Two reference translators that any learned method must beat (issue 8's "done when"):

* ``RandomLatentTranslator``: decode random target latents (z ~ N(0, I) in the bridge's standardised units),
  i.e. what the target VAE produces with no information from the source;
* ``PalmCopyTranslator``: the target hand at the source's palm pose (both hands' canonical palm frames agree
  by convention) with the target's mean training joints.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import torch

from g2g.translator import TranslationQuery, TranslationResult, Translator

if TYPE_CHECKING:
    from g2g.method.runs import TrainedParts


class RandomLatentTranslator(Translator):
    """Dec_target(z), z ~ N(0, I) standardised: the target hand's prior, ignoring the source."""

    def __init__(self, parts: TrainedParts) -> None:
        super().__init__(parts.cfg, parts.src_hand, parts.tgt_hand)
        self.parts = parts

    @torch.no_grad()
    def translate(self, query: TranslationQuery, num_samples: int = 1, generator: torch.Generator | None = None,
                  trajectory: bool = False) -> TranslationResult:
        def run() -> torch.Tensor:
            std = self.parts.tgt_std
            z = torch.randn(len(query) * num_samples, std.mean.shape[0], generator=generator, device=std.mean.device)
            return self.parts.tgt_vae.decode(std.inverse(z))

        g, seconds = self.timed(run)
        return TranslationResult(g.reshape(len(query), num_samples, -1).cpu(), seconds)


class PalmCopyTranslator(Translator):
    """Target palm frame = source palm frame; joints = the target's mean over its training grasps."""

    def __init__(self, source_hand: Any, target_hand: Any, mean_joints: torch.Tensor) -> None:
        super().__init__(None, source_hand, target_hand)
        self.mean_joints = torch.as_tensor(mean_joints, dtype=torch.float32)

    def translate(self, query: TranslationQuery, num_samples: int = 1, generator: torch.Generator | None = None,
                  trajectory: bool = False) -> TranslationResult:
        if query.source_g is None:
            raise ValueError("PalmCopyTranslator needs query.source_g (the source grasps)")

        def run() -> torch.Tensor:
            pose = query.source_g[:, :9].float()
            q = self.mean_joints.expand(pose.shape[0], -1)
            g = torch.cat([pose, q], -1)
            return g[:, None].expand(-1, num_samples, -1).clone()

        g, seconds = self.timed(run)
        return TranslationResult(g, seconds)
