"""The grasp optimiser's step, shared by synthesis (annealed MALA, g2g.data.synth) and test-time refinement
(g2g.method.refine): both descend the same energy (g2g.data.energy) with the same RMS-normalised step, on a copy of
the hand on the optimiser's device."""

from __future__ import annotations

import copy
import weakref
from typing import Any

import torch

from g2g.geometry import matrix_to_rot6d, rot6d_to_matrix

__all__ = ["rms_normalised_step", "hand_on_device"]


def rms_normalised_step(g: torch.Tensor, grad: torch.Tensor, rms: torch.Tensor, step: float, scale: torch.Tensor,
                        mu: float) -> tuple[torch.Tensor, torch.Tensor]:
    """One gradient step normalised by the batch's running RMS gradient (DexGraspNet's, with its weighting),
    the rotation re-orthonormalised: (new grasps, new running mean square). ``scale`` weights each parameter."""
    rms = mu * (grad**2).mean(0) + (1 - mu) * rms  # (sic) DexGraspNet's weighting
    g_new = g - step * scale * grad / (torch.sqrt(rms) + 1e-6)
    return torch.cat([g_new[:, :3], matrix_to_rot6d(rot6d_to_matrix(g_new[:, 3:9])), g_new[:, 9:]], -1), rms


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
