"""Trainer settings: one plain dataclass, importable without torch (config loading stays light)."""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Literal

from g2g.relevance import relevant
from g2g.runtime import check_device_name

RESUMABLE = {"resumable": True}
"""Field metadata of trainer settings a resume may change: how a training runs, or how long, not what its weights
so far are (``resumable_keys``; the guard of g2g.method.runs.claim_stage_dir)."""


@dataclass
class TrainerConfig:
    """How one training stage runs: steps, optimiser, schedule, EMA, precision, device, logging, checkpoints."""

    steps: int = field(default=1000, metadata=RESUMABLE)
    """Total optimiser steps of the run (a resumed run continues up to this count)."""

    lr: float = 3e-4
    """Peak learning rate of the default Adam optimiser, reached after the warm-up."""

    betas: tuple[float, float] = (0.9, 0.999)
    """Adam's (beta1, beta2) moment decay rates."""

    weight_decay: float = 0.0
    """Adam's L2 weight decay (coupled, as torch.optim.Adam applies it)."""

    warmup_steps: int = 0
    """Linear learning-rate warm-up: step s (0-based) uses lr * min(1, (s + 1) / warmup_steps); 0 = none."""

    lr_schedule: Literal["constant", "cosine"] = relevant("constant", neutral="constant")
    """After the warm-up: 'constant' keeps the peak lr to the end; 'cosine' anneals it along half a cosine to
    lr * final_lr_ratio at the last step (a regressor's last digits of precision come at small steps)."""

    final_lr_ratio: float = relevant(0.01, irrelevant_when={"lr_schedule": "constant"})
    """With lr_schedule = 'cosine': the last step's lr as a fraction of the peak lr."""

    grad_clip: float = 1.0
    """Clip the global gradient L2 norm to this value before each step; 0 = no clipping (the norm is still logged)."""

    ema_decay: float = 0.999
    """Decay of the exponential moving average of the weights; 0 = no EMA kept."""

    ema_start: int = 10000
    """Step from which the EMA averages; before it the EMA is a copy of the weights (paper: 0.999 from 10k)."""

    precision: Literal["auto", "fp32", "bf16"] = field(default="auto", metadata=RESUMABLE)
    """Forward/backward precision: 'auto' = bf16 autocast on CUDA and fp32 on CPU; 'bf16' = autocast anywhere."""

    compile: bool = relevant(False, speed=True, metadata=RESUMABLE)
    """torch.compile the networks the step calls (each module names them: the bridge's v and s, the VAE's encoder
    and MLPs, the object decoders), in place, before the first step; same weights and checkpoints. Worth it on a
    GPU, where a mid-size bridge step is host-bound: conf/gpu.toml's 0.098 -> 0.080 s on an H100
    (docs/PERFORMANCE.md); costs a compilation at the start of each run (seconds on the CPU, more on a GPU)."""

    device: str = field(default="auto", metadata=RESUMABLE)
    """Torch device: 'auto' (this rank's CUDA device if there is one, else CPU), 'cpu', 'cuda' or 'cuda:N'."""

    log_every: int = field(default=50, metadata=RESUMABLE)
    """Write one metrics.jsonl line (window means of loss and module metrics) every this many steps."""

    val_every: int = field(default=0, metadata=RESUMABLE)
    """Run the module's validation every this many steps (and at the end); 0 = never."""

    ckpt_every: int = field(default=1000, metadata=RESUMABLE)
    """Save run_dir/checkpoints/last.pt every this many steps (and at the end and on interruption)."""

    keep_checkpoints: int = field(default=0, metadata=RESUMABLE)
    """Also keep this many numbered copies (step_XXXXXXXX.pt) of the latest periodic checkpoints; 0 = last.pt only."""

    seed: int = 0
    """Seed of the run: the model's initial weights (the stages build it under ``seeded_init``), the global RNGs
    at a fresh start (plus the rank) and each step's batch generator."""

    progress: bool = field(default=True, metadata=RESUMABLE)
    """Show a tqdm progress bar (rank 0 only)."""

    def __post_init__(self) -> None:
        positive = {"steps": self.steps, "log_every": self.log_every, "ckpt_every": self.ckpt_every}
        for key, value in positive.items():
            if value < 1:
                raise ValueError(f"{key} must be >= 1, got {value}")
        for key in ("warmup_steps", "val_every", "keep_checkpoints", "ema_start"):
            if getattr(self, key) < 0:
                raise ValueError(f"{key} must be >= 0, got {getattr(self, key)}")
        if self.lr_schedule not in ("constant", "cosine"):
            raise ValueError(f"lr_schedule must be 'constant' or 'cosine', got {self.lr_schedule!r}")
        if not 0.0 <= self.final_lr_ratio <= 1.0:
            raise ValueError(f"final_lr_ratio must be in [0, 1], got {self.final_lr_ratio}")
        if self.seed < 0:
            raise ValueError(f"seed must be >= 0, got {self.seed}")
        if not self.lr > 0 or self.lr == float("inf"):  # nan fails the first test
            raise ValueError(f"lr must be a finite number > 0, got {self.lr}")

        check_device_name(self.device)
        if self.grad_clip < 0:
            raise ValueError(f"grad_clip must be >= 0 (0 = off), got {self.grad_clip}")
        if not 0.0 <= self.ema_decay < 1.0:
            raise ValueError(f"ema_decay must be in [0, 1), got {self.ema_decay}")
        if len(self.betas) != 2 or not all(0.0 <= b < 1.0 for b in self.betas):
            raise ValueError(f"betas must be two numbers in [0, 1), got {self.betas}")
        if self.precision not in ("auto", "fp32", "bf16"):
            raise ValueError(f"precision must be 'auto', 'fp32' or 'bf16', got {self.precision!r}")


def resumable_keys() -> tuple[str, ...]:
    """Names of the TrainerConfig fields a resume may change (those declared with ``RESUMABLE``)."""
    return tuple(f.name for f in fields(TrainerConfig) if f.metadata.get("resumable"))
