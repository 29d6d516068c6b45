"""Reader for MultiGripperGrasp (IRVLUTD/isaac_sim_grasping) grasp files.

One JSON per (gripper, object), named ``{gripper}-{object}.json``, holding
``gripper``, ``object_id`` (the toolkit docs spell it ``object_ID``; both are read),
``pose`` (N x 7: x, y, z, qw, qx, qy, qz -- the gripper *root* pose in the object
frame), ``dofs`` (N x dof, in the dataset's joint order) and, where tested, labels:

* v2: ``result`` (1 passed / 0 failed), ``result_time``, ``test_type``, ``final_dofs``;
* v1: ``fall_time`` (negative = failed), ``slip_time``, ``final_dofs``.

The hand spec's optional ``dataset_joint_order`` (joint names in the dataset's
order) maps ``dofs`` to the hand's own ``joint_names`` order; without it the orders
are taken to be the same. Root poses become g (palm-frame poses) through the
hand's root->palm transform at each grasp's joints.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import torch

from g2g.data.storage import DatasetError, GraspRecordSet
from g2g.geometry import g_from_pose, make_transform, matrix_to_quat_wxyz, pose_from_g, quat_wxyz_to_matrix

_IDENTITY_R6 = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0)


def dataset_joint_order(hand: Any) -> list[str]:
    """Joint names in the dataset's DoF order (the spec's dataset_joint_order, else the hand's own)."""
    spec = getattr(hand, "spec", None)
    order = getattr(spec, "dataset_joint_order", None) if spec is not None else None
    if isinstance(spec, dict):
        order = spec.get("dataset_joint_order")
    return list(order) if order else list(hand.joint_names)


def _joint_index(hand: Any, where: str) -> list[int]:
    order = dataset_joint_order(hand)
    names = list(hand.joint_names)
    out = []
    for name in order:
        if name not in names:
            raise DatasetError(f"{where}: dataset_joint_order names joint {name!r}, which hand {hand.name!r} lacks")
        out.append(names.index(name))
    return out


def _palm_root(hand: Any, joints: torch.Tensor) -> torch.Tensor:
    """(N,4,4) pose of the URDF root in the palm frame, at these joints."""
    n = joints.shape[0]
    g = torch.cat([torch.zeros(n, 3, dtype=joints.dtype), torch.tensor(_IDENTITY_R6, dtype=joints.dtype).expand(n, 6), joints], -1)
    return hand.root_pose(g).to(joints.dtype)


def root_to_g(hand: Any, pose: np.ndarray, joints: np.ndarray) -> np.ndarray:
    """Dataset root poses (N,7: xyz, wxyz) and hand-order joints (N,dof) -> g (N, 9+dof)."""
    p = torch.as_tensor(pose, dtype=torch.float64)
    q = torch.as_tensor(joints, dtype=torch.float64)
    T_root = make_transform(quat_wxyz_to_matrix(p[:, 3:7]), p[:, :3])
    T_palm = T_root @ torch.linalg.inv(_palm_root(hand, q))
    return g_from_pose(T_palm, q).numpy().astype(np.float32)


def g_to_root(hand: Any, g: np.ndarray) -> np.ndarray:
    """Inverse of root_to_g: g (N, 9+dof) -> root poses (N, 7: xyz, wxyz)."""
    gt = torch.as_tensor(g, dtype=torch.float64)
    T_root = pose_from_g(gt) @ _palm_root(hand, gt[:, 9:])
    return torch.cat([T_root[:, :3, 3], matrix_to_quat_wxyz(T_root[:, :3, :3])], -1).numpy()


def _array(data: dict, key: str, path: Path, width: int | None, n: int | None) -> np.ndarray:
    if key not in data:
        raise DatasetError(f"{path}: missing field {key!r}")
    try:
        arr = np.asarray(data[key], dtype=np.float64)
    except (TypeError, ValueError):
        raise DatasetError(f"{path}: field {key!r} is not a numeric array") from None
    if width is not None:
        if arr.ndim != 2 or arr.shape[1] != width:
            raise DatasetError(f"{path}: field {key!r} has shape {arr.shape}, expected (N, {width})")
    elif arr.ndim != 1:
        raise DatasetError(f"{path}: field {key!r} has shape {arr.shape}, expected (N,)")
    if n is not None and arr.shape[0] != n:
        raise DatasetError(f"{path}: field {key!r} has {arr.shape[0]} rows, but 'pose' has {n}")
    if not np.isfinite(arr).all():
        raise DatasetError(f"{path}: field {key!r} holds non-finite values")
    return arr


