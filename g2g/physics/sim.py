"""SAPIEN 3 (CPU PhysX, no renderer) scene that runs the six-push test for one grasp.

Every grasp gets its own fresh :class:`GraspScene` (its own PhysxCpuSystem) holding one hand and
one object; workers run the grasps of a chunk one after the other. A fresh scene per grasp makes
a grasp's result depend on nothing but its inputs (not on batch composition, order, or what ran
before: a reused PhysX scene keeps contact-pair bookkeeping that changes the solver's constraint
order). Building is cheap because the parsed URDF is cached per process (``_articulation_builder``)
and SAPIEN caches cooked convex meshes. Everything here takes plain, picklable inputs
(:class:`HandSpec`, :class:`ObjectSpec`, numpy arrays) so it runs in spawned worker processes.

Per grasp:
 1. object at the origin (the object frame is the world frame), hand root fixed at the grasp's
    root pose, hand joints set to the grasp's joint values and PD-driven to the squeezed targets;
 2. settle for ``cfg.settle_steps`` control steps (earlier once object and joints are at rest, but
    not before ``cfg.settle_min_steps``) -- the early exit only fires when nothing moves, i.e. the
    state would not change anyway;
 3. the state is packed ``cfg.relax_steps`` control steps before the end of settling; EVERY trial
    (the first too) unpacks it, runs those steps without a push, then pushes the object with
    mass * push_accel along one axis for ``cfg.push_steps`` control steps; displacement is measured
    from the position at the start of the push. Unpacking restores poses, velocities and joint
    positions/velocities exactly, but setting a pose resets PhysX's contact cache (friction
    anchors), which kicks a held object by 0.03-1 mm in the next step; before this change only
    trials 2-6 got that kick. Now all six start from the same state and the kick has died out
    before the push. ``relax_steps = 0`` is the old protocol.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from g2g.physics.config import DIRECTIONS, PhysicsTestConfig
from g2g.physics.urdf_prep import sim_urdf
from g2g.runtime import die_with_parent

_DIR_VECS = np.array(
    [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.float64
)


@dataclass(frozen=True)
class HandSpec:
    """What a worker needs to build the hand: URDF (collision-only) and the grasp's joint order."""

    name: str
    urdf_path: str
    joint_names: tuple[str, ...]


@dataclass(frozen=True)
class ObjectSpec:
    """What a worker needs to build the object: convex collision parts (object frame) and mass properties."""

    key: str
    part_files: tuple[str, ...]
    mass: float
    inertia: tuple[float, ...]  # 3x3 row-major, about the centre of mass, object frame
    com: tuple[float, float, float] = (0.0, 0.0, 0.0)


def _quat_angle(q0: np.ndarray, q1: np.ndarray) -> float:
    d = abs(float(np.dot(q0, q1)) / max(np.linalg.norm(q0) * np.linalg.norm(q1), 1e-12))
    return 2.0 * math.acos(min(1.0, d))


def _configure_physx(cfg: PhysicsTestConfig) -> None:
    import sapien.physx as px

    px.set_scene_config(
        gravity=np.zeros(3, dtype=np.float32),
        bounce_threshold=cfg.sapien.bounce_threshold,
        enable_pcm=True,
        enable_tgs=True,
        enable_ccd=False,
        enable_enhanced_determinism=cfg.sapien.enhanced_determinism,
        enable_friction_every_iteration=cfg.sapien.friction_every_iteration,
        cpu_workers=0,
    )
    px.set_shape_config(contact_offset=cfg.sapien.contact_offset, rest_offset=0.0)
    px.set_body_config(
        solver_position_iterations=cfg.sapien.position_iterations,
        solver_velocity_iterations=cfg.sapien.velocity_iterations,
        sleep_threshold=0.0,
    )
    px.set_default_material(cfg.friction, cfg.friction, 0.0)


_ART_BUILDERS: dict[tuple, object] = {}
_MIMIC: dict[str, dict] = {}


def _mimic_joints(urdf_path: str) -> dict:
    """mimic joint -> MimicJoint of a hand URDF, cached per process."""
    if str(urdf_path) not in _MIMIC:
        from g2g.hands.spec import read_urdf_info  # heavy: torch, trimesh

        _MIMIC[str(urdf_path)] = read_urdf_info(Path(urdf_path)).mimic
    return _MIMIC[str(urdf_path)]


