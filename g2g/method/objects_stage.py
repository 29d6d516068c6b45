"""The object encoder's pretraining: autoencode the training objects' point clouds (LION stands in here)."""

from __future__ import annotations

from typing import Any, Iterable

import numpy as np
import torch

from g2g.train.module import TrainModule, compile_in_place


class ObjectCloudPool:
    """Surface samples of a set of objects, redrawn per step (each draw a fresh sample of the same shape)."""

    def __init__(self, objects: Any, ids: list[str], num_points: int, variants: int = 8) -> None:
        self.ids = list(ids)
        self.num_points = num_points
        # a few fixed samples per object, drawn once: the encoder sees the shape, not one sample's noise
        self.clouds = {oid: torch.stack([torch.as_tensor(objects.get(oid).surface_samples(num_points, seed=v)[0]).float()
                                         for v in range(variants)]) for oid in self.ids}

    def draw(self, n: int, rng: np.random.Generator) -> torch.Tensor:
        """(n, P, 3) clouds of random objects."""
        out = []
        for k in rng.integers(0, len(self.ids), size=n):
            c = self.clouds[self.ids[int(k)]]
            out.append(c[int(rng.integers(0, len(c)))])
        return torch.stack(out)


class ObjectAEModule(TrainModule):
    """Trains :class:`g2g.models.object_encoder.ObjectAutoencoder` by Chamfer reconstruction."""

    def __init__(self, autoencoder: torch.nn.Module, train: ObjectCloudPool, val: ObjectCloudPool | None,
                 batch_size: int, seed: int = 0) -> None:
        super().__init__()
        self.autoencoder = autoencoder
        self.train_pool, self.val_pool = train, val
        self.batch_size, self.seed = batch_size, seed

    def compile_networks(self) -> list[str]:
        """The point decoders; the encoder's farthest-point sampling and neighbour search stay eager."""
        return compile_in_place(self.autoencoder, ("point_decoder", "coarse_decoder"), "autoencoder")

    def train_batch(self, step: int, rank: int, world_size: int, generator: Any = None) -> Any:
        return self.train_pool.draw(self.batch_size, np.random.default_rng([self.seed, step, rank]))

    def training_step(self, batch: Any, step: int) -> tuple[torch.Tensor, dict[str, float]]:
        return self.autoencoder.loss(batch)

    def val_batches(self) -> Iterable[Any]:
        if self.val_pool is None:
            return []
        return [torch.stack([c[0] for c in self.val_pool.clouds.values()])]

    @torch.no_grad()
    def validation_step(self, batch: Any, step: int) -> dict[str, float]:
        loss, metrics = self.autoencoder.loss(batch)
        return {"chamfer": float(loss), **{k: float(v) for k, v in metrics.items()}}
