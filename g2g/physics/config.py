"""Configuration of the physics success test (defaults = the paper's / GenDexGrasp's protocol)."""

from __future__ import annotations

from dataclasses import dataclass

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
class PhysicsTestConfig:
    """SAPIEN (CPU PhysX) grasp success test: settle, then six pushes from the same settled state."""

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

    def __post_init__(self) -> None:
        from g2g.config import check_ranges

        check_ranges(
            self, timestep=">0", substeps=">=1", settle_steps=">=0", settle_min_steps=">=0", settle_tol=">0",
            push_accel=">=0", push_steps=">=1", threshold=">0", stiffness=">=0", damping=">=0",
            max_joint_velocity=">0", hand_density=">=0", armature=">=0", force_limit=">0", squeeze_distance=">=0",
            friction=">=0", density=">0", object_linear_damping=">=0", object_angular_damping=">=0",
            position_iterations=">=1", velocity_iterations=">=0", contact_offset=">=0",
            max_depenetration_velocity=">0", bounce_threshold=">=0", flung_distance=">0", batch_size=">=1", workers=">=0",
            ensemble=">=1", ensemble_jitter=">=0",
        )
        if self.ensemble % 2 == 0 or self.ensemble > len(ENSEMBLE_DIRECTIONS) + 1:
            raise ValueError(f"'ensemble' must be an odd number from 1 to {len(ENSEMBLE_DIRECTIONS) + 1}, "
                             f"got {self.ensemble!r}")
