"""EvalConfig: which test grasps are translated, how many samples each, which metrics, the oracle."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

from g2g.relevance import relevant


@dataclass
class EvalConfig:
    """Evaluation of a translation run (the [eval] table of the experiment config)."""

    split: Literal["test", "train", "all"] = "test"
    """Objects evaluated: the object set's test split (the paper's unseen objects), train, or all."""
    source_grasps: int = 16
    """Source grasps per object to translate (drawn with `seed` from the source hand's dataset file; 0 = all)."""
    source_success_only: bool = True
    """Draw source grasps only among those that passed the physics test."""
    samples_per_grasp: int = 4
    """Translated target grasps per source grasp (K); the oracle draws as many dataset grasps."""
    max_objects: int = 0
    """Evaluate at most this many objects of the split (0 = all); for smoke runs."""
    seed: int = 0
    """Seed of the source-grasp and oracle draws."""
    metrics: list[str] = field(default_factory=list)
    """Registered metric names to compute (g2g list metric); empty = every registered metric."""
    options: dict[str, Any] = field(default_factory=dict)
    """Per-metric Config fields, e.g. [eval.options.gwh_iou_6d] num_samples = 20000."""
    oracle: bool = True
    """Also score the target hand's own dataset grasps on the same objects (the best the data allows)."""
    physics_workers: int = relevant(0, speed=True, legacy=True)
    """Worker processes of the physics test (0 = physics.workers)."""
    contact_threshold: float = 0.005
    """Distance (m) under which an object surface sample belongs to a grasp's contact map."""
    records: bool = True
    """Write per-grasp records (JSON lines) beside the metrics, for the viewer."""
