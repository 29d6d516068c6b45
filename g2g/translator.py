"""The one interface every grasp-translation method implements: g2g's bridge, the diffusion baseline, every baseline.

A paper table row is then a translator plus its config; evaluation, sweeps, reports and the viewer
never special-case a method::

    translator = registry.build("baseline", cfg, source_hand=src, target_hand=tgt)
    translator.fit(dataset, run_dir)                  # learners train (or load); others do nothing
    result = translator.translate(query, num_samples=8)
    result.g                                          # (B, K, 9 + target dof), object frame
"""

from __future__ import annotations

import abc
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch


@dataclass
class TranslationQuery:
    """B observed grasps of one source hand on one object: what a translator is given."""

    object_id: str
    """Id of the grasped object in its object set."""
    obj: Any
    """The GraspObject (mesh, SDF), object frame = the frame of every point and grasp here."""
    observation: Any
    """g2g.data.observe.Observation of the B source grasps: hand_points (B, Nh, 3), object_points (B, No, 3),
    anchors (B, k, 3), anchor_count (B,)."""
    source_g: torch.Tensor | None = None
    """(B, 9 + source dof) source grasp parameters when known. The retargeting baselines need them (they
    retarget keypoints); g2g's bridge reads only the observation."""

    def __len__(self) -> int:
        return int(self.observation.hand_points.shape[0])


@dataclass
class TranslationResult:
    """K translated grasps per query grasp, and what it took."""

    g: torch.Tensor
    """(B, K, 9 + target dof) target grasps, object frame, joints within limits."""
    seconds: float
    """Wall-clock seconds for the whole query (all B x K grasps)."""
    trajectory: torch.Tensor | None = None
    """(B, K, S + 1, 9 + target dof) decoded grasp at every integration step, when asked for and the method has one."""
    extras: dict[str, Any] = field(default_factory=dict)
    """Method-specific outputs (latents, objective values...)."""

    @property
    def seconds_per_grasp(self) -> float:
        n = int(self.g.shape[0] * self.g.shape[1])
        return self.seconds / max(1, n)


class Translator(abc.ABC):
    """Base of grasp translators. Subclasses set ``source_hand``/``target_hand`` and implement ``translate``."""

    #: True when ``fit`` learns from data (the bridge, diffusion, crossdex); False for optimisers/heuristics.
    learns: bool = False

    def __init__(self, cfg: Any, source_hand: Any, target_hand: Any, **kwargs: Any) -> None:
        self.cfg = cfg
        self.source_hand = source_hand
        self.target_hand = target_hand

    def fit(self, data: Any = None, run_dir: str | Path | None = None) -> None:
        """Learn from a GraspDataset (source and target grasps); nothing to do for methods that do not learn."""

    @abc.abstractmethod
    def translate(self, query: TranslationQuery, num_samples: int = 1,
                  generator: torch.Generator | None = None, trajectory: bool = False) -> TranslationResult:
        """``num_samples`` target grasps for each of the query's B source grasps."""

    def timed(self, fn: Any, *args: Any, **kwargs: Any) -> tuple[Any, float]:
        """``fn(*args, **kwargs)`` and its wall-clock seconds (CUDA synchronised when on a GPU)."""
        if torch.cuda.is_available():
            torch.cuda.synchronize()
        start = time.perf_counter()
        out = fn(*args, **kwargs)
        if torch.cuda.is_available():
            torch.cuda.synchronize()
        return out, time.perf_counter() - start
