"""The experiment config: every component's Config composed into one tree.

Presets in ``conf/*.toml`` override these defaults; ``--set a.b=v`` overrides
those. Every run saves the fully resolved tree beside its outputs. Each stage takes the typed config
of the component it uses from here (one fact, one place): synthesis ``objects``/``physics``/``data``,
the VAEs ``vae`` and ``train.vae``, the bridge ``bridge`` and ``train.bridge``, and so on.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

from g2g.bridge.diffusion import DiffusionConfig
from g2g.config import component
from g2g.data.config import LoaderConfig, SynthConfig
from g2g.models.object_encoder import ObjectEncoderConfig
from g2g.models.vae import VAEConfig
from g2g.eval.config import EvalConfig
from g2g.ot import OTConfig
from g2g.physics.config import PhysicsTestConfig
from g2g.train.config import TrainerConfig
from g2g.relevance import relevant


# The configs of two options beyond the paper live here, below g2g.method that runs them (g2g/layers.py).


@dataclass
class RefineConfig:
    """How translated grasps are refined before they are stored and judged (``steps = 0``: not at all)."""

    steps: int = 0
    """Gradient steps per grasp; 0 keeps the translator's grasps as they are (the paper's method)."""
    step_size: float = 0.002
    """Pose step (m for the root translation) of the RMS-normalised gradient step, as in the synthesis."""
    joint_step_scale: float = 6.0
    """Joint steps are this many times the pose steps (the synthesis' default)."""
    num_contacts: int = 4
    """Contact candidates per grasp pulled onto the surface: the ones nearest it at the start."""
    sdf_grid: int = relevant(0, neutral=0)
    """Refinement asks a resolution^3 lattice of the object's SDF (g2g.objects.sdfgrid, kept under G2G_CACHE) instead
    of its exact mesh SDF; 0 = the exact SDF. At 64: 5.5x faster on mug_001 (64 grasps, 30 steps), the same energies."""

    def __post_init__(self) -> None:
        from g2g.config import check_ranges

        check_ranges(self, steps=">=0", step_size=">0", joint_step_scale=">=0", num_contacts=">=1", sdf_grid=">=0")
        if self.sdf_grid == 1:
            raise ValueError("'sdf_grid' must be 0 (the exact SDF) or a lattice of >= 2 points an axis, got 1")


@dataclass
class GuidanceConfig:
    """Guidance of the bridge's sampler by the object-contact energy (``steps = 0``: off, the paper's sampler)."""

    steps: int = 0
    """The last this many sampler steps are guided; 0 = off."""
    scale: float = 1.0
    """Length of a guided step per unit time, in standardised latent units (RMS over dimensions): a step moves a
    sample by scale * dt (1.0: the best of 0.5, 1, 2, 4 on the shipped pairs' probes, docs/METHOD.md)."""
    num_contacts: int = 4
    """Contact candidates per grasp in the contact-distance energy: those nearest the surface."""
    w_fc: float = relevant(0.0, neutral=0.0)
    """Weight of synthesis' force-closure term (the squared net wrench of unit normals at those contacts) in the
    guided energy; 0 = contact and penetration only (synthesis itself uses [data] w_fc = 1)."""
    candidates: int = relevant(1, neutral=1)
    """Best-of-K selection (g2g.method.select): draw this many candidates for every requested sample and keep the one
    whose grasp has the lowest contact energy (this table's, with the [data] weights); 1 = off. Any method; with or
    without guided steps."""

    select_contacts: int = relevant(0, neutral=0)
    """Contact candidates in best of K's contact-distance term (those nearest the surface); 0 = num_contacts, the
    guided steps' count. 8 picked passing grasps more often than 4 on judged candidates (bench/selection_study.py)."""

    sdf_grid: int = relevant(0, neutral=0)
    """Guided steps and best of K ask a resolution^3 lattice of the object's SDF (g2g.objects.sdfgrid, kept under
    G2G_CACHE) instead of its exact mesh SDF; 0 = the exact SDF. At 64 (synthesis' [data] sdf_grid) the lattice is
    within 0.2 mm of the exact SDF near the surface (95th percentile) and answers 30-50x faster."""

    def __post_init__(self) -> None:
        from g2g.config import check_ranges

        check_ranges(self, steps=">=0", scale=">=0", num_contacts=">=1", w_fc=">=0", candidates=">=1",
                     select_contacts=">=0", sdf_grid=">=0")
        if self.sdf_grid == 1:
            raise ValueError("'sdf_grid' must be 0 (the exact SDF) or a lattice of >= 2 points an axis, got 1")


@dataclass
class BridgeConfig:
    """The Schrödinger bridge between source and target latents, its networks, coupling and sampler."""

    sigma: float = 0.1
    """Brownian-bridge noise scale of [SF]²M (the authors' model_config uses 0.1), in standardised latent units."""
    cost: Any = component("cost", "pose")
    """OT ground cost that couples source and target grasps (registry kind 'cost')."""
    ot: OTConfig = field(default_factory=OTConfig)
    """Minibatch OT solver and pair sampling."""
    ot_reg_from_sigma: bool = False
    """With ot.method = 'sinkhorn': use the entropic regulariser that [SF]²M's bridge implies, 2σ² (torchcfm's
    choice), instead of ot.reg. The exact solver ignores it."""
    backbone: Any = component("bridge_net", "uvit")
    """Network of v_θ and s_θ (registry kind 'bridge_net': 'uvit' as in the paper, 'mlp' for fast CPU presets)."""
    shared_trunk: bool = False
    """One backbone with two heads for v_θ and s_θ instead of two networks (the paper: two)."""
    sampler: Any = component("sampler", "euler_maruyama")
    """Integrator used at inference (registry kind 'sampler'), with its step count."""
    standardise_latents: bool = True
    """Work in per-dimension standardised VAE latents (σ then means the same for every VAE); false: raw latents."""

    def __post_init__(self) -> None:
        if not self.sigma > 0 or self.sigma == float("inf"):  # nan fails the first test
            raise ValueError(f"sigma must be a finite number > 0, got {self.sigma}")


@dataclass
class DiffusionBaselineConfig(DiffusionConfig):
    """The diffusion baseline: schedule and sampler (below) and its network."""

    backbone: Any = component("bridge_net", "uvit")
    """Network of ε_θ (same family as the bridge's)."""


@dataclass
class TrainConfig:
    """Training of each stage: one trainer config per stage, and the batch shapes."""

    vae: TrainerConfig = field(default_factory=lambda: TrainerConfig(steps=20000, lr=3e-4, ema_start=0))
    """The per-hand VAEs (paper: 18 epochs, batch 256, lr 3e-4)."""
    objects: TrainerConfig = field(default_factory=lambda: TrainerConfig(steps=5000, lr=3e-4, ema_start=0))
    """Object-encoder pretraining by autoencoding."""
    bridge: TrainerConfig = field(default_factory=lambda: TrainerConfig(steps=20000, lr=2e-4, warmup_steps=256))
    """The bridge nets (paper Table 10: 20k steps, lr 2e-4, warmup 256, clip 1, EMA 0.999 from step 10k)."""
    diffusion: TrainerConfig = field(default_factory=lambda: TrainerConfig(steps=20000, lr=2e-4, warmup_steps=256))
    """The diffusion baseline (trained like the bridge)."""
    vae_batch_size: int = 256
    """Grasps per VAE step (paper: 256)."""
    objects_batch_size: int = 32
    """Object clouds per object-encoder step."""
    vae_rotate: bool = False
    """Turn each VAE training grasp (hand points and g together) by a random rotation about the object origin, so
    the encoder reads the palm pose from the points rather than from where grasps usually sit (surface kind)."""
    objects_per_step: int = 2
    """Objects per bridge/diffusion step; each brings loader.batch_size source and target grasps (the OT minibatch)."""

    def __post_init__(self) -> None:
        for name in ("vae_batch_size", "objects_batch_size", "objects_per_step"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")


@dataclass
class ExperimentConfig:
    """One g2g experiment: hands, objects, physics, data, models, training, method."""

    seed: int = 0
    """Global random seed."""
    output_dir: str = "runs/default"
    """Where the run writes its outputs: one folder per stage (vae-HAND, objects, bridge, diffusion, eval)."""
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
    """Grasp-dataset synthesis (g2g data synth) and where the dataset lives."""
    loader: LoaderConfig = field(default_factory=LoaderConfig)
    """Per-object training minibatches and how grasps are observed."""
    vae: VAEConfig = field(default_factory=VAEConfig)
    """Per-hand VAE: hand point-cloud encoder, latent MLPs, loss weights."""
    object_encoder: ObjectEncoderConfig = field(default_factory=ObjectEncoderConfig)
    """Object tokens (one global, M local) that condition the bridge."""
    bridge: BridgeConfig = field(default_factory=BridgeConfig)
    """Bridge model, its OT coupling and its sampler."""
    diffusion: DiffusionBaselineConfig = field(default_factory=DiffusionBaselineConfig)
    """The diffusion baseline over target latents."""
    train: TrainConfig = field(default_factory=TrainConfig)
    """Training of every stage."""
    method: Literal["bridge", "diffusion", "baseline"] = "bridge"
    """Which translator a run evaluates: g2g's bridge, the diffusion baseline, or the [baseline] below."""
    baseline: Any = component("baseline", "naive")
    """The baseline translator used when method = 'baseline' (registry kind 'baseline')."""
    eval: EvalConfig = field(default_factory=EvalConfig)
    """Evaluation: test split, source grasps and samples per object, metrics, the oracle."""
    refine: RefineConfig = relevant(default_factory=RefineConfig, irrelevant_when={"refine.steps": 0})
    """Test-time refinement of the translated grasps on the object (off by default; beyond the paper)."""
    guidance: GuidanceConfig = relevant(default_factory=GuidanceConfig, irrelevant_when={"guidance.steps": 0, "guidance.candidates": 1})
    """Physics-guided sampling: the bridge's last sampler steps follow the object-contact energy (off by default;
    beyond the paper)."""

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
