"""The naive baseline: copy the palm pose (canonical palm frames coincide) and copy joints where fingers match.

Every hand's canonical palm frame means the same thing (palm centre, +z out of the palm, +y toward the
middle fingertip), so copying ``g[:9]`` puts the target palm where the source palm was. Joints are
copied by name, else position by position along each finger whose joint chain has the same length in
both hands (:func:`g2g.baselines.common.joint_correspondence`), clamped into the target's limits; every
other joint takes the target's open or mid-range value.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import torch

from g2g.baselines.common import joint_correspondence, repeat_samples, require_source_g
from g2g.config import ComponentConfig
from g2g.registry import register
from g2g.translator import TranslationQuery, TranslationResult, Translator


@dataclass
class NaiveConfig(ComponentConfig):
    """Options of the naive copy baseline."""

    unmatched: Literal["open", "mean"] = "open"
    """Value of target joints without a source counterpart: the open hand's, or the middle of the limits."""

    match_joints: bool = True
    """Copy joints by name / finger order; false: every target joint takes the `unmatched` value."""


@register("baseline", "naive", config=NaiveConfig)
class NaiveTranslator(Translator):
    """Palm pose copied in the canonical palm frame; joints copied by name or finger order, else open."""

    def __init__(self, cfg: NaiveConfig, source_hand: Any, target_hand: Any, **kwargs: Any) -> None:
        super().__init__(cfg, source_hand, target_hand)
        self.pairs = joint_correspondence(source_hand, target_hand) if cfg.match_joints else []

    def default_joints(self) -> torch.Tensor:
        """(dof,) target joints used where no source joint maps."""
        tgt = self.target_hand
        if self.cfg.unmatched == "mean":
            return tgt.joint_limits.mean(-1)
        return tgt.open_joints()

    def map_grasps(self, source_g: torch.Tensor) -> torch.Tensor:
        """(B, 9 + source dof) -> (B, 9 + target dof), joints within the target's limits."""
        tgt = self.target_hand
        source_g = source_g.to(device=tgt.device, dtype=tgt.dtype)
        q = self.default_joints().expand(source_g.shape[0], -1).clone()
        if self.pairs:
            ti = torch.tensor([t for t, _ in self.pairs], device=tgt.device)
            si = torch.tensor([s for _, s in self.pairs], device=tgt.device)
            q[:, ti] = source_g[:, 9 + si]
        return tgt.clamp(torch.cat([source_g[:, :9], q], dim=-1))

    def translate(self, query: TranslationQuery, num_samples: int = 1,
                  generator: torch.Generator | None = None, trajectory: bool = False) -> TranslationResult:
        source_g = require_source_g(query, self.source_hand, "naive")
        g, seconds = self.timed(self.map_grasps, source_g)
        return TranslationResult(g=repeat_samples(g, num_samples), seconds=seconds)
