"""Exponential moving average of a model's weights, swappable into the model for validation and export."""

from __future__ import annotations

from contextlib import contextmanager
from typing import Any, Iterator

import torch
from torch import nn


class EMA:
    """Shadow copies of a model's floating-point parameters.

    ``update(model, step)`` after the optimiser step that completes ``step`` (1-based): while
    ``step < start`` the shadow is a copy of the weights; from ``start`` on it is
    ``shadow = decay * shadow + (1 - decay) * weight``. Buffers are not averaged: exports take them
    from the model.
    """

    def __init__(self, model: nn.Module, decay: float, start: int = 0) -> None:
        if not 0.0 <= decay < 1.0:
            raise ValueError(f"EMA decay must be in [0, 1), got {decay}")
        self.decay = float(decay)
        self.start = int(start)
        self.num_averaged = 0
        self.shadow: dict[str, torch.Tensor] = {
            name: p.detach().clone() for name, p in model.named_parameters() if p.is_floating_point()
        }

    @torch.no_grad()
    def update(self, model: nn.Module, step: int) -> None:
        """Fold the model's current weights in (a copy before ``start``, the average from it on).

        One fused multi-tensor call per dtype group instead of one small kernel per parameter: on a GPU the
        per-parameter loop was ~8 % of a mid-size bridge step's host time (py-spy, docs/PERFORMANCE.md);
        the result is bitwise that of the per-tensor ``lerp_``/``copy_`` (test)."""
        params = dict(model.named_parameters())
        shadows = list(self.shadow.values())
        weights = [params[name].detach().to(shadow.dtype) for name, shadow in self.shadow.items()]
        averaging = step >= self.start
        if averaging:
            torch._foreach_lerp_(shadows, weights, 1.0 - self.decay)
            self.num_averaged += 1
        else:
            torch._foreach_copy_(shadows, weights)

    @contextmanager
    def swapped(self, model: nn.Module) -> Iterator[nn.Module]:
        """Inside the block the model holds the EMA weights; its own weights come back afterwards."""
        params = dict(model.named_parameters())
        backup = {name: params[name].detach().clone() for name in self.shadow}
        with torch.no_grad():
            for name, shadow in self.shadow.items():
                params[name].copy_(shadow)
        try:
            yield model
        finally:
            with torch.no_grad():
                for name, saved in backup.items():
                    params[name].copy_(saved)

    def ema_state_dict(self, model: nn.Module) -> dict[str, torch.Tensor]:
        """``model.state_dict()`` with the EMA weights in place of the parameters (for inference/export)."""
        state = {k: v.detach().clone() for k, v in model.state_dict().items()}
        state.update({k: v.detach().clone() for k, v in self.shadow.items()})
        return state

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue averaging exactly (for checkpoints)."""
        return {"decay": self.decay, "start": self.start, "num_averaged": self.num_averaged, "shadow": self.shadow}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        missing = set(self.shadow) ^ set(state["shadow"])
        if missing:
            raise KeyError(f"EMA state does not match the model's parameters: {sorted(missing)[:5]}")
        with torch.no_grad():
            for name, value in state["shadow"].items():
                self.shadow[name].copy_(value)
        self.num_averaged = int(state.get("num_averaged", 0))
