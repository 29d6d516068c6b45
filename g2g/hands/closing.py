"""Which way each joint closes the hand, inferred from the geometry (not from the larger side of its range).

A joint closes the hand when moving it brings the fingertips toward the palm's grasp centre and
toward each other. Each actuated joint is stepped (``STEP`` rad, at most half the room to its limit)
to each side of the open pose, and the fingertips ``p_i`` are scored with

    f(c) = sum_i |p_i - c| + sum_{i<k} |p_i - p_k| / (F - 1)

1. ``c`` = the grasp centre: the palm link's centre moved along its normal (thinnest extent) by half
   the fingertips' median distance, on the side where the open fingertips hang (by over 2 cm: a claw,
   a gripper whose fingers stand out of the palm), else on the side the joints' steps approach most
   (summed over joints; a flat hand's curling fingers, an opposed thumb). The side that lowers ``f``
   by clearly more than the other side (``DECISIVE`` x the tips' displacement) closes. This settles
   flexion whatever the ranges: symmetric (D'Claw), or positive-opens (Barrett BH8, grippers);
2. a joint step 1 leaves undecided is scored with ``c`` = the open fingertips' centroid (toward each
   other: opposed fingers, adduction);
3. a joint that moves no tip by ``MIN_MOVE`` (a thumb rotating about itself), or that neither score
   decides (spread joints swinging fingers sideways), gets 0: it takes no part in closing.

Without palm geometry the grasp centre is the fingertips' centroid. ``range_sign`` is the rule this
replaces (the larger side of the range), kept for comparison.

``hands init`` writes the result as the spec's ``[closing]`` table (``--closing JOINT=+|-``
overrides one joint); ``hands check`` closes the hand with it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import torch

STEP = 0.3
"""Largest trial step (rad or m) of a joint from the open pose."""
DECISIVE = 0.2
"""A side closes when it lowers the objective by this share of the tips' displacement more than the other."""
MIN_MOVE = 0.002
"""A joint whose step moves no fingertip by this much (m) takes no part in closing."""


def range_sign(lo: float, hi: float, q0: float) -> int:
    """The old rule: the larger side of the range; 0 when the range is (nearly) symmetric about q0."""
    up, down = hi - q0, q0 - lo
    if abs(up - down) < 0.1 * (hi - lo):
        return 0
    return 1 if up >= down else -1


def _objective(tips: torch.Tensor, centre: torch.Tensor) -> float:
    """Fingertips' distance to the grasp centre plus their mean pairwise distance."""
    d = float((tips - centre).norm(dim=-1).sum())
    if len(tips) > 1:
        d += float(torch.cdist(tips, tips).sum() / 2 / (len(tips) - 1))
    return d


Tips = Callable[[torch.Tensor], torch.Tensor]
"""g (param_dim,) -> (F, 3) fingertip points; default: the hand's fingertips."""


def _trials(hand: Any, tips: Tips) -> list[dict[int, tuple[torch.Tensor, float]]]:
    """Per joint: side (+1/-1) -> (fingertips after the step, largest tip displacement)."""
    q0 = hand.open_joints()
    lo, hi = hand.joint_limits[:, 0], hand.joint_limits[:, 1]
    t0 = tips(hand.canonical_g(q0)).detach().double()
    out = []
    for j in range(hand.dof):
        sides = {}
        for s in (1, -1):
            room = float(hi[j] - q0[j]) if s > 0 else float(q0[j] - lo[j])
            if room < 0.05:
                continue
            q = q0.clone()
            q[j] += s * min(STEP, 0.5 * room)
            t = tips(hand.canonical_g(q)).detach().double()
            sides[s] = (t, float((t - t0).norm(dim=-1).max()))
        out.append(sides)
    return out


def _decide(sides: dict[int, tuple[torch.Tensor, float]], f0: float, centre: torch.Tensor) -> int:
    """+1/-1 when one side clearly lowers the objective (more than the other side), else 0."""
    moves = max(m for _, m in sides.values())
    df = {s: _objective(t, centre) - f0 for s, (t, _) in sides.items()}
    best = min(df, key=df.get)
    other = [v for s, v in df.items() if s != best]
    margin = DECISIVE * moves
    if df[best] < 0 and (other[0] - df[best] > margin if other else -df[best] > margin):
        return best
    return 0


