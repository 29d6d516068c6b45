"""The grasp optimiser's step, shared by synthesis (annealed MALA, g2g.data.synth) and test-time refinement
(g2g.method.refine): both descend the same energy (g2g.data.energy) with the same RMS-normalised step, on a copy of
the hand on the optimiser's device (g2g.hands.device)."""

from __future__ import annotations

import torch

from g2g.geometry import matrix_to_rot6d, rot6d_to_matrix
from g2g.hands.device import hand_on_device  # re-exported: synthesis and refinement import it from here

__all__ = ["rms_normalised_step", "hand_on_device"]


def rms_normalised_step(g: torch.Tensor, grad: torch.Tensor, rms: torch.Tensor, step: float, scale: torch.Tensor,
                        mu: float) -> tuple[torch.Tensor, torch.Tensor]:
    """One gradient step normalised by the batch's running RMS gradient (DexGraspNet's, with its weighting),
    the rotation re-orthonormalised: (new grasps, new running mean square). ``scale`` weights each parameter."""
    rms = mu * (grad**2).mean(0) + (1 - mu) * rms  # (sic) DexGraspNet's weighting
    g_new = g - step * scale * grad / (torch.sqrt(rms) + 1e-6)
    return torch.cat([g_new[:, :3], matrix_to_rot6d(rot6d_to_matrix(g_new[:, 3:9])), g_new[:, 9:]], -1), rms
