"""Stage 2: the latent Schrödinger bridge, trained with [SF]²M on OT-coupled latent pairs (paper Alg. 1, centre)."""

from __future__ import annotations

from typing import Any, Iterable

import torch

from g2g import registry
from g2g.bridge.sf2m import sf2m_loss, sf2m_targets
from g2g.data.config import ObservationConfig
from g2g.method.coupling import LatentBank, LatentStandardiser, couple_from_bank, draw_objects, draw_picks, step_rng
from g2g.train.module import TrainModule, compile_in_place


class BridgeNets(torch.nn.Module):
    """v_θ and s_θ: two backbones, or one shared trunk with two heads (``bridge.shared_trunk``)."""

    def __init__(self, backbone_cfg: Any, latent_dim: int, object_global_dim: int, object_local_dim: int,
                 num_anchors: int, shared_trunk: bool = False) -> None:
        super().__init__()
        dims = dict(latent_dim=latent_dim, object_global_dim=object_global_dim, object_local_dim=object_local_dim,
                    num_anchors=num_anchors)
        self.shared_trunk = shared_trunk
        if shared_trunk:
            self.trunk = registry.build("bridge_net", backbone_cfg, num_outputs=2, **dims)
        else:
            self.v = registry.build("bridge_net", backbone_cfg, num_outputs=1, **dims)
            self.s = registry.build("bridge_net", backbone_cfg, num_outputs=1, **dims)

    def forward(self, t: torch.Tensor, z: torch.Tensor, cond: Any) -> tuple[torch.Tensor, torch.Tensor]:
        """(v, s), each (B, Z)."""
        if self.shared_trunk:
            out = self.trunk(t, z, cond)
            return out[:, 0], out[:, 1]
        return self.v(t, z, cond)[:, 0], self.s(t, z, cond)[:, 0]

    def drift_fns(self, cond: Any) -> tuple[Any, Any]:
        """(v_fn, s_fn) for a sampler, each running only its own network; a shared trunk runs once per z
        (Euler–Maruyama asks for v and s at the same z in turn). A backbone with ``bind(cond)`` (the cached
        U-ViT) does its step-independent work here, once, instead of at every step."""
        if not self.shared_trunk:
            v, s = _bound(self.v, cond), _bound(self.s, cond)
            return (lambda t, z: v(t, z)[:, 0]), (lambda t, z: s(t, z)[:, 0])
        trunk = _bound(self.trunk, cond)
        last: dict[str, Any] = {}

        def both(t: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
            if last.get("z") is not z:
                last["z"], last["out"] = z, trunk(t, z)
            return last["out"]

        return (lambda t, z: both(t, z)[:, 0]), (lambda t, z: both(t, z)[:, 1])


def _bound(net: torch.nn.Module, cond: Any) -> Any:
    """f(t, z) = net(t, z, cond); through ``net.bind`` where the backbone can precompute its condition."""
    if hasattr(net, "bind"):
        return net.bind(cond)
    return lambda t, z: net(t, z, cond)


class BridgeModule(TrainModule):
    """Frozen source/target VAEs and object encoder, trainable bridge nets; one step = a few objects' OT pairs."""

    def __init__(self, nets: BridgeNets, src_vae: torch.nn.Module, tgt_vae: torch.nn.Module,
                 src_std: LatentStandardiser, tgt_std: LatentStandardiser, encoder: torch.nn.Module,
                 dataset: Any, val_dataset: Any, planner: Any, cost_label: str, latent_cost: bool, sigma: float,
                 objects_per_step: int, seed: int = 0, train_encoder: bool = False, obs_cfg: ObservationConfig | None = None) -> None:
        super().__init__()
        self.nets = nets
        self.src_vae, self.tgt_vae, self.encoder = src_vae, tgt_vae, encoder
        self.src_std, self.tgt_std = src_std, tgt_std
        for m in (src_vae, tgt_vae) + (() if train_encoder else (encoder,)):
            m.eval()
            m.requires_grad_(False)
        self.train_encoder = train_encoder
        self.dataset, self.val_dataset, self.planner = dataset, val_dataset, planner
        self.cost_label, self.latent_cost = cost_label, latent_cost
        self.sigma, self.objects_per_step, self.seed = float(sigma), int(objects_per_step), int(seed)
        self._tokens: dict[str, Any] | None = None if train_encoder else {}  # frozen encoder: tokens once per object
        # frozen VAEs: every usable grasp observed and encoded once (train and validation objects)
        encoders = {dataset.source_hand: (src_vae, src_std), dataset.target_hand: (tgt_vae, tgt_std)}

        obs_cfg = obs_cfg or ObservationConfig()
        self.bank = LatentBank(dataset, encoders, obs_cfg, seed)
        self.val_bank = LatentBank(val_dataset, encoders, obs_cfg, seed + 1) if val_dataset is not None else None

    def train(self, mode: bool = True) -> "BridgeModule":
        super().train(mode)
        for m in (self.src_vae, self.tgt_vae) + (() if self.train_encoder else (self.encoder,)):
            m.eval()  # frozen parts never leave eval mode (no dropout, fixed norms)
        return self

    def compile_networks(self) -> list[str]:
        """The trainable nets (v and s, a shared trunk, or the diffusion model's one); the OT coupling stays eager."""
        return compile_in_place(self.nets, [name for name, _ in self.nets.named_children()], "nets")

    def _batches(self, dataset: Any, step: int, rank: int, world_size: int) -> list[Any]:
        rng = step_rng(self.seed, step, rank)
        ids = draw_objects(dataset.object_ids, self.objects_per_step, step, rank, world_size, self.seed)
        return draw_picks(dataset, ids, dataset.cfg.batch_size, rng)

    def train_batch(self, step: int, rank: int, world_size: int, generator: Any = None) -> Any:
        return ("train", self._batches(self.dataset, step, rank, world_size))

    def transfer_batch(self, batch: Any, device: Any) -> Any:
        return batch  # positions only; the bank's latents are moved once per device

    @property
    def device(self) -> torch.device:
        return self.src_std.mean.device

    def pairs(self, batch: Any) -> Any:
        which, picks = batch
        dataset, bank = (self.dataset, self.bank) if which == "train" else (self.val_dataset, self.val_bank)
        cache = self._tokens if which == "train" else None
        if cache:
            dev = next(iter(cache.values())).global_.device
            if dev != self.device:  # moved to another device: encode again there
                cache.clear()
        return couple_from_bank(picks, bank, dataset, self.encoder, self.planner, self.cost_label, self.latent_cost,
                                self.device, cache)

    def loss(self, batches: list[Any], generator: torch.Generator | None = None) -> tuple[torch.Tensor, dict[str, float]]:
        p = self.pairs(batches)
        t, zt, u, noise, lam = sf2m_targets(p.z0, p.z1, self.sigma, generator)
        v, s = self.nets(t, zt, p.cond)
        loss, metrics = sf2m_loss(v, s, u, noise, lam)
        metrics = {k: float(x) for k, x in metrics.items()}
        metrics["ot_cost"] = p.ot_cost
        return loss, metrics

    def training_step(self, batch: Any, step: int) -> tuple[torch.Tensor, dict[str, float]]:
        gen = torch.Generator(device=self.device).manual_seed(self.seed * 1_000_003 + step)
        return self.loss(batch, gen)

    def val_batches(self) -> Iterable[Any]:
        if self.val_dataset is None or not len(self.val_dataset):
            return []
        return [("val", self._batches(self.val_dataset, 10_000_000 + k, 0, 1)) for k in range(2)]

    @torch.no_grad()
    def validation_step(self, batch: Any, step: int) -> dict[str, float]:
        gen = torch.Generator(device=self.device).manual_seed(12345)
        _, metrics = self.loss(batch, gen)
        return metrics
