"""The module protocol: a model that owns its math and its data; the Trainer owns everything else."""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any, Iterable, Protocol

import torch
from torch import nn

if TYPE_CHECKING:
    from g2g.train.config import TrainerConfig
    from g2g.runtime import DistInfo


class FitState(Protocol):
    """What ``on_fit_start`` may read of the Trainer that calls it (the Trainer is one; the module needs no more)."""

    device: torch.device
    step: int
    dist: "DistInfo"


class TrainModule(nn.Module):
    """Base class of everything the Trainer fits.

    Subclasses implement ``training_step`` and ``train_batch``; the rest has defaults. The training
    data come from the module and are a deterministic function of (seed, step, rank): the Trainer
    hands ``train_batch`` a CPU ``torch.Generator`` seeded from exactly those three numbers, so a
    resumed run sees the same batches and every DDP rank draws different ones without a sampler.
    """

    find_unused_parameters: bool = False
    """Set True in a subclass whose training_step leaves some trainable parameters unused (DDP must know)."""

    def training_step(self, batch: Any, step: int) -> tuple[torch.Tensor, dict[str, float]]:
        """The loss to minimise for ``batch`` (a scalar tensor) and metrics to log (floats or 0-d tensors)."""
        raise NotImplementedError(f"{type(self).__name__} must implement training_step(batch, step)")

    def validation_step(self, batch: Any, step: int) -> dict[str, float]:
        """Metrics of one validation batch (run under no_grad, in eval mode); averaged over ``val_batches``."""
        return {}

    def configure_optimizers(self, cfg: "TrainerConfig") -> torch.optim.Optimizer:
        """The optimiser: by default Adam over the trainable parameters with ``cfg``'s lr, betas, weight decay;
        fused (one kernel for all parameters) when they live on a GPU, where the multi-tensor path's host time
        was ~8 % of a mid-size bridge step (py-spy, docs/PERFORMANCE.md); on the CPU as before."""
        params = [p for p in self.parameters() if p.requires_grad]
        if not params:
            raise ValueError(f"{type(self).__name__} has no trainable parameters")
        fused = all(p.is_cuda for p in params) or None
        return torch.optim.Adam(params, lr=cfg.lr, betas=tuple(cfg.betas), weight_decay=cfg.weight_decay, fused=fused)

    def train_batch(self, step: int, rank: int, world_size: int, generator: torch.Generator) -> Any:
        """This rank's batch for ``step`` (0-based); draw all randomness from ``generator``."""
        raise NotImplementedError(f"{type(self).__name__} must implement train_batch(step, rank, world_size, generator)")

    def val_batches(self) -> Iterable[Any]:
        """The validation batches (the same every time); none by default."""
        return ()

    def transfer_batch(self, batch: Any, device: torch.device) -> Any:
        """Move a batch to ``device``: tensors inside dicts, lists, tuples and dataclasses, recursively."""
        return move_to(batch, device)

    def compile_networks(self) -> list[str]:
        """With the stage's ``compile = true``: compile in place the networks that the training step calls (see
        :func:`compile_in_place`) and name them. The default compiles nothing, and the Trainer refuses the option
        for a module that names none."""
        return []

    def on_fit_start(self, trainer: FitState) -> None:
        """Called once per ``fit`` after placement and resume, before the first step (e.g. to read trainer.device)."""


def move_to(obj: Any, device: torch.device) -> Any:
    """``obj`` with every tensor inside it moved to ``device`` (containers rebuilt, other values kept)."""
    if isinstance(obj, torch.Tensor):
        return obj.to(device, non_blocking=True)
    if isinstance(obj, dict):
        return type(obj)((k, move_to(v, device)) for k, v in obj.items())
    if isinstance(obj, tuple) and hasattr(obj, "_fields"):  # namedtuple
        return type(obj)(*(move_to(v, device) for v in obj))
    if isinstance(obj, (list, tuple)):
        return type(obj)(move_to(v, device) for v in obj)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        changes = {f.name: move_to(getattr(obj, f.name), device) for f in dataclasses.fields(obj) if f.init}
        return dataclasses.replace(obj, **changes)
    return obj


def compile_in_place(parent: nn.Module, names: Iterable[str], prefix: str) -> list[str]:
    """``torch.compile`` each named submodule of ``parent`` in place (``nn.Module.compile``, static shapes):
    its parameters and state-dict keys stay as they are, so checkpoints, the EMA and DDP see the same module.
    Only a module's ``__call__`` is compiled, so name the networks the step calls, not their owners."""
    done = []
    for name in names:
        child = getattr(parent, name, None)
        if isinstance(child, nn.Module):
            child.compile(dynamic=False)
            done.append(f"{prefix}.{name}")
    return done
