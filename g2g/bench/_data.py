"""Grasps for the benchmarks: a dataset's successful grasps when a data root is there, else heuristic poses."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from g2g.bench.costs import near_object_grasps

DEFAULT_ROOT = "data/g2g-default"


def dataset_or_heuristic_grasps(hand_name: str, object_id: str, n: int, root: str | Path = DEFAULT_ROOT,
                                seed: int = 0) -> tuple[Any, Any, torch.Tensor, str]:
    """(hand, object, (n', 9+dof) grasps, where they came from): the first n successful grasps of the data
    root's (hand, object) file, else n heuristic palm-toward-object poses (g2g.bench.costs.near_object_grasps)."""
    from g2g.hands import load_hand  # light: g2g bench imports every benchmark module to list them
    from g2g.objects import load_object_set

    hand = load_hand(hand_name)
    obj = load_object_set("procedural").get(object_id)
    path = Path(root) / "grasps" / hand_name / f"{object_id}.npz"
    if path.exists():
        from g2g.data.storage import load_grasps

        rs = load_grasps(path)
        rows = np.nonzero(rs.success)[0][:n]
        return hand, obj, torch.as_tensor(rs.g[rows], dtype=torch.float32), f"{path} (successful grasps)"

    return hand, obj, near_object_grasps(hand, obj, n, seed), "heuristic poses near the object (no dataset found)"