def read_mgg_file(path: str | Path, hand: Any, min_fall_time: float = 0.0) -> GraspRecordSet:
    """One MultiGripperGrasp JSON -> GraspRecordSet in g2g's layout for ``hand``.

    ``success``: v2 ``result == 1``; v1 ``fall_time > min_fall_time`` (failed grasps are negative);
    all False for an untested file (``meta["label_version"] == 0``), so untested grasps never count as successes. Label arrays go to ``records``; scalar labels to ``meta``.
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise DatasetError(f"{path}: no such file") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise DatasetError(f"{path}: corrupt JSON ({err})") from None
    if not isinstance(data, dict):
        raise DatasetError(f"{path}: expected a JSON object with 'gripper', 'object_id', 'pose', 'dofs'")
    if "gripper" not in data:
        raise DatasetError(f"{path}: missing field 'gripper'")
    if str(data["gripper"]).lower() != str(hand.name).lower():
        raise DatasetError(f"{path}: field 'gripper' is {data['gripper']!r}, but the hand given is {hand.name!r}; "
                           f"expected grasps of {hand.name!r} (pass the matching hand, e.g. --hand {data['gripper']})")
    obj_key = "object_id" if "object_id" in data else "object_ID" if "object_ID" in data else None
    if obj_key is None:
        raise DatasetError(f"{path}: missing field 'object_id'")
    order_idx = _joint_index(hand, str(path))
    dof_in = len(order_idx)
    pose = _array(data, "pose", path, 7, None)
    n = pose.shape[0]
    if np.any(np.linalg.norm(pose[:, 3:7], axis=1) < 1e-8):
        raise DatasetError(f"{path}: field 'pose' holds a zero quaternion")
    dofs = _array(data, "dofs", path, None if n == 0 else dof_in, n) if n else np.zeros((0, dof_in))
    if n and dofs.shape[1] != dof_in:
        raise DatasetError(f"{path}: field 'dofs' has {dofs.shape[1]} columns, hand {hand.name!r} expects {dof_in}")

    def to_hand(d: np.ndarray) -> np.ndarray:
        base = hand.open_joints() if hasattr(hand, "open_joints") else torch.zeros(hand.dof)
        q = np.tile(np.asarray(torch.as_tensor(base).detach().cpu(), np.float64), (d.shape[0], 1))
        q[:, order_idx] = d
        return q

    q = to_hand(dofs)
    g = root_to_g(hand, pose, q) if n else np.zeros((0, 9 + hand.dof), np.float32)
    records: dict[str, np.ndarray] = {}
    meta: dict[str, Any] = {"source": "MultiGripperGrasp", "source_file": path.name, "gripper": str(data["gripper"])}
    if "result" in data:
        result = _array(data, "result", path, None, n)
        success = result >= 0.5
        records["result"] = result.astype(np.int8)
        version = 2
    elif "fall_time" in data:
        fall = _array(data, "fall_time", path, None, n)
        success = fall > min_fall_time
        records["fall_time"] = fall.astype(np.float32)
        version = 1
    else:  # untested: no grasp is known to succeed (meta label_version = 0 says so)
        success = np.zeros(n, bool)
        version = 0
    for key in ("result_time", "slip_time"):
        if key in data:
            records[key] = _array(data, key, path, None, n).astype(np.float32)
    if "final_dofs" in data:
        records["final_dofs"] = to_hand(_array(data, "final_dofs", path, dof_in, n)).astype(np.float32)
    for key in ("test_type", "controller", "test_duration", "runtime", "physics_dt", "timestamp"):
        if key in data:
            value = data[key]
            if isinstance(value, list) and len(value) == n and n > 0 and not isinstance(value[0], (list, dict)):
                records[key] = np.asarray(value if not isinstance(value[0], str) else [str(v) for v in value])
            else:
                meta[key] = value
    meta["label_version"] = version
    return GraspRecordSet(
        hand=hand.name,
        object_id=str(data[obj_key]),
        g=g,
        success=np.asarray(success, bool),
        records=records,
        object_set="MultiGripperGrasp",
        meta=meta,
        path=path,
    )


def read_mgg_dir(folder: str | Path, hand: Any, gripper: str | None = None) -> dict[str, GraspRecordSet]:
    """Every ``{gripper}-{object}.json`` in ``folder`` for one gripper -> object id -> GraspRecordSet."""
    folder = Path(folder)
    gripper = gripper or hand.name
    out: dict[str, GraspRecordSet] = {}
    for path in sorted(folder.glob(f"{gripper}-*.json")):
        rs = read_mgg_file(path, hand)
        out[rs.object_id] = rs
    if not out:
        raise DatasetError(f"{folder}: no files named {gripper}-<object>.json")
    return out


def to_mgg_dict(hand: Any, rs: GraspRecordSet) -> dict[str, Any]:
    """A GraspRecordSet as a MultiGripperGrasp v2 JSON dict (dataset joint order, root poses)."""
    order_idx = _joint_index(hand, "to_mgg_dict")
    pose = g_to_root(hand, rs.g) if len(rs) else np.zeros((0, 7))
    out: dict[str, Any] = {
        "gripper": hand.name,
        "object_id": rs.object_id,
        "pose": pose.tolist(),
        "dofs": rs.g[:, 9:][:, order_idx].astype(np.float64).tolist(),
        "result": rs.success.astype(int).tolist(),
    }
    return {k: v for k, v in out.items() if not (isinstance(v, float) and math.isnan(v))}
