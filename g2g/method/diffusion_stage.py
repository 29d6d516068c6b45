"""The paper's generative baseline: a diffusion model over target latents, conditioned on the object and on the
source grasp's contact anchors, trained on the same OT-coupled pairs as the bridge (it never sees z0 itself)."""

from __future__ import annotations

from typing import Any

import torch

from g2g import registry
from g2g.method.bridge_stage import BridgeModule


class EpsNet(torch.nn.Module):
    """ε_θ(t, x_t | object, anchors): one backbone of the bridge's family; t is given in [0, 1]."""

    def __init__(self, backbone_cfg: Any, latent_dim: int, object_global_dim: int, object_local_dim: int,
                 num_anchors: int) -> None:
        super().__init__()
        self.net = registry.build("bridge_net", backbone_cfg, latent_dim=latent_dim, object_global_dim=object_global_dim,
                                  object_local_dim=object_local_dim, num_anchors=num_anchors, num_outputs=1)

    def forward(self, t: torch.Tensor, x: torch.Tensor, cond: Any) -> torch.Tensor:
        return self.net(t, x, cond)[:, 0]


class DiffusionModule(BridgeModule):
    """Same data path as the bridge (frozen VAEs, OT pairs, object tokens, source anchors); loss = ε-prediction."""

    def __init__(self, eps_net: EpsNet, diffusion: Any, **kwargs: Any) -> None:
        super().__init__(nets=eps_net, **kwargs)
        self.diffusion = diffusion

    def loss(self, batches: list[Any], generator: torch.Generator | None = None) -> tuple[torch.Tensor, dict[str, float]]:
        p = self.pairs(batches)
        loss, metrics = self.diffusion.loss(lambda t, x: self.nets(t, x, p.cond), p.z1, generator)
        metrics = {k: float(v) for k, v in metrics.items()}
        metrics["ot_cost"] = p.ot_cost
        return loss, metrics