def palm_normal(hand: Any) -> tuple[np.ndarray, np.ndarray] | None:
    """(centre, unit normal) of the palm link's surface points in palm-frame coordinates (the normal's sign
    is arbitrary); None when the palm link has no geometry."""
    g0 = hand.canonical_g()
    sp = hand.surface_points(g0).detach().double().numpy()
    palm = sp[(hand.surface_point_link == hand.link_names.index(hand.palm_link)).cpu().numpy()]
    if len(palm) < 3:
        return None
    centre = palm.mean(0)
    _, _, vt = np.linalg.svd(palm - centre, full_matrices=False)
    return centre, vt[-1]


def grasp_centre(hand: Any, tips: Tips | None = None, trials: list | None = None) -> torch.Tensor:
    """The palm's grasp centre: the palm centre moved along the palm normal by half the fingers' reach,
    on the side where the open fingertips hang, else where moving the joints brings them closest
    (summed over joints); the open fingertips' centroid when the palm has no geometry."""
    tips = tips or hand.fingertips
    t0 = tips(hand.canonical_g()).detach().double()
    normal = palm_normal(hand)
    if normal is None:
        return t0.mean(0)
    centre, n = normal
    tips = t0.numpy()
    length = float(np.median(np.linalg.norm(tips - centre, axis=1)))
    fronts = {s: torch.tensor(centre + s * 0.5 * length * n, dtype=torch.float64) for s in (1.0, -1.0)}
    hang = float(np.mean((tips - centre) @ n))
    if abs(hang) > 0.02:  # the open fingertips hang on one side (a claw, a gripper)
        return fronts[float(np.sign(hang))]
    trials = _trials(hand, tips) if trials is None else trials

    def approach(front: torch.Tensor) -> float:
        f0 = _objective(t0, front)
        return sum(max(0.0, f0 - min(_objective(t, front) for t, _ in sides.values())) for sides in trials if sides)

    return max(fronts.values(), key=approach)


def infer_closing(hand: Any, tips: Tips | None = None) -> dict[str, int]:
    """joint name -> +1 / -1 (the side that closes the hand) or 0, from the geometry (module docstring)."""
    tips = tips or hand.fingertips
    t0 = tips(hand.canonical_g()).detach().double()
    trials = _trials(hand, tips)
    front, centroid = grasp_centre(hand, tips, trials), t0.mean(0)
    f_front, f_centroid = _objective(t0, front), _objective(t0, centroid)
    signs = {}
    for j, sides in enumerate(trials):
        moved = bool(sides) and max(m for _, m in sides.values()) >= MIN_MOVE
        s = _decide(sides, f_front, front) if moved else 0
        if moved and s == 0:  # not toward the palm's front: toward each other?
            s = _decide(sides, f_centroid, centroid)
        signs[hand.joint_names[j]] = s
    return signs


def closing_signs(hand: Any) -> dict[str, int]:
    """The spec's ``[closing]`` table, or (a spec without one: the built-ins) the inferred signs."""
    return dict(hand.spec.closing) if hand.spec.closing is not None else infer_closing(hand)


def closing_joints(hand: Any, signs: dict[str, int] | None = None, fraction: float = 0.5) -> torch.Tensor:
    """(dof,) joints moved from open by ``fraction`` of the room toward each joint's closing side."""
    signs = closing_signs(hand) if signs is None else signs
    lo, hi = hand.joint_limits[:, 0], hand.joint_limits[:, 1]
    q = hand.open_joints().clone()
    for j, name in enumerate(hand.joint_names):
        s = signs.get(name, 0)
        if s > 0:
            q[j] = q[j] + fraction * (hi[j] - q[j])
        elif s < 0:
            q[j] = q[j] - fraction * (q[j] - lo[j])
    return q
