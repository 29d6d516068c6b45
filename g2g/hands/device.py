"""A hand model on another torch device without moving the caller's: synthesis, test-time refinement and the
judge's preparation each run a hand where their tensors are (a GPU), while the caller keeps its own on the CPU."""

from __future__ import annotations

import copy
import weakref
from typing import Any

import torch

__all__ = ["hand_on_device"]

_DEVICE_COPIES: "weakref.WeakKeyDictionary[Any, Any]" = weakref.WeakKeyDictionary()
"""hand -> {device: its copy there} (kept here: nothing is set on a HandModel from outside)."""


def hand_on_device(hand: Any, device: Any) -> Any:
    """``hand`` where it already is on ``device``, else its copy there (made once per hand and device; HandModel.to
    moves in place, so the caller's model is never moved)."""
    device = torch.device(device)
    if getattr(hand, "device", None) == device or not hasattr(hand, "to"):
        return hand
    copies = _DEVICE_COPIES.setdefault(hand, {})
    if str(device) not in copies:
        copies[str(device)] = copy.deepcopy(hand).to(device)
    return copies[str(device)]
