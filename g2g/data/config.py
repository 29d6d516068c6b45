"""Configs of the grasp-dataset layer: synthesis, observations, training batches."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from typing import Literal

from g2g.config import check_ranges, to_dict, to_toml
from g2g.relevance import content_tree, relevant
from g2g.runtime import check_device_name



@dataclass
class SynthConfig:
    """DexGraspNet-style grasp synthesis (annealed MALA on a grasp energy), then the physics test."""

    root: str = relevant("data/g2g-default", scope=True)
    """Data root the dataset is written to (`g2g data synth --out` overrides it)."""
    hands: list[str] = relevant(default_factory=lambda: ["human", "allegro", "shadow"], scope=True)
    """Hands to synthesise for: registered names or hand spec TOML paths (`--hands` overrides it)."""
    objects: list[str] = relevant(default_factory=list, scope=True)
    """Object ids of the experiment's [objects] set to synthesise for; empty = every object of the set."""
    candidates: int = 96
    """Grasp candidates optimised in parallel per (hand, object) in the first round (the most in any round)."""
    iterations: int = 100
    """Optimiser iterations per round (DexGraspNet uses 6000; 100 fits the 2-core, 60-minute default dataset)."""
    rounds: int = 4
    """Most rounds of fresh candidates per (hand, object); stops early once num_valid pass."""
    adaptive_rounds: bool = True
    """Rounds after the first draw just enough candidates for the valid grasps still missing, at the yield so far."""
    num_valid: int = 64
    """Physics-valid grasps wanted per (hand, object)."""
    step_size: float = 0.005
    """Initial MALA step size (RMSProp-normalised gradient step, DexGraspNet: 0.005)."""
    joint_step_scale: float = 6.0
    """Joint steps are this many times the pose steps (DexGraspNet: 1; 6 closes the hands within 100 iterations)."""
    step_size_period: int = 5
    """Iterations between step-size decays by mu (DexGraspNet: 50 of 6000; 5 of 100 here)."""
    mu: float = 0.98
    """Step-size decay and gradient-EMA factor (DexGraspNet: 0.98)."""
    starting_temperature: float = 18.0
    """Initial Metropolis temperature (DexGraspNet: 18)."""
    temperature_decay: float = 0.95
    """Temperature multiplier per annealing period (DexGraspNet: 0.95)."""
    annealing_period: int = 3
    """Iterations between temperature decays (DexGraspNet: 30 of 6000; 3 of 100 here, ending near T = 3)."""
    switch_possibility: float = 0.1
    """Chance per iteration and contact of re-drawing it among the candidates (DexGraspNet: 0.5 over 6000 iterations)."""
    num_contacts: int = 4
    """Contact points chosen from the hand's contact candidates per grasp (DexGraspNet: 4)."""
    w_fc: float = 1.0
    """Weight of the force-closure energy ||c G||^2."""
    w_dis: float = 100.0
    """Weight of the contact-to-surface distance energy sum |sdf(contacts)|."""
    w_pen: float = 100.0
    """Weight of hand-object penetration (object SDF at hand points + object points inside the hand)."""
    w_spen: float = 10.0
    """Weight of self-penetration (keypoints of different fingers closer than spen_threshold)."""
    w_joints: float = 1.0
    """Weight of joint-limit violation."""
    spen_threshold: float = 0.018
    """Distance (m) under which two keypoints of different fingers count as self-penetrating."""
    object_points: int = 256
    """Object surface points tested against the hand for penetration."""
    hand_points: int = 512
    """Most hand surface points used in the energy (a fixed random subset; 0 = all)."""
    sdf_grid: int = 64
    """Resolution of the voxel-grid SDF the optimiser uses for mesh-SDF objects (0 = the exact SDF everywhere)."""
    init_distance: tuple[float, float] = (0.02, 0.05)
    """Range (m) of the initial palm-centre distance from the object surface, along its normal."""
    init_jitter_angle: float = 30.0
    """Most tilt (degrees) of the initial palm normal away from the inward surface normal."""
    init_close: tuple[float, float] = (0.0, 0.5)
    """Range of the initial joint blend from open (0) toward the middle of the joint range (1)."""
    init_joint_noise: float = 0.05
    """Std of initial joint noise, as a fraction of each joint's range."""
    seed: int = 0
    """Random seed; each (hand, object, round) gets its own stream derived from it."""
    device: str = relevant("auto", speed=True, legacy=True)
    """Torch device for the optimiser: 'auto' (CUDA when present), 'cpu', 'cuda', 'cuda:1'..."""
    jobs: int = relevant(0, speed=True, legacy=True)
    """(hand, object) pairs made in parallel worker processes, each on 1 torch thread with the physics test
    in-process (0 = one per CPU core; 1 = in this process, physics with its own worker pool)."""
    threads: int = relevant(0, speed=True, legacy=True)
    """torch intra-op threads with jobs = 1 (0 = the CPUs this process may run on, not torch's host-wide default)."""
    require_strict: bool = False
    """Count as valid (the files' `success`) only strictly successful grasps: six pushes AND penetration AND settle drift within PhysicsTestConfig's strict_* bounds."""
    require_unanimous: bool = relevant(False, neutral=False)
    """Count as valid only grasps whose every ensemble run passed (strictly, with require_strict); needs physics.ensemble >= 3. Drops the coin-toss grasps whose verdict a solver change flips (physics README, "Verdict flips"), at ensemble x the physics cost."""

    def __post_init__(self) -> None:
        check_ranges(
            self, candidates=">0", iterations=">=0", rounds=">=1", num_valid=">=0", step_size=">0",
            joint_step_scale=">=0", step_size_period=">=1", mu="(0,1]", starting_temperature=">0",
            temperature_decay="(0,1]", annealing_period=">=1", switch_possibility="[0,1]", num_contacts=">=1",
            w_fc=">=0", w_dis=">=0", w_pen=">=0", w_spen=">=0", w_joints=">=0", spen_threshold=">=0",
            object_points=">=1", hand_points=">=0", sdf_grid=">=0", init_distance=">=0", init_jitter_angle="[0,180]",
            init_close="[0,1]", init_joint_noise=">=0", jobs=">=0", threads=">=0",
        )

        check_device_name(self.device)
        if self.init_distance[0] > self.init_distance[1] or self.init_close[0] > self.init_close[1]:
            raise ValueError(f"ranges are (low, high): got init_distance={self.init_distance}, init_close={self.init_close}")

    def toml(self) -> str:
        """The resolved config as TOML (stored in every grasp file)."""
        return to_toml(self)

    def digest(self) -> str:
        """Short hash of the fields that change what one grasp file holds (g2g.relevance: no speed or scope fields)."""
        data = content_tree(SynthConfig, to_dict(self))
        return hashlib.sha1(json.dumps(data, sort_keys=True).encode()).hexdigest()[:12]


