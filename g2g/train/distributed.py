"""torchrun DDP for the Trainer: process group, gradient-syncing wrapper, and the few collectives it needs.

A process launched without torchrun (WORLD_SIZE unset or 1) never touches torch.distributed, so the
same training code runs single-process and multi-process.
"""

from __future__ import annotations

from typing import Any

import torch
import torch.distributed as dist
from torch import nn
from torch.nn.parallel import DistributedDataParallel

from g2g.runtime import DistInfo, dist_info


def setup(device: torch.device) -> DistInfo:
    """Join torchrun's process group when WORLD_SIZE > 1 (nccl on CUDA, gloo on CPU); a no-op otherwise."""
    info = dist_info()
    if info.distributed and not dist.is_initialized():
        backend = "nccl" if device.type == "cuda" else "gloo"
        kwargs: dict[str, Any] = {"backend": backend, "rank": info.rank, "world_size": info.world_size}
        if backend == "nccl":
            kwargs["device_id"] = device
        dist.init_process_group(**kwargs)
    if dist.is_initialized():
        return DistInfo(rank=dist.get_rank(), local_rank=info.local_rank, world_size=dist.get_world_size())
    return DistInfo()


def active() -> bool:
    """A process group with more than one rank is running."""
    return dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1


def shutdown() -> None:
    """Leave the process group (call once at the end of a torchrun program)."""
    if dist.is_available() and dist.is_initialized():
        dist.destroy_process_group()


class StepForward(nn.Module):
    """``forward(batch, step)`` = ``module.training_step(batch, step)``, so DDP's gradient hooks run.

    DDP only syncs gradients of computations that went through its ``forward``; calling
    ``module.training_step`` directly would silently train each rank on its own.
    """

    def __init__(self, module: nn.Module) -> None:
        super().__init__()
        self.module = module

    def forward(self, batch: Any, step: int) -> Any:
        return self.module.training_step(batch, step)


def wrap(module: nn.Module, device: torch.device) -> nn.Module:
    """The callable the loop trains through: ``StepForward(module)``, DDP-wrapped when distributed."""
    step_forward = StepForward(module)
    if not active():
        return step_forward

    device_ids = [device.index] if device.type == "cuda" else None
    unused = bool(getattr(module, "find_unused_parameters", False))
    return DistributedDataParallel(step_forward, device_ids=device_ids, find_unused_parameters=unused)


def barrier() -> None:
    if active():
        dist.barrier()


def all_gather_object(obj: Any) -> list[Any]:
    """``obj`` from every rank, in rank order (``[obj]`` single-process)."""
    if not active():
        return [obj]
    out: list[Any] = [None] * dist.get_world_size()
    dist.all_gather_object(out, obj)
    return out


def any_rank(flag: bool, device: torch.device) -> bool:
    """True on every rank when ``flag`` is true on at least one (a tiny all-reduce)."""
    if not active():
        return flag
    t = torch.tensor([1.0 if flag else 0.0], device=device)
    dist.all_reduce(t, op=dist.ReduceOp.MAX)
    return bool(t.item() > 0)


def mean_over_ranks(values: torch.Tensor) -> torch.Tensor:
    """Element-wise mean of a tensor over ranks (the tensor itself single-process)."""
    if not active():
        return values
    values = values.clone()
    dist.all_reduce(values, op=dist.ReduceOp.SUM)
    return values / dist.get_world_size()
