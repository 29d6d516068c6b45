"""What several baselines share: the source grasp of a query, fingers' joint chains, palm-frame keypoints."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from functools import lru_cache
from pathlib import Path
from typing import Any

import torch

from g2g.geometry import pose_from_g, transform_points
from g2g.translator import TranslationQuery

FINGERS: tuple[str, ...] = ("thumb", "index", "middle", "ring", "little")
"""MANO finger order; finger f owns keypoints 1 + 4f .. 4 + 4f."""

TIP_AND_MIDDLE_KEYPOINTS: tuple[int, ...] = (4, 8, 12, 16, 20, 2, 6, 10, 14, 18)
"""Fingertips and the middle keypoint of each finger (MANO indices): what dex-retargeting's offline
position-retargeting configs target (``configs/offline/*.yml``)."""


class BaselineError(ValueError):
    """A query or hand a baseline cannot work with; the message says what is missing."""


def require_source_g(query: TranslationQuery, hand: Any, method: str) -> torch.Tensor:
    """The query's (B, 9 + source dof) source grasps on the hand's device/dtype; a clear error when absent."""
    g = query.source_g
    if g is None:
        raise BaselineError(f"baseline {method!r} retargets the source grasp itself: TranslationQuery.source_g is needed")
    g = torch.as_tensor(g).to(device=hand.device, dtype=hand.dtype)
    if g.dim() != 2 or g.shape[-1] != hand.param_dim:
        raise BaselineError(f"baseline {method!r}: source_g has shape {tuple(g.shape)}, expected (B, {hand.param_dim}) for hand {hand.name!r}")
    return g


def repeat_samples(g: torch.Tensor, k: int) -> torch.Tensor:
    """(B, D) -> (B, k, D): a deterministic baseline gives the same grasp for every sample."""
    return g[:, None, :].expand(-1, k, -1).contiguous()


@lru_cache(maxsize=None)
def _urdf_tree(urdf_path: str) -> tuple[dict[str, tuple[str, str, str]], dict[str, str]]:
    """child link -> (joint name, joint type, parent link); and movable joint -> child link."""
    root = ET.parse(urdf_path).getroot()
    parent_of: dict[str, tuple[str, str, str]] = {}
    for el in root.findall("joint"):
        child, parent = el.find("child"), el.find("parent")
        if child is None or parent is None:
            continue
        parent_of[child.get("link", "")] = (el.get("name", ""), el.get("type", ""), parent.get("link", ""))
    return parent_of, {j: c for c, (j, t, _) in parent_of.items() if t != "fixed"}


def movable_joints_to(hand: Any, link: str) -> list[str]:
    """Movable joints on the path from the root to ``link``, root first."""
    parent_of, _ = _urdf_tree(str(Path(hand.urdf_path)))
    out: list[str] = []
    while link in parent_of:
        joint, jtype, parent = parent_of[link]
        if jtype != "fixed":
            out.append(joint)
        link = parent
    return out[::-1]


def finger_joints(hand: Any) -> dict[str, list[int]]:
    """finger -> indices (into hand.joint_names) of the joints that move its keypoints, proximal first.

    A joint belongs to the first finger (MANO order) whose keypoints it moves, so a hand that repeats
    its ring finger's keypoints as the little finger's (Allegro) has no little-finger joints.
    """
    mimic = getattr(hand, "mimic_joints", {})

    def actuated(joint: str) -> str:  # a mimic joint moves with the actuated joint it follows
        for _ in range(len(mimic) + 1):
            if joint not in mimic:
                break
            joint = mimic[joint].parent
        return joint

    claimed: set[str] = set()
    out: dict[str, list[int]] = {}
    for f, finger in enumerate(FINGERS):
        names: list[str] = []
        for k in range(1 + 4 * f, 5 + 4 * f):
            for j in map(actuated, movable_joints_to(hand, hand.spec.keypoints[k].link)):
                if j not in claimed and j not in names:
                    names.append(j)
        claimed.update(names)
        out[finger] = [hand.joint_names.index(j) for j in names]
    return out


def joint_correspondence(source: Any, target: Any) -> list[tuple[int, int]]:
    """(target joint index, source joint index) pairs: same joint name, else same position in a finger
    whose chains have equal length in both hands. Joints left out have no counterpart."""
    pairs: dict[int, int] = {}
    for ti, name in enumerate(target.joint_names):
        if name in source.joint_names:
            pairs[ti] = source.joint_names.index(name)
    if pairs:
        return sorted(pairs.items())
    src, tgt = finger_joints(source), finger_joints(target)
    for finger in FINGERS:
        if len(src[finger]) == len(tgt[finger]) and src[finger]:
            for ti, si in zip(tgt[finger], src[finger]):
                pairs[ti] = si
    return sorted(pairs.items())


def palm_frame_keypoints(hand: Any, g: torch.Tensor) -> torch.Tensor:
    """(B, 21, 3) keypoints of grasps g expressed in each grasp's canonical palm frame."""
    kp = hand.keypoints(g)
    T = pose_from_g(g[..., :9])
    return transform_points(torch.linalg.inv(T), kp)


def unique_keypoints(hand: Any, indices: tuple[int, ...]) -> list[int]:
    """``indices`` without those whose (link, offset) repeats an earlier one (a hand that lacks a finger)."""
    seen: set[tuple[str, tuple[float, float, float]]] = set()
    out = []
    for i in indices:
        kp = hand.spec.keypoints[i]
        key = (kp.link, kp.offset)
        if key not in seen:
            seen.add(key)
            out.append(i)
    return out
