"""The experiment config: every component's Config composed into one tree.

Presets in ``conf/*.toml`` override these defaults; ``--set a.b=v`` overrides
those. Every run saves the fully resolved tree beside its outputs.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from g2g.config import component
from g2g.data.config import LoaderConfig, SynthConfig
from g2g.ot import OTConfig
from g2g.physics.config import PhysicsTestConfig


@dataclass
class BridgeConfig:
    """The Schrödinger bridge between source and target latents, and its coupling."""

    sigma: float = 0.1
    """Brownian-bridge noise scale of [SF]²M (the authors' model_config uses 0.1)."""
    cost: Any = component("cost", "pose")
    """OT ground cost that couples source and target grasps (registry kind 'cost')."""
    ot: OTConfig = field(default_factory=OTConfig)
    """Minibatch OT solver and pair sampling."""


@dataclass
class ExperimentConfig:
    """One g2g experiment: hands, objects, physics, data, bridge."""

    seed: int = 0
    """Global random seed."""
    output_dir: str = "runs/default"
    """Where the run writes its outputs (and its resolved config.toml)."""
    hand_path: list[str] = field(default_factory=list)
    """Folders of hand spec .toml files searched for hand names that are not registered (as $G2G_HAND_PATH)."""
    source_hand: Any = component("hand", "human")
    """Hand whose observed grasps are translated (registry kind 'hand')."""
    target_hand: Any = component("hand", "allegro")
    """Hand that the translated grasps are for (registry kind 'hand')."""
    objects: Any = component("object_set", "procedural")
    """Object set grasped in the experiment (registry kind 'object_set')."""
    physics: PhysicsTestConfig = field(default_factory=PhysicsTestConfig)
    """The six-push physics success test."""
    data: SynthConfig = field(default_factory=SynthConfig)
    """Grasp-dataset synthesis (g2g data synth)."""
    loader: LoaderConfig = field(default_factory=LoaderConfig)
    """Per-object training minibatches."""
    bridge: BridgeConfig = field(default_factory=BridgeConfig)
    """Bridge model and its OT coupling."""

    @staticmethod
    def before_load(data: dict[str, Any], source: str) -> None:
        """Add the hand_path folders before the hand names in the config are looked up."""
        folders = data.get("hand_path", [])
        if not isinstance(folders, list) or not all(isinstance(f, str) for f in folders):
            from g2g.config import ConfigError

            raise ConfigError(f"wrong type for 'hand_path' in {source}: expected a list of folder paths, got {folders!r}")
        if folders:
            from g2g.hands import add_hand_folder

            for folder in folders:
                add_hand_folder(folder)
