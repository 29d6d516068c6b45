"""Configuration of the physics success test (defaults = the paper's / GenDexGrasp's protocol)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from g2g import registry
from g2g.config import check_ranges
from g2g.relevance import relevant

#: Push directions, in this order everywhere (records, displacement vectors).
DIRECTIONS: tuple[str, ...] = ("+x", "-x", "+y", "-y", "+z", "-z")

#: Hand root shift directions of ensemble runs 1, 2, ... (the same for every ensemble size, so a
#: larger ensemble extends a smaller one): the six axes in opposite pairs, then the cube diagonals.
ENSEMBLE_DIRECTIONS: tuple[tuple[float, float, float], ...] = (
    (1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1),
    (1, 1, 1), (-1, -1, -1), (1, -1, 1), (-1, 1, -1), (1, 1, -1), (-1, -1, 1), (-1, 1, 1), (1, -1, -1),
)


@dataclass
class SapienEngineConfig:
    """Settings of the SAPIEN (CPU PhysX) engine alone; the protocol lives in [physics]."""

    position_iterations: int = 8
    """PhysX solver position iterations."""

    velocity_iterations: int = 1
    """PhysX solver velocity iterations (GenDexGrasp: 0; 1 halves allegro's verdict flips under solver changes, physics README)."""

    friction_every_iteration: bool = True
    """PhysX TGS: solve friction in every position iteration (SAPIEN's default) instead of only the last ones (PhysX's default)."""

    enhanced_determinism: bool = False
    """PhysX enhanced determinism (not needed: every grasp gets a fresh scene)."""

    contact_offset: float = 0.002
    """PhysX contact offset (m) of every shape."""

    max_depenetration_velocity: float = 0.05
    """Cap on the speed (m/s) PhysX uses to push interpenetrating bodies apart. GenDexGrasp: 1000 (instant), which kicks
    the object out of a stored grasp's millimetres of overlap in one step, in a direction set by solver details; 0.05
    resolves 5 mm in about 0.1 s (physics README, "Verdict flips")."""

    bounce_threshold: float = 0.2
    """Relative speed (m/s) below which contacts do not bounce (GenDexGrasp: 0.2)."""

    def __post_init__(self) -> None:
        check_ranges(self, position_iterations=">=1", velocity_iterations=">=0", contact_offset=">=0",
                     max_depenetration_velocity=">0", bounce_threshold=">=0")


@dataclass
class MujocoEngineConfig:
    """Settings of the MuJoCo engines (CPU MuJoCo and MuJoCo Warp: one MJCF scene); the protocol lives in [physics].

    Defaults measured on 38 stored allegro grasps against SAPIEN's verdicts: MuJoCo's default soft friction
    (impratio 1) lets held objects creep out (7 vs 20 passes, 61 % agreement); impratio 10 with contacts as
    stiff as the step allows (solref time constant = 2 physics steps) gives 19 vs 20 passes and 76 % (impratio
    50: 71 %). multiccd gives several contacts per convex pair."""

    impratio: float = relevant(10.0)
    """Ratio of frictional to normal constraint impedance (MuJoCo's impratio; > 1 makes friction stiffer)."""
    solref_steps: float = relevant(2.0)
    """Contact solref time constant in physics steps (timestep / substeps each); MuJoCo needs >= 2 for stability."""
    solref_damping: float = relevant(1.0)
    """Contact solref damping ratio (1 = critical)."""
    solimp: tuple[float, float, float] = relevant((0.9, 0.95, 0.001))
    """Contact solimp (dmin, dmax, width in m): MuJoCo's default impedance curve."""
    margin: float = relevant(0.0)
    """Contact margin (m): geoms closer than this already generate contacts."""
    cone: Literal["elliptic", "pyramidal"] = relevant("elliptic")
    """Friction cone model."""
    iterations: int = relevant(50)
    """Constraint solver iterations (Newton)."""
    multiccd: bool = relevant(True)
    """Several contacts per convex-convex pair (multi-point CCD) instead of one."""

    def __post_init__(self) -> None:
        check_ranges(self, impratio=">=1", solref_steps=">0", solref_damping=">0", margin=">=0", iterations=">=1")
        if not (0 < self.solimp[0] <= self.solimp[1] < 1 and self.solimp[2] > 0):
            raise ValueError(f"'solimp' must be (dmin, dmax, width) with 0 < dmin <= dmax < 1 and width > 0, got {self.solimp!r}")


def _old_deterministic(value: object) -> str:
    """The determinism that ``deterministic = true / false`` (before 2026-12-25) meant: "all" / "none"."""
    if not isinstance(value, bool):
        raise ValueError("expected true or false")
    return "all" if value else "none"


@dataclass
class MujocoWarpConfig:
    """MuJoCo Warp judge settings ([physics.mujoco_warp]); the protocol itself is [physics]'s."""

    worlds: int = relevant(4096, speed=True)
    """Worlds simulated together: a batch settles this many grasp runs, then their pushes refill the same worlds."""

    device: str = relevant("", speed=True)
    """Warp device ("cuda:0", "cpu"); "" = Warp's default (the first GPU, else the CPU)."""

    prepare_device: str = relevant("auto", speed=True)
    """Torch device of each grasp's preparation (runner.prepare: root pose, squeeze targets, penetration): "auto" =
    Warp's device when it is a GPU that torch sees, else the CPU; or a torch device ("cpu", "cuda:1"). The same
    arithmetic on another device; a mesh object's SDF searches its candidate faces otherwise off the CPU
    (g2g/objects/sdf.py), which can move a rare point by a fraction of a millimetre."""

    contacts_per_pair: int = 4
    """Contacts budgeted per touching (hand geom, object part) pair (multiccd makes up to 4 per convex pair)."""

    parts_per_geom: int = 3
    """Object parts one hand geom is budgeted to touch at once: nconmax = contacts_per_pair x hand geoms x min(parts, this)."""

    rows_per_contact: int = 3
    """Constraint rows per contact (3: elliptic cone, condim 3): njmax = this x nconmax + the hand's limited joints."""

    grow_on_overflow: int = relevant(2, speed=True)
    """Rerun a batch whose contact/constraint buffers overflowed with both doubled, at most this many times; then raise."""

    cuda_graph: bool = relevant(True, speed=True)
    """Replay one control step (damping + substeps) as a captured CUDA graph (CUDA devices; ignored on the CPU)."""

    determinism: Literal["all", "contacts", "none"] = relevant("contacts")
    """MuJoCo Warp's determinism (opt.deterministic): "all" sorts contacts, orders constraint rows canonically and makes
    float atomics order-invariant, so a record depends only on its grasp, bit for bit, as on the CPU; "contacts" sorts
    contacts alone (sums of float atomics may round differently run to run); "none" neither. On an H200 at 16384 worlds
    (allegro, box_000) one physics step took 17.5 ms with "all", 4.9 with "contacts", 4.8 with "none": the ordered
    atomics are the cost. With "contacts" the stored test grasps agree with CPU MuJoCo on 99.6-99.9 % of paper verdicts
    (docs/PERFORMANCE.md, P3)."""

    #: Keys renamed since files were written (stage configs and data roots before 2026-12-25 hold
    #: ``deterministic = true``): old key -> (new key, old value -> new value).
    RENAMED_KEYS = {"deterministic": ("determinism", _old_deterministic)}

    def __post_init__(self) -> None:
        check_ranges(self, worlds=">=1", contacts_per_pair=">=1", parts_per_geom=">=1", rows_per_contact=">=1",
                     grow_on_overflow=">=0")
        if self.determinism not in ("all", "contacts", "none"):
            raise ValueError(f"'determinism' must be \"all\", \"contacts\" or \"none\", got {self.determinism!r}")
        if self.prepare_device != "auto":
            import torch

            try:
                torch.device(self.prepare_device)
            except (RuntimeError, TypeError):
                raise ValueError(f"'prepare_device' must be \"auto\" or a torch device (\"cpu\", \"cuda:0\"), "
                                 f"got {self.prepare_device!r}") from None


#: PhysicsTestConfig keys that moved into an engine's table: old flat key -> (table, key). Files written
#: before the move (data roots' synth.toml, stage configs, pretrained packages) and `--set physics.KEY`
#: still load.
MOVED_KEYS: dict[str, tuple[str, str]] = {name: ("sapien", name) for name in (
    "position_iterations", "velocity_iterations", "friction_every_iteration", "enhanced_determinism",
    "contact_offset", "max_depenetration_velocity", "bounce_threshold")}


@dataclass
class PhysicsTestConfig:
    """The six-push grasp success test: settle, then six pushes from the same settled state.

    The fields here are the protocol, the same for every engine; each engine's own settings are in its
    table ([physics.sapien], [physics.mujoco]). ``engine`` picks who judges (g2g.physics.judging)."""

    engine: str = relevant("sapien", neutral="sapien")
    """Physics engine that runs the protocol (registry kind 'physics_engine'): 'sapien' (CPU PhysX, the tables'
    judge), 'mujoco' (CPU MuJoCo, the cross-check) or 'mujoco_warp' (MuJoCo Warp on the GPU)."""

    timestep: float = 1.0 / 60.0
    """Control step in seconds (GenDexGrasp/IsaacGym dt); each one is split into `substeps` PhysX steps."""

    substeps: int = 2
    """PhysX steps per control step (IsaacGym substeps)."""

    settle_steps: int = 200
    """Control steps of settling (hand driven to the squeezed targets, no push) before the trials (GenDexGrasp: 200)."""

    relax_steps: int = 20
    """Same start for every trial: the state is packed `relax_steps` before the end of settling and EVERY trial (the first too) unpacks it and runs these free steps before its push (an unpack resets PhysX's contact cache, which kicks the object by up to ~1 mm; the free steps let that die out). 0 = the old protocol (first trial straight from settling, the others from the unpacked state)."""

    settle_min_steps: int = 40
    """Settling may end early after this many control steps once every grasp in a batch is at rest."""

    settle_tol: float = 1e-3
    """Rest test for early settling: object speed (m/s) and hand joint speeds (rad/s) below this value."""

    push_accel: float = 0.5
    """Push acceleration in m/s^2; the force on the object is mass * push_accel."""

    push_steps: int = 60
    """Control steps per push trial (the paper: 60)."""

    threshold: float = 0.02
    """A trial fails if the object's centre moves more than this (m) from the settled state."""

    stiffness: float = 400.0
    """Hand joint PD drive stiffness (N m/rad)."""

    damping: float = 400.0
    """Hand joint PD drive damping (N m s/rad)."""

    max_joint_velocity: float = 0.8
    """Hand joint speed limit (rad/s), GenDexGrasp's dof 'velocity' property."""

    hand_density: float = 10000.0
    """Hand link density (kg/m^3): link masses/inertias are recomputed from the collision shapes (GenDexGrasp); 0 keeps the URDF inertials."""

    merge_fixed_links: bool = True
    """Merge links on fixed joints into their parents before simulating (same shapes, fewer articulation links)."""

    armature: float = 0.01
    """Hand joint armature (added joint-space inertia, kg m^2), GenDexGrasp's IsaacGym asset setting."""

    force_limit: float = 1e6
    """Hand joint drive force/torque limit."""

    squeeze: float = 0.1
    """Closing offset (rad) added to the drive target of each joint that moves near-contact hand points toward the object."""

    squeeze_distance: float = 0.005
    """Hand surface points closer than this to the object (sdf, m) count as touching for the squeeze (GenDexGrasp: 5 mm)."""

    friction: float = 10.0
    """Static and dynamic friction coefficient of hand and object."""

    density: float = 10000.0
    """Object density (kg/m^3); sets the object's mass and inertia."""

    object_linear_damping: float = 10.0
    """Object linear damping."""

    object_angular_damping: float = 100.0
    """Object angular damping."""

    hand_self_collision: bool = False
    """Whether links of the hand collide with each other."""

    flung_distance: float = 0.1
    """An object that moves more than this (m) while settling is 'flung' (a failed grasp)."""

    strict_max_penetration: float = 0.005
    """Strict success: the hand's collision geometry may lie at most this deep (m) inside the object at the stored grasp (exact depth, g2g.physics.penetration; 5 mm as DRO-Grasp's/GenDexGrasp's depth check)."""

    strict_max_drift: float = 0.01
    """Strict success: the object may move at most this far (m) while settling, stored grasp -> settled state."""

    strict_max_rotation: float = 0.2618
    """Strict success: the object may turn at most this much (rad; 0.2618 = 15 deg) while settling."""

    exact_penetration: bool = True
    """Measure penetration on the hand's collision primitives (seeds + projected refinement, g2g.physics.penetration) instead of only its 2048 surface points (a lower bound)."""

    early_stop: bool = True
    """End a push once the object is past the threshold (checked every 10 steps) and skip the remaining trials (their displacements are NaN)."""

    early_pass: bool = False
    """Opt-in speed-up, NOT the paper's protocol: end a push after >= 20 steps once displacement + 3 x speed x remaining time < threshold/4."""

    ensemble: int = relevant(1, neutral=1)
    """Verdict by majority over this many runs of each grasp (odd): run 0 is the grasp as stored, run m >= 1 has the hand root shifted by `ensemble_jitter` along a fixed direction (ENSEMBLE_DIRECTIONS). 1 = the paper's single run. Settling picks one of several nearby contact configurations for grasps that need it to find their contacts, so one run's verdict on such a grasp is a coin toss that any solver change re-tosses; the majority is the verdict's mode (k x the cost; physics README, "Verdict flips")."""

    ensemble_jitter: float = relevant(0.0005, irrelevant_when={"ensemble": 1})
    """Hand root shift (m) of ensemble runs m >= 1: well below the stored grasps' own millimetres of overlap."""

    batch_size: int = relevant(16, speed=True, legacy=True)
    """Grasps per task sent to a worker process (each grasp still gets its own fresh scene)."""

    workers: int = relevant(0, speed=True, legacy=True)
    """Worker processes; 0 = one per CPU core, 1 = run in this process."""

    sapien: SapienEngineConfig = relevant(default_factory=SapienEngineConfig, flatten=True)
    """SAPIEN (PhysX) settings; they were [physics] keys before the engine tables, and still load from there."""
    mujoco: MujocoEngineConfig = relevant(default_factory=MujocoEngineConfig, only_when={"engine": ("mujoco", "mujoco_warp")})
    """MuJoCo contact and solver settings (CPU MuJoCo and MuJoCo Warp)."""
    mujoco_warp: MujocoWarpConfig = relevant(default_factory=MujocoWarpConfig, only_when={"engine": "mujoco_warp"})
    """MuJoCo Warp's own settings: worlds per batch, buffer sizes, device, CUDA graphs, determinism."""

    MOVED_KEYS = MOVED_KEYS

    def __post_init__(self) -> None:
        check_ranges(
            self, timestep=">0", substeps=">=1", settle_steps=">=0", settle_min_steps=">=0", settle_tol=">0",
            push_accel=">=0", push_steps=">=1", threshold=">0", stiffness=">=0", damping=">=0",
            max_joint_velocity=">0", hand_density=">=0", armature=">=0", force_limit=">0", squeeze_distance=">=0",
            friction=">=0", density=">0", object_linear_damping=">=0", object_angular_damping=">=0",
            flung_distance=">0", batch_size=">=1", workers=">=0",
            ensemble=">=1", ensemble_jitter=">=0",
        )
        if self.ensemble % 2 == 0 or self.ensemble > len(ENSEMBLE_DIRECTIONS) + 1:
            raise ValueError(f"'ensemble' must be an odd number from 1 to {len(ENSEMBLE_DIRECTIONS) + 1}, "
                             f"got {self.ensemble!r}")

        if self.engine not in registry.names("physics_engine"):  # check before any work, naming the known ones
            known = registry.names("physics_engine")
            raise ValueError(f"'engine' must be a registered physics engine{registry.suggest(self.engine, known)}; "
                             f"known: {', '.join(known)}; got {self.engine!r}")