@dataclass
class ObservationConfig:
    """What the encoder sees of a grasp: hand and object point clouds (and contact anchors)."""

    kind: Literal["surface", "depth"] = "surface"
    """'surface': points sampled from the whole posed hand; 'depth': one ray-cast view, segmented."""
    hand_points: int = 2048
    """Hand points per observation (re-sampled with replacement when fewer are visible)."""
    object_points: int = 2048
    """Object points per observation."""
    noise: float = 0.0
    """Std (m) of Gaussian noise added to observed points (depth kind)."""
    image_size: int = 96
    """Depth image side in pixels (depth kind)."""
    fov: float = 0.0
    """Camera field of view in degrees (depth kind); 0 = fit: the image spans view_scale x the object's radius."""
    view_scale: float = 2.5
    """With fov = 0, the image half-width covers this many object bounding radii (hand around it included)."""
    camera_distance: tuple[float, float] = (0.35, 0.5)
    """Range (m) of the random camera's distance to the object origin (depth kind)."""
    ray_engine: Literal["torch", "trimesh", "embree", "triangle"] = "trimesh"
    """Depth ray caster: 'torch' Moller-Trumbore, 'trimesh' (embree if embreex is installed), 'embree', 'triangle' (trimesh's pure Python)."""
    anchor_threshold: float = 0.005
    """Object points this close (m) to the nearest hand point are contacts (paper: 5 mm)."""
    num_anchors: int = 5
    """Contact anchors kept by farthest-point sampling (paper: 5)."""

    def __post_init__(self) -> None:
        check_ranges(self, hand_points=">=1", object_points=">=1", noise=">=0", image_size=">=1", fov="[0,180)",
                     view_scale=">0", camera_distance=">0", anchor_threshold=">=0", num_anchors=">=1")


@dataclass
class LoaderConfig:
    """Per-object training minibatches of unpaired source and target grasps."""

    batch_size: int = 256
    """Source grasps and target grasps per object batch (authors: 256 each)."""
    successful_only: bool = True
    """Draw only grasps that passed the physics test."""
    min_grasps: int = 1
    """Objects with fewer usable grasps for either hand are skipped."""
    object_points: int = 2048
    """Points of the object point cloud given with each batch."""
    descriptors: bool = True
    """Attach each registered cost's per-grasp descriptors (cached on disk beside the dataset)."""
    costs: list[str] = field(default_factory=list)
    """Cost names whose descriptors are attached; empty = every registered built-in cost."""
    seed: int = 0
    """Random seed of the batch sampler."""
    observation: ObservationConfig = field(default_factory=ObservationConfig)
    """How each grasp is observed."""

    def __post_init__(self) -> None:
        check_ranges(self, batch_size=">=1", min_grasps=">=0", object_points=">=1")
