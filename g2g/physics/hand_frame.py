"""Hand-frame judge scenes: one MuJoCo model per (hand, object), shared by every grasp.

The per-grasp scene of ``mujoco_engine`` welds the hand root at the grasp's root pose T (object frame)
and starts the object at the origin, so every grasp compiles its own model. Without gravity the protocol
is invariant under a rigid motion of the whole scene; moving it by T^-1 puts the hand root at the origin
for every grasp and starts the object at T^-1. The world-frame push directions d become R^T d (R the
root rotation); the damping (-c m v on the world-frame velocity, -c I w on the body-frame angular
velocity) is isotropic and stays as it is. Displacements are measured from the object's start, and the
settle rotation from its start orientation, so they are the same numbers in either frame.

What differs per grasp is then only state (the object's free-joint pose, the hand's joint values, the
drive targets) and a force direction: exactly what the worlds of a batched simulator may differ in
(``mujoco_batch``, ``mujoco_warp_engine``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from g2g.physics.config import PhysicsTestConfig
from g2g.physics.mujoco_engine import hand_mjcf, scene_xml

__all__ = ["HandFrameScene", "build_scene", "object_start", "push_directions", "relative_angle", "IDENTITY7"]

#: The hand root's pose in every hand-frame scene: the origin, unrotated ([p, q_wxyz]).
IDENTITY7 = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])

#: The six push directions in the object (world) frame, in the order of config.DIRECTIONS.
WORLD_DIRECTIONS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)


def _quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(N, 4) unit quaternions (w, x, y, z) -> (N, 3, 3) rotation matrices."""
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ], -1).reshape(q.shape[:-1] + (3, 3))


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of (..., 4) quaternions (w, x, y, z)."""
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw], -1)


def _conj(q: np.ndarray) -> np.ndarray:
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def object_start(root7: np.ndarray) -> np.ndarray:
    """(N, 7) object start poses [p, q_wxyz] in the hand frame: the inverse of the hand root poses (N, 7)."""
    root7 = np.atleast_2d(np.asarray(root7, float))
    q = root7[:, 3:7] / np.linalg.norm(root7[:, 3:7], axis=1, keepdims=True)
    R = _quat_to_matrix(q)
    p = -np.einsum("nji,nj->ni", R, root7[:, :3])  # -R^T p
    return np.concatenate([p, _conj(q)], axis=1)


def push_directions(root7: np.ndarray) -> np.ndarray:
    """(N, 6, 3) the six world-frame push directions in each grasp's hand frame: R^T d."""
    root7 = np.atleast_2d(np.asarray(root7, float))
    R = _quat_to_matrix(root7[:, 3:7])
    return np.einsum("nji,kj->nki", R, WORLD_DIRECTIONS)


def relative_angle(q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """Rotation angle (rad) from orientation q0 to q1, (..., 4) quaternions; as mujoco_engine measures the settle turn."""
    r = _quat_mul(_conj(q0), q1)
    w = np.abs(r[..., 0]) / np.maximum(np.linalg.norm(r, axis=-1), 1e-12)
    return 2.0 * np.arccos(np.minimum(1.0, w))


@dataclass
class HandFrameScene:
    """One (hand, object) judge model with the hand root at the origin, and where its state lives."""

    xml: str
    """The MJCF scene (mujoco_engine's scene with the hand root at IDENTITY7)."""
    joint_names: list[str]
    """The hand's actuated joints in MJCF/actuator order."""
    perm: np.ndarray
    """Column of each MJCF joint in the grasp's joint order."""
    qadr: np.ndarray
    """qpos address of each MJCF joint."""
    lo: np.ndarray
    hi: np.ndarray
    """Joint ranges (the grasp's values are clipped into them, as mujoco_engine does)."""
    obj_qadr: int
    """qpos address of the object's free joint (7 values)."""
    obj_dofadr: int
    """qvel address of the object's free joint (6 values)."""
    nq: int
    nv: int
    nu: int
    mass: float
    inertia_diag: np.ndarray
    """The object's principal inertia (MuJoCo's body_inertia): the angular damping is -c I w."""
    hand_geoms: int
    """Collision geoms of the hand (for sizing contact buffers)."""
    object_parts: int
    """Convex parts of the object."""
    njoint_limits: int
    """Limited hand joints (each can add one constraint row)."""

    def initial_state(self, root7: np.ndarray, q_init: np.ndarray, q_target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(qpos (N, nq), ctrl (N, nu)) of N grasps: hand joints at q_init, object at the inverse root pose,
        drive targets q_target; joint values clipped into their ranges (mujoco_engine._run_one)."""
        n = len(root7)
        qpos = np.zeros((n, self.nq))
        qpos[:, self.qadr] = np.clip(np.asarray(q_init, float)[:, self.perm], self.lo, self.hi)
        qpos[:, self.obj_qadr:self.obj_qadr + 7] = object_start(root7)
        ctrl = np.clip(np.asarray(q_target, float)[:, self.perm], self.lo, self.hi)
        return qpos, ctrl

    def push_forces(self, root7: np.ndarray, cfg: PhysicsTestConfig) -> np.ndarray:
        """(N, 6, 3) push forces (mass x push_accel along each direction) in the hand frame."""
        return push_directions(root7) * self.mass * cfg.push_accel


def build_scene(hand: Any, ospec: Any, cfg: PhysicsTestConfig) -> HandFrameScene:
    """The hand-frame scene of ``hand`` (a HandModel) and the object spec ``ospec`` (runner.object_spec)."""
    import mujoco

    hand_xml, act, jnames = hand_mjcf(hand.urdf_path, cfg)
    xml = scene_xml(hand_xml, act, IDENTITY7, ospec, cfg)
    m = mujoco.MjModel.from_xml_string(xml)
    grasp_joints = list(hand.joint_names)
    jid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in jnames]
    fj = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "object_free")
    body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "object")
    lo, hi = m.jnt_range[jid].T
    obj_geoms = int(np.sum(m.geom_bodyid == body))
    return HandFrameScene(
        xml=xml, joint_names=jnames, perm=np.array([grasp_joints.index(n) for n in jnames], int),
        qadr=np.asarray(m.jnt_qposadr[jid], int), lo=np.asarray(lo), hi=np.asarray(hi),
        obj_qadr=int(m.jnt_qposadr[fj]), obj_dofadr=int(m.jnt_dofadr[fj]), nq=int(m.nq), nv=int(m.nv), nu=int(m.nu),
        mass=float(ospec.mass), inertia_diag=np.array(m.body_inertia[body]), hand_geoms=int(m.ngeom) - obj_geoms,
        object_parts=obj_geoms, njoint_limits=int(np.sum(m.jnt_limited[jid])))