def _articulation_builder(scene, urdf_path: str, cfg: PhysicsTestConfig):
    """Parsed URDF (SAPIEN ArticulationBuilder), cached per process: parsing is the slow part of building."""
    key = (str(urdf_path), cfg.friction, cfg.hand_density, cfg.merge_fixed_links)
    builder = _ART_BUILDERS.get(key)
    if builder is None:
        path = sim_urdf(urdf_path, merge_fixed=cfg.merge_fixed_links, drop_inertials=cfg.hand_density > 0)
        loader = scene.create_urdf_loader()
        loader.fix_root_link = True
        loader.set_material(cfg.friction, cfg.friction, 0.0)
        if cfg.hand_density > 0:
            loader.set_density(cfg.hand_density)
        builder = loader.load_file_as_articulation_builder(str(path))
        _ART_BUILDERS[key] = builder
    builder.set_scene(scene)
    return builder


class GraspScene:
    """One hand (fixed root, PD-driven joints) and one free object in a fresh CPU PhysX scene."""

    def __init__(self, hand: HandSpec, obj: ObjectSpec, cfg: PhysicsTestConfig):
        import sapien
        import sapien.physx as px

        self.cfg = cfg
        _configure_physx(cfg)
        self.system = px.PhysxCpuSystem()
        self.scene = sapien.Scene(systems=[self.system])
        self.scene.set_timestep(cfg.timestep / cfg.substeps)
        self._system_step = self.system.step

        art = _articulation_builder(self.scene, hand.urdf_path, cfg).build(fix_root_link=True)
        art.set_name("hand")
        art.set_solver_position_iterations(cfg.sapien.position_iterations)
        art.set_solver_velocity_iterations(cfg.sapien.velocity_iterations)
        art.set_sleep_threshold(0.0)
        self._hand_ids = set()
        for link in art.links:
            if link.mass < 1e-6:  # a link without shapes (e.g. between two joints of one knuckle)
                link.set_mass(0.01)
                link.set_inertia(np.full(3, 1e-6, dtype=np.float32))
            self._hand_ids.add(link.entity.per_scene_id)
            for shape in link.collision_shapes:
                # word2 bit 1 + same word3 id on every hand shape = no hand self-collision
                shape.set_collision_groups([1, 1, 0 if cfg.hand_self_collision else 1, 1])
                shape.set_contact_offset(cfg.sapien.contact_offset)
                shape.set_rest_offset(0.0)
        self.joints = list(art.active_joints)
        for j in self.joints:
            j.set_drive_properties(cfg.stiffness, cfg.damping, cfg.force_limit, "force")
            j.set_friction(0.0)
            j.set_armature([cfg.armature] * j.dof)
            if cfg.max_joint_velocity > 0:
                j.set_max_velocity(cfg.max_joint_velocity)
        self.art = art

        inertia = np.asarray(obj.inertia, dtype=np.float64).reshape(3, 3)
        eigs, vecs = np.linalg.eigh(0.5 * (inertia + inertia.T))
        if np.linalg.det(vecs) < 0:
            vecs[:, 2] = -vecs[:, 2]
        T = np.eye(4)
        T[:3, :3] = vecs
        T[:3, 3] = obj.com
        material = px.PhysxMaterial(cfg.friction, cfg.friction, 0.0)
        builder = self.scene.create_actor_builder()
        for f in obj.part_files:
            builder.add_convex_collision_from_file(str(f), material=material, density=cfg.density)
        builder.set_mass_and_inertia(obj.mass, sapien.Pose(T), np.maximum(eigs, 1e-12))
        actor = builder.build(name="object")
        oc = actor.find_component_by_type(px.PhysxRigidDynamicComponent)
        oc.set_linear_damping(cfg.object_linear_damping)
        oc.set_angular_damping(cfg.object_angular_damping)
        oc.set_disable_gravity(True)
        oc.set_max_depenetration_velocity(cfg.sapien.max_depenetration_velocity)
        oc.set_sleep_threshold(0.0)
        oc.set_solver_position_iterations(cfg.sapien.position_iterations)
        oc.set_solver_velocity_iterations(cfg.sapien.velocity_iterations)
        for shape in oc.collision_shapes:
            shape.set_collision_groups([1, 1, 0, 2])
            shape.set_contact_offset(cfg.sapien.contact_offset)
            shape.set_rest_offset(0.0)
        self._obj_id = oc.entity.per_scene_id
        self.obj = oc

        names = [j.name for j in self.joints]
        mimic = _mimic_joints(hand.urdf_path)  # URDF mimic joints: driven to follow their parents
        missing = [n for n in hand.joint_names if n not in names]
        extra = [n for n in names if n not in hand.joint_names and n not in mimic]
        if missing or extra:
            raise ValueError(
                f"{hand.urdf_path}: URDF active joints do not match the hand's joint_names "
                f"(missing in URDF: {missing}, not in joint_names: {extra})"
            )
        if mimic:
            from g2g.hands.spec import mimic_sources  # heavy: torch, trimesh

            index, mult, off = mimic_sources(names, list(hand.joint_names), mimic)
            self.perm = np.array(index, dtype=np.int64)
            self._mimic = (np.array(mult, dtype=np.float64), np.array(off, dtype=np.float64))
        else:
            self.perm = np.array([hand.joint_names.index(n) for n in names], dtype=np.int64)  # sapien <- grasp order
            self._mimic = None
        self.qlimits = np.asarray(art.get_qlimits(), dtype=np.float64).reshape(-1, 2)
        self.mass = float(oc.mass)
        self.dof = art.dof

    # ------------------------------------------------------------------ helpers
    def _sapien_joints(self, q: np.ndarray) -> np.ndarray:
        """(dof,) grasp joints -> SAPIEN's active joints, mimic joints at multiplier * parent + offset."""
        if self._mimic is None:
            return q[self.perm]
        return np.asarray(q, dtype=np.float64)[self.perm] * self._mimic[0] + self._mimic[1]

    def _step(self, force: np.ndarray | None = None) -> None:
        # system.step is what scene.step calls (one Python wrapper less); PhysX clears applied forces
        # after every simulate, so the push force is added before each substep
        step = self._system_step
        if force is None:
            for _ in range(self.cfg.substeps):
                step()
        else:
            add = self.obj.add_force_torque
            for _ in range(self.cfg.substeps):
                add(force, _ZERO3)
                step()

    def _obj_pos(self) -> np.ndarray:
        return np.asarray(self.obj.entity_pose.p, dtype=np.float64)

    def _finite(self) -> bool:
        pose = self.obj.entity_pose
        vals = np.concatenate([pose.p, pose.q, self.obj.linear_velocity, self.art.qpos, self.art.qvel])
        return bool(np.all(np.isfinite(vals)))

    def _num_contacts(self) -> int:
        n = 0
        for c in self.scene.get_contacts():
            ids = {b.entity.per_scene_id for b in c.bodies}
            if self._obj_id in ids and ids & self._hand_ids:
                n += sum(1 for p in c.points if p.separation <= self.cfg.sapien.contact_offset)
        return n

    # ------------------------------------------------------------------ main entry
    def run(self, root7: np.ndarray, q_init: np.ndarray, q_target: np.ndarray) -> dict:
        """Test one grasp. root7: (7,) hand root [p, q_wxyz] in the object frame; q_init/q_target:
        (dof,) in the hand's joint order. Returns a raw result dict."""
        import sapien

        cfg = self.cfg
        qi = np.clip(self._sapien_joints(q_init), self.qlimits[:, 0], self.qlimits[:, 1])
        qt = np.clip(self._sapien_joints(q_target), self.qlimits[:, 0], self.qlimits[:, 1])
        r = dict(reason="", displacement=[math.nan] * 6, settle_displacement=math.nan,
                 settle_rotation=math.nan, joint_error=math.nan, num_contacts=0, settle_steps=0)
        art, oc = self.art, self.obj
        art.set_root_pose(sapien.Pose(root7[:3], root7[3:7]))
        art.set_qpos(qi.astype(np.float32))
        art.set_qvel(np.zeros(self.dof, dtype=np.float32))
        for j, t in zip(self.joints, qt):
            j.set_drive_target(float(t))
        oc.set_entity_pose(sapien.Pose())
        oc.set_linear_velocity(_ZERO3)
        oc.set_angular_velocity(_ZERO3)

        # ---------------- settle (the last relax_steps of it are run by every trial)
        relax = max(0, min(cfg.relax_steps, cfg.settle_steps))
        step = 0
        for step in range(1, cfg.settle_steps - relax + 1):
            self._step()
            if step >= cfg.settle_min_steps and step % 5 == 0:
                v = float(np.abs(oc.linear_velocity).max())
                w = float(np.abs(art.qvel).max()) if self.dof else 0.0
                if v < cfg.settle_tol and w < cfg.settle_tol:  # NaN -> not at rest
                    break
        state = self.system.pack() if relax else None
        for _ in range(relax):  # the first trial's relaxation doubles as the end of settling
            self._step()
        r["settle_steps"] = step + relax
        if not self._finite():
            r["reason"] = "unstable_nan"
            return r
        pose = oc.entity_pose
        r["settle_displacement"] = float(np.linalg.norm(np.asarray(pose.p, dtype=np.float64)))
        r["settle_rotation"] = _quat_angle(np.array([1.0, 0, 0, 0]), np.asarray(pose.q, dtype=np.float64))
        r["joint_error"] = float(np.abs(np.asarray(art.qpos, dtype=np.float64) - qi).max()) if self.dof else 0.0
        r["num_contacts"] = self._num_contacts()
        if r["settle_displacement"] > cfg.flung_distance:
            r["reason"] = "flung"
            return r

        # ---------------- six trials from the same state
        if state is None:  # old protocol: trial 1 from the settled state, trials 2-6 from its unpacked copy
            state = self.system.pack()
        start = self._obj_pos()
        force_mag = self.mass * cfg.push_accel
        for d, dvec in enumerate(_DIR_VECS):
            if relax:
                self.system.unpack(state)
                for _ in range(relax):
                    self._step()
                start = self._obj_pos()
            elif d > 0:
                self.system.unpack(state)
            force = dvec * force_mag
            for step in range(1, cfg.push_steps + 1):
                self._step(force)
                if step % 10 == 0 and step < cfg.push_steps and (cfg.early_stop or cfg.early_pass):
                    disp = np.linalg.norm(self._obj_pos() - start)
                    if cfg.early_stop and not disp <= cfg.threshold:
                        break  # decided: failed (or NaN)
                    if cfg.early_pass and step >= 20:
                        speed = float(np.linalg.norm(oc.linear_velocity))
                        remaining = (cfg.push_steps - step) * cfg.timestep
                        if disp + 3.0 * speed * remaining < 0.25 * cfg.threshold:
                            break  # quasi-static far inside the threshold: counted as held
            disp = float(np.linalg.norm(self._obj_pos() - start))
            finite = self._finite()
            r["displacement"][d] = disp if finite else math.nan
            if not r["reason"]:
                if not finite:
                    r["reason"] = "unstable_nan"
                elif not disp <= cfg.threshold:
                    r["reason"] = f"moved_{DIRECTIONS[d]}"
            if r["reason"] and cfg.early_stop:
                break
        if not r["reason"]:
            r["reason"] = "ok"
        elif r["reason"].startswith("moved_") and r["num_contacts"] == 0:
            r["reason"] = "no_contact"
        return r


_ZERO3 = np.zeros(3)


# ---------------------------------------------------------------------- worker side (spawn-safe)


_WORKER_READY = False


def worker_init(parent: int | None = None) -> None:
    """Worker-process start-up: exit with the parent (even after its SIGKILL; ``parent`` = its pid), import
    SAPIEN now (the first task would pay for it otherwise)."""
    global _WORKER_READY
    if not _WORKER_READY:
        die_with_parent(parent)
        _WORKER_READY = True
    import sapien  # noqa: F401
    import sapien.physx  # noqa: F401


def run_chunk(hand: HandSpec, obj: ObjectSpec, cfg: PhysicsTestConfig, root7: np.ndarray,
              q_init: np.ndarray, q_target: np.ndarray) -> list[dict]:
    """Run a chunk of grasps, each in a fresh scene; never raises (a failure gives 'sim_error')."""
    out = []
    for i in range(root7.shape[0]):
        try:
            scene = GraspScene(hand, obj, cfg)
            out.append(scene.run(root7[i], q_init[i], q_target[i]))
            del scene
        except Exception as err:  # noqa: BLE001 - a batch never raises
            out.append(dict(reason="sim_error", detail=f"{type(err).__name__}: {err}", displacement=[math.nan] * 6))
    return out
