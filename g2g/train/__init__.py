"""Training: a module protocol (the math and the data) and a Trainer (loop, devices, EMA, checkpoints, DDP).

Importing this package is light; the torch-backed classes load on first use.
"""

from __future__ import annotations

from typing import Any

from g2g.train.config import TrainerConfig

_LAZY = {
    "Trainer": "g2g.train.trainer",
    "TrainingInterrupted": "g2g.train.trainer",
    "load_weights": "g2g.train.trainer",
    "load_checkpoint": "g2g.train.trainer",
    "TrainModule": "g2g.train.module",
    "EMA": "g2g.train.ema",
}

__all__ = ["TrainerConfig", *_LAZY]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'g2g.train' has no attribute {name!r}")
