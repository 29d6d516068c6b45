"""A second judge: the same six-push protocol in MuJoCo (optional extra ``mujoco``), as a cross-check.

Same inputs as the SAPIEN test (``runner.prepare``: root pose, joint values, squeezed targets) and the
same protocol constants from :class:`PhysicsTestConfig`: hand root welded at the root pose, joints
position-servoed (kp = stiffness, kv = damping, armature, force limit) to the squeezed targets,
link masses from the collision geoms at ``hand_density``; object free at the origin with the same
convex parts, mass and inertia, friction ``friction``, linear/angular damping applied as
``-c m v`` / ``-c I w`` generalised forces (PhysX's damping is mass-independent), no gravity,
hand-object contacts only. Settle ``settle_steps`` control steps; then six trials, each restoring
the *full* MuJoCo state (``mj_getState``/``mj_setState``: exact, no contact cache to lose) and
pushing with mass x push_accel for ``push_steps``; a trial fails beyond ``threshold``.

What is not the same: the contact model (MuJoCo's soft constraints vs PhysX's TGS; MuJoCo's
default solref/solimp, elliptic cones, Newton solver), and PhysX's joint speed limit (MuJoCo has
none; the servo's damping bounds the speed). A verdict only one engine gives is an artefact of it.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np

from g2g.frames import rpy_to_matrix
from g2g.physics.config import DIRECTIONS, PhysicsTestConfig
from g2g.physics.record import PhysicsRecord

__all__ = ["run_mujoco_test", "hand_mjcf", "scene_xml"]

# Contact settings: [physics.mujoco] (MujocoEngineConfig; its docstring says how the defaults were measured).


def _quat(R: np.ndarray) -> np.ndarray:
    """Rotation matrix -> unit quaternion (w, x, y, z)."""
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return np.array([w, x, y, z])


def _fmt(v) -> str:
    return " ".join(f"{float(x):.9g}" for x in np.ravel(v))


def _origin(el) -> np.ndarray:
    T = np.eye(4)
    if el is not None:
        T[:3, :3] = rpy_to_matrix([float(v) for v in el.get("rpy", "0 0 0").split()])
        T[:3, 3] = [float(v) for v in el.get("xyz", "0 0 0").split()]
    return T


def _mimic_depth(joint: str, mimic: dict) -> int:
    """How many mimic joints lie between ``joint`` and the actuated joint it follows (parents first)."""
    depth = 0
    while joint in mimic and depth <= len(mimic):
        joint, depth = mimic[joint].parent, depth + 1
    return depth


def hand_mjcf(urdf_path: str | Path, cfg: PhysicsTestConfig) -> tuple[str, str, list[str]]:
    """(body XML of the hand's root body, actuator XML, actuated joint names) from a collision URDF.

    A URDF mimic joint gets no actuator: a joint equality (``polycoef = offset, multiplier``) makes it
    follow its parent, as the linkage of a real hand does. Its ``<equality>`` section travels in the
    actuator XML (MJCF allows repeated sections), so the scene template needs no change.
    """
    from g2g.hands.collision import read_collision_geometry  # heavy: torch, trimesh
    from g2g.hands.spec import read_urdf_info

    mimic = read_urdf_info(Path(urdf_path)).mimic
    root = ET.parse(urdf_path).getroot()
    geo = read_collision_geometry(urdf_path)
    children: dict[str, list[ET.Element]] = {}
    child_links = set()
    for j in root.findall("joint"):
        parent = j.find("parent").get("link")
        children.setdefault(parent, []).append(j)
        child_links.add(j.find("child").get("link"))
    root_link = next(el.get("name") for el in root.findall("link") if el.get("name") not in child_links)
    joints: list[str] = []

    def geoms(link: str) -> str:
        out = []
        for p in geo.get(link).primitives if link in geo else []:
            pos, quat = p.T[:3, 3], _quat(p.T[:3, :3])
            if p.kind == "box":
                g = f'type="box" size="{_fmt(np.asarray(p.size) / 2)}"'
            elif p.kind == "sphere":
                g = f'type="sphere" size="{p.size[0]:.9g}"'
            elif p.kind in ("capsule", "cylinder"):
                g = f'type="{p.kind}" size="{p.size[0]:.9g} {p.size[1] / 2:.9g}"'
            else:
                raise ValueError(f"{urdf_path}: link {link!r}: mesh collisions are not supported by the MuJoCo judge")
            out.append(f'<geom {g} pos="{_fmt(pos)}" quat="{_fmt(quat)}" class="hand"/>')
        return "".join(out)

    def body(link: str) -> str:
        s = geoms(link)
        for j in children.get(link, []):
            child = j.find("child").get("link")
            T = _origin(j.find("origin"))
            inner = ""
            jtype = j.get("type")
            if jtype in ("revolute", "continuous", "prismatic"):
                axis = j.find("axis")
                ax = axis.get("xyz", "1 0 0") if axis is not None else "1 0 0"
                lim = j.find("limit")
                rng = ""
                if jtype != "continuous" and lim is not None:
                    rng = f'limited="true" range="{float(lim.get("lower", 0)):.9g} {float(lim.get("upper", 0)):.9g}"'
                kind = "slide" if jtype == "prismatic" else "hinge"
                inner = f'<joint name="{j.get("name")}" type="{kind}" axis="{ax}" {rng} armature="{cfg.armature}"/>'
                if j.get("name") not in mimic:
                    joints.append(j.get("name"))
            s += f'<body name="{child}" pos="{_fmt(T[:3, 3])}" quat="{_fmt(_quat(T[:3, :3]))}">{inner}{body(child)}</body>'
        return s

    hand_xml = body(root_link)
    act = "".join(
        f'<position joint="{n}" kp="{cfg.stiffness}" kv="{cfg.damping}" forcelimited="true" '
        f'forcerange="{-cfg.force_limit} {cfg.force_limit}"/>' for n in joints)
    if mimic:
        eq = "".join(f'<joint joint1="{m.joint}" joint2="{m.parent}" polycoef="{m.offset:.9g} {m.multiplier:.9g} 0 0 0"/>'
                     for m in sorted(mimic.values(), key=lambda m: _mimic_depth(m.joint, mimic)))
        act += f"</actuator><equality>{eq}</equality><actuator>"
    return hand_xml, act, joints


def _scene_xml(hand_xml: str, act: str, root7: np.ndarray, parts: tuple[str, ...], mass: float,
               com: np.ndarray, inertia: np.ndarray, cfg: PhysicsTestConfig) -> str:
    meshes = "".join(f'<mesh name="part{i}" file="{Path(f).resolve()}"/>' for i, f in enumerate(parts))
    obj_geoms = "".join(f'<geom type="mesh" mesh="part{i}" class="object"/>' for i in range(len(parts)))
    I = np.asarray(inertia, float).reshape(3, 3)
    full = [I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]
    density = cfg.hand_density if cfg.hand_density > 0 else 1000.0
    mj = cfg.mujoco
    dt = cfg.timestep / cfg.substeps
    flags = '<flag multiccd="enable"/>' if mj.multiccd else ""
    contact = (f'friction="{cfg.friction} 0.005 0.0001" solref="{mj.solref_steps * dt:.9g} {mj.solref_damping:.9g}" '
               f'solimp="{_fmt(mj.solimp)}" margin="{mj.margin:.9g}"')
    return f"""<mujoco model="g2g_judge">
  <compiler angle="radian" inertiafromgeom="true" boundmass="0.01" boundinertia="1e-6"/>
  <option timestep="{dt:.9g}" gravity="0 0 0" integrator="implicitfast" cone="{mj.cone}" impratio="{mj.impratio:.9g}" iterations="{mj.iterations}">{flags}</option>
  <default>
    <default class="hand"><geom contype="1" conaffinity="2" density="{density}" {contact}/></default>
    <default class="object"><geom contype="2" conaffinity="1" {contact}/></default>
  </default>
  <asset>{meshes}</asset>
  <worldbody>
    <body name="hand_root" pos="{_fmt(root7[:3])}" quat="{_fmt(root7[3:7])}">{hand_xml}</body>
    <body name="object" pos="0 0 0">
      <freejoint name="object_free"/>
      <inertial pos="{_fmt(com)}" mass="{mass:.9g}" fullinertia="{_fmt(full)}"/>
      {obj_geoms}
    </body>
  </worldbody>
  <actuator>{act}</actuator>
</mujoco>"""


def scene_xml(hand_xml: str, act: str, root7: np.ndarray, ospec: Any, cfg: PhysicsTestConfig) -> str:
    """The judge's MJCF scene: the hand (hand_mjcf's body and actuators) welded at root7, the object of
    ``ospec`` (runner.object_spec) free at the origin. run_mujoco_test builds one per grasp; the hand-frame
    scene (g2g.physics.hand_frame) is this with the root at the origin."""
    return _scene_xml(hand_xml, act, root7, ospec.part_files, ospec.mass, np.asarray(ospec.com),
                      np.asarray(ospec.inertia), cfg)


def _run_one(model_xml: str, joint_names: list[str], grasp_joints: list[str], q_init: np.ndarray,
             q_target: np.ndarray, mass: float, inertia: np.ndarray, cfg: PhysicsTestConfig) -> dict:
    import mujoco

    m = mujoco.MjModel.from_xml_string(model_xml)
    d = mujoco.MjData(m)
    perm = [grasp_joints.index(n) for n in joint_names]
    qadr = [m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)] for n in joint_names]
    lo, hi = m.jnt_range[[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in joint_names]].T
    qi, qt = np.clip(q_init[perm], lo, hi), np.clip(q_target[perm], lo, hi)
    d.qpos[qadr] = qi
    for e in range(m.neq):  # mimic joints (joint equalities, parents first) start where they belong
        if m.eq_type[e] == mujoco.mjtEq.mjEQ_JOINT:
            c = m.eq_data[e]
            d.qpos[m.jnt_qposadr[m.eq_obj1id[e]]] = c[0] + c[1] * d.qpos[m.jnt_qposadr[m.eq_obj2id[e]]]
    d.ctrl[:] = qt
    fj = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "object_free")
    pa, va = m.jnt_qposadr[fj], m.jnt_dofadr[fj]
    body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "object")
    I_diag = np.asarray(m.body_inertia[body])
    mujoco.mj_forward(m, d)
    sub = cfg.substeps

    def step(force: np.ndarray | None) -> None:
        for _ in range(sub):
            v = d.qvel[va:va + 6]
            d.qfrc_applied[va:va + 3] = -cfg.object_linear_damping * mass * v[:3] + (0 if force is None else force)
            d.qfrc_applied[va + 3:va + 6] = -cfg.object_angular_damping * I_diag * v[3:]
            mujoco.mj_step(m, d)

    r = dict(reason="", displacement=[math.nan] * 6, settle_displacement=math.nan, settle_rotation=math.nan,
             num_contacts=0)
    for _ in range(cfg.settle_steps):
        step(None)
    pos = np.array(d.qpos[pa:pa + 3])
    quat = np.array(d.qpos[pa + 3:pa + 7])
    if not np.all(np.isfinite(d.qpos)):
        r["reason"] = "unstable_nan"
        return r
    r["settle_displacement"] = float(np.linalg.norm(pos))
    r["settle_rotation"] = 2.0 * math.acos(min(1.0, abs(float(quat[0])) / max(np.linalg.norm(quat), 1e-12)))
    r["num_contacts"] = int(d.ncon)
    if r["settle_displacement"] > cfg.flung_distance:
        r["reason"] = "flung"
        return r
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    state = np.zeros(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d, state, spec)
    dirs = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)

    for k, dv in enumerate(dirs):
        mujoco.mj_setState(m, d, state, spec)
        mujoco.mj_forward(m, d)
        start = np.array(d.qpos[pa:pa + 3])
        for s in range(1, cfg.push_steps + 1):
            step(dv * mass * cfg.push_accel)
            if cfg.early_stop and s % 10 == 0 and not np.linalg.norm(d.qpos[pa:pa + 3] - start) <= cfg.threshold:
                break
        if push_outcome(r, k, float(np.linalg.norm(d.qpos[pa:pa + 3] - start)), cfg):
            break
    finish_reason(r)
    return r


def push_outcome(r: dict, k: int, disp: float, cfg: PhysicsTestConfig) -> bool:
    """Record push ``k``'s displacement in the run ``r``; a push past the threshold fails the run. Returns whether
    the remaining pushes are skipped (early stop). Shared by the per-grasp and the batched MuJoCo protocols."""
    r["displacement"][k] = disp
    if not disp <= cfg.threshold:
        r["reason"] = f"moved_{DIRECTIONS[k]}" if math.isfinite(disp) else "unstable_nan"
        return cfg.early_stop
    return False


def finish_reason(r: dict) -> None:
    """A run with no failure is 'ok'; a push failure with no hand-object contact after settling is 'no_contact'."""
    if not r["reason"]:
        r["reason"] = "ok"
    elif r["reason"].startswith("moved_") and r["num_contacts"] == 0:
        r["reason"] = "no_contact"


def run_mujoco_test(hand: Any, obj: Any, grasps: Any, cfg: PhysicsTestConfig | None = None) -> list[PhysicsRecord]:
    """The six-push test of grasps (N, 9 + dof) in MuJoCo, in this process; records as run_physics_test's."""
    from g2g.physics.runner import ensemble_roots, majority, object_spec, prepare, record_from_run  # heavy: torch

    if cfg is None:
        raise ValueError("run_mujoco_test needs a physics config (PhysicsTestConfig): no silent defaults")
    if isinstance(hand, str):
        from g2g.hands import load_hand  # heavy: torch, trimesh

        hand = load_hand(hand)
    prep = prepare(hand, obj, grasps, cfg)
    ospec = object_spec(obj, cfg)
    hand_xml, act, jnames = hand_mjcf(hand.urdf_path, cfg)
    out = []
    for i in range(len(prep.valid)):
        rec = PhysicsRecord(success=False, reason="invalid_grasp", index=i, object_id=str(getattr(obj, "id", "")),
                            hand=str(getattr(hand, "name", "")), penetration=float(prep.penetration[i]),
                            penetration_volume=math.nan if prep.penetration_volume is None else float(prep.penetration_volume[i]),
                            detail=prep.detail[i], strict_reason="failed")
        if prep.valid[i]:
            runs = []
            for m in range(cfg.ensemble):  # the same ensemble as the SAPIEN judge (runner.ensemble_roots)
                root7 = ensemble_roots(prep.root7[i:i + 1], m, cfg.ensemble_jitter)[0]
                try:
                    xml = _scene_xml(hand_xml, act, root7, ospec.part_files, ospec.mass, np.asarray(ospec.com),
                                     np.asarray(ospec.inertia), cfg)
                    r = _run_one(xml, jnames, list(hand.joint_names), prep.q_init[i], prep.q_target[i], ospec.mass,
                                 np.asarray(ospec.inertia), cfg)
                except Exception as err:  # noqa: BLE001 - a grasp never raises
                    r = dict(reason="sim_error", detail=f"{type(err).__name__}: {err}")
                r.setdefault("settle_steps", cfg.settle_steps)  # MuJoCo always settles the full count
                runs.append(record_from_run(rec, r, cfg))
            rec = majority(runs)
        out.append(rec)
    return out
