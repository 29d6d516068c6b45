"""Stage 1: one VAE per hand, trained on that hand's observed dataset grasps (paper Alg. 1, left)."""

from __future__ import annotations

from typing import Any, Iterable

import numpy as np
import torch

from g2g.data.config import ObservationConfig, SynthConfig
from g2g.geometry import rot6d_to_matrix
from g2g.method.grasp_pool import HandGraspPool, SurfaceDraw
from g2g.method.object_energy import ContactEnergy, object_head_loss
from g2g.train.module import TrainModule, compile_in_place


def grasp_errors(g_hat: torch.Tensor, g: torch.Tensor) -> dict[str, float]:
    """Reconstruction errors in the units users read: parameter L2 (the paper's VAE table) with its standard
    error over the grasps (``param_l2_se``, so that two VAEs' rows can be told apart), translation (m), rotation
    (rad, geodesic) and joints (rad, mean absolute); ``n`` is the number of grasps."""
    g_hat, g = g_hat.double(), g.double()
    R1, R2 = rot6d_to_matrix(g_hat[:, 3:9]), rot6d_to_matrix(g[:, 3:9])
    cos = ((R1.transpose(-1, -2) @ R2).diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2
    diff = g_hat - g
    l2 = diff.norm(dim=-1)
    n = l2.numel()
    return {
        "param_l2": float(l2.mean()),
        "param_l2_se": float(l2.std() / n ** 0.5) if n > 1 else float("nan"),
        "n": float(n),
        "param_mse": float((diff ** 2).mean()),
        "translation_m": float(diff[:, :3].norm(dim=-1).mean()),
        "rotation_rad": float(torch.arccos(cos.clamp(-1, 1)).mean()),
        "joints_rad": float(diff[:, 9:].abs().mean()),
    }


class VAEModule(TrainModule):
    """Trains a :class:`g2g.models.vae.HandVAE` on one hand's grasps; validates on held-out objects."""

    def __init__(self, vae: torch.nn.Module, train_pool: HandGraspPool, val_pool: HandGraspPool | None,
                 obs_cfg: ObservationConfig, batch_size: int, seed: int = 0, val_size: int = 256,
                 rotate: bool = False, synth_cfg: SynthConfig | None = None) -> None:
        super().__init__()
        self.vae = vae
        self.train_pool, self.val_pool = train_pool, val_pool
        self.obs_cfg, self.batch_size, self.seed, self.val_size = obs_cfg, batch_size, seed, val_size
        self.rotate = rotate
        self._val: list[tuple[torch.Tensor, torch.Tensor]] | None = None
        self.energy = None
        if getattr(vae, "object_head", None) is not None:  # beyond the paper: the object-aware head (issue 30)
            c = vae.cfg
            self.synth_cfg = synth_cfg or SynthConfig()
            self.energy = ContactEnergy(vae.hand, self.synth_cfg, c.object_head_pen, c.object_head_dis,
                                        c.object_head_contacts)
        self._head_objects: dict[tuple[str, str], Any] = {}

    def compile_networks(self) -> list[str]:
        """The point encoder and the two MLPs; the hand's FK (the mesh loss) stays eager."""
        return compile_in_place(self.vae, ("encoder", "to_latent", "decoder"), "vae")

    def train_batch(self, step: int, rank: int, world_size: int, generator: Any = None) -> Any:
        """Surface observations leave the FK to training_step (on the training device); others are observed here."""
        rng = np.random.default_rng([self.seed, step, rank])
        if self.obs_cfg.kind == "surface":
            batch = self.train_pool.draw_unobserved(self.batch_size, rng, self.obs_cfg, rotate=self.rotate)
        else:
            batch = self.train_pool.draw(self.batch_size, rng, self.obs_cfg, rotate=self.rotate)
        if self.energy is None:
            return batch
        # the head's grasps come from their own stream: the VAE's batches stay those it draws without the head
        head = self.train_pool.draw_object(self.vae.cfg.object_head_batch,
                                           np.random.default_rng([self.seed, step, rank, 1]), self.obs_cfg)
        return {"vae": batch, "head": head}

    def training_step(self, batch: Any, step: int) -> tuple[torch.Tensor, dict[str, float]]:
        head = None
        if isinstance(batch, dict):
            batch, head = batch["vae"], batch["head"]
        if isinstance(batch, SurfaceDraw):
            loss, metrics = self.vae.loss(batch.observe(self.vae.hand), batch.g)
        else:
            points, g = batch
            loss, metrics = self.vae.loss(points, g)
        if head is not None:
            h_loss, h_metrics = self._head_loss(*head)
            loss = loss + h_loss
            metrics = {**metrics, **h_metrics}
        return loss, metrics

    def _head_loss(self, oid: str, points: torch.Tensor | SurfaceDraw, g: torch.Tensor) -> tuple[torch.Tensor, dict[str, Any]]:
        """The object-aware head on decoded grasps of one object (the decoder's output held fixed)."""
        vae = self.vae
        if isinstance(points, SurfaceDraw):
            points = points.observe(vae.hand)
        with torch.no_grad():
            if vae.encodes_params:
                z = vae.encode_params(g)
            else:
                mu, logvar = vae.encode(points)
                z = vae.reparameterise(mu, logvar) if self.training else mu
            g_dec = vae.usable(vae.denormalise(vae.decode_raw(z)))
        return object_head_loss(vae, self.energy, self._head_object(oid, g.device), g_dec, g)

    def _head_object(self, oid: str, device: torch.device) -> Any:
        """The object as the synthesis energy sees it: mesh SDFs as the [data] sdf_grid lattice, on ``device``
        (the exact mesh SDF's closest-triangle search was 60 % of a head step on the CPU)."""
        from g2g.objects.sdfgrid import FastSDFObject, GridSDF, cached_grid_object

        key = (oid, str(device))
        if key not in self._head_objects:
            obj = self.train_pool.objects.get(oid)
            fast = cached_grid_object(obj, self.synth_cfg.sdf_grid)  # built once, kept under G2G_CACHE
            if isinstance(fast, FastSDFObject) and fast.grid is not None:  # its own copy on the training device
                grid = GridSDF(obj, fast.grid.n, values=fast.grid.values.cpu().numpy()).to(device)
                fast = FastSDFObject(obj, fast.grid.n, grid=grid)
            self._head_objects[key] = fast
        return self._head_objects[key]

    def val_batches(self) -> Iterable[Any]:
        if self.val_pool is None:
            return []
        if self._val is None:
            n = min(self.val_size, len(self.val_pool))
            self._val = [self.val_pool.fixed(n, self.seed + 1, self.obs_cfg)]
        return self._val

    @torch.no_grad()
    def validation_step(self, batch: Any, step: int) -> dict[str, float]:
        points, g = batch
        mu, _ = self.vae.encode(points)
        out = grasp_errors(self.vae.decode(mu), g)
        if self.vae.encodes_params:  # the precise latent: its own reconstruction, and the distilled encoder's error
            mu_g = self.vae.encode_params(g)
            out["latent_mse"] = float((mu - mu_g).square().mean())
            out.update({f"precise_{k}": v for k, v in grasp_errors(self.vae.decode(mu_g), g).items()
                        if k in ("param_l2", "translation_m", "rotation_rad", "joints_rad")})
        return out
