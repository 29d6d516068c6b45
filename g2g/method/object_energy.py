"""The object-contact energy of grasps: the synthesis' penetration and contact-distance terms (issue 30).

Two precision options use it, both beyond the paper: the object-aware head (``vae.object_head``) is trained on it,
and physics-guided sampling (``[guidance]``) follows its gradient with respect to the latent, through the decoder,
in the last sampler steps. The terms are :func:`g2g.data.energy.grasp_energy`'s: E_pen (hand inside the object and
object inside the hand, metres summed over points) and E_dis (|SDF| of the grasp's ``num_contacts`` contact
candidates nearest the surface, chosen afresh for each call and held fixed within it).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import torch

from g2g.data.energy import grasp_energy, make_context
from g2g.method.refine import nearest_contacts

if TYPE_CHECKING:
    from g2g.data.config import SynthConfig


class ContactEnergy:
    """w_pen E_pen + w_dis E_dis of grasps of ``hand``; one energy context per (object, device), made once."""

    def __init__(self, hand: Any, synth_cfg: SynthConfig, w_pen: float, w_dis: float, num_contacts: int) -> None:
        self.hand, self.synth_cfg = hand, synth_cfg
        self.w_pen, self.w_dis, self.num_contacts = float(w_pen), float(w_dis), int(num_contacts)
        self._ctx: dict[tuple[str, str], Any] = {}

    def context(self, obj: Any, device: torch.device) -> Any:
        key = (str(getattr(obj, "id", id(obj))), str(device))
        if key not in self._ctx:
            self._ctx[key] = make_context(self.hand, obj, self.synth_cfg, device)
        return self._ctx[key]

    def terms(self, obj: Any, g: torch.Tensor) -> dict[str, torch.Tensor]:
        """{'pen', 'dis', 'total'}: (B,) each, differentiable with respect to g (B, 9 + dof)."""
        idx = nearest_contacts(self.hand, obj, g.detach(), self.num_contacts)
        e = grasp_energy(self.hand, obj, g, idx, self.context(obj, g.device), self.synth_cfg)
        return {"pen": e["pen"], "dis": e["dis"], "total": self.w_pen * e["pen"] + self.w_dis * e["dis"]}


def object_head_loss(vae: Any, energy: ContactEnergy, obj: Any, g_dec: torch.Tensor,
                     g_true: torch.Tensor) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """(loss, metrics) of the object-aware head on decoded grasps ``g_dec`` (B, P) of dataset grasps ``g_true``:
    the VAE's mesh loss to the dataset grasp (alpha, mesh_scale) plus the contact energy of the corrected grasp."""
    cfg = vae.cfg
    g = vae.usable(vae.object_head(vae, obj, g_dec.detach()))
    terms = energy.terms(obj, g)
    with torch.no_grad():
        v = vae.hand.mesh_vertices(g_true.to(g))
    mesh = (cfg.mesh_scale * (vae.hand.mesh_vertices(g) - v)).square().sum(-1).mean()
    loss = cfg.alpha * mesh + terms["total"].mean()
    return loss, {"head_mesh": mesh.detach(), "head_pen": terms["pen"].mean().detach(),
                  "head_dis": terms["dis"].mean().detach(), "head_loss": loss.detach()}
