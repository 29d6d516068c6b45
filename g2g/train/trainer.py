"""The training loop: devices, precision, optimiser and warm-up, clipping, EMA, metrics, checkpoints, resume, DDP.

A :class:`~g2g.train.module.TrainModule` owns the math and the data; :class:`Trainer` owns everything
else, identically in one process and under ``torchrun`` (see docs/METHOD.md, "Trainer").
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import random
import shutil
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any, Iterator

import numpy as np
import torch
from torch.optim.lr_scheduler import LambdaLR

from g2g.atomic import atomic_path, atomic_write_text
from g2g.config import to_dict
from g2g.runtime import DistInfo, dist_info, resolve_device
from g2g.train import distributed
from g2g.train.config import TrainerConfig
from g2g.train.ema import EMA
from g2g.train.module import TrainModule

CHECKPOINT_FORMAT = "g2g-train-checkpoint"
CHECKPOINT_VERSION = 1


class CheckpointError(ValueError):
    """A checkpoint file that cannot be read (empty, truncated, foreign); one line naming it."""


class TrainingInterrupted(Exception):
    """Training stopped by SIGINT/SIGTERM; ``checkpoint`` holds the state at ``step`` (None if none was saved)."""

    def __init__(self, step: int, checkpoint: Path | None, reason: str) -> None:
        self.step = step
        self.checkpoint = checkpoint
        self.reason = reason
        where = f"checkpoint {checkpoint}" if checkpoint is not None else "no checkpoint saved"
        super().__init__(f"training interrupted by {reason} at step {step}; {where}; run the same command to resume")

    def __reduce__(self) -> tuple[Any, tuple[int, Path | None, str]]:
        """Picklable with its own arguments: a sweep worker's interrupted stage sends it to the runner, and an
        exception that cannot be rebuilt there breaks the whole process pool (BrokenProcessPool)."""
        return type(self), (self.step, self.checkpoint, self.reason)


class LearningRateFactor:
    """LambdaLR factor: min(1, (s + 1) / warmup_steps) for 0-based step s (1 without warm-up), then either 1
    (constant) or a half cosine from 1 at the end of the warm-up to ``final_ratio`` at the last step."""

    def __init__(self, warmup_steps: int, steps: int = 0, schedule: str = "constant", final_ratio: float = 0.01) -> None:
        self.warmup_steps = int(warmup_steps)
        self.steps, self.schedule, self.final_ratio = int(steps), schedule, float(final_ratio)

    def __call__(self, step: int) -> float:
        if self.warmup_steps > 0 and step + 1 < self.warmup_steps:
            return (step + 1) / self.warmup_steps
        if self.schedule != "cosine":
            return 1.0
        start, last = max(self.warmup_steps - 1, 0), self.steps - 1
        frac = min(1.0, (step - start) / (last - start)) if last > start else 1.0
        return self.final_ratio + (1.0 - self.final_ratio) * 0.5 * (1.0 + math.cos(math.pi * frac))


def mix_seed(*values: int) -> int:
    """A well-mixed non-negative 63-bit seed from several non-negative integers."""
    state = np.random.SeedSequence([int(v) for v in values]).generate_state(2, dtype=np.uint32)
    return (int(state[0]) << 31 | int(state[1]) >> 1) & ((1 << 63) - 1)


def batch_generator(seed: int, step: int, rank: int) -> torch.Generator:
    """The CPU generator handed to ``train_batch``: a function of (seed, step, rank) only."""
    gen = torch.Generator()
    gen.manual_seed(mix_seed(0, seed, step, rank))
    return gen


def seed_everything(seed: int) -> None:
    """Seed Python's, NumPy's and torch's (CPU and CUDA) global generators."""
    random.seed(seed)
    np.random.seed(seed % (1 << 32))
    torch.manual_seed(seed)


@contextlib.contextmanager
def seeded_init(seed: int) -> Iterator[None]:
    """Build a model inside this block and its initial weights are a function of ``seed`` alone, not of what the
    process ran before (a sweep worker runs many stages in turn); the global generators are restored after."""
    with torch.random.fork_rng(devices=[]):  # models are built on the CPU: only its generator is involved
        torch.default_generator.manual_seed(mix_seed(2, seed))
        yield


def rng_state(device: torch.device) -> dict[str, Any]:
    """This process's global RNG states, in a form ``torch.load(weights_only=True)`` reads back."""
    kind, keys, pos, has_gauss, cached = np.random.get_state()
    return {
        "python": random.getstate(),
        "numpy": {"kind": kind, "keys": torch.from_numpy(keys.astype(np.int64)), "pos": int(pos),
                  "has_gauss": int(has_gauss), "cached_gaussian": float(cached)},
        "torch": torch.get_rng_state(),
        "cuda": torch.cuda.get_rng_state(device) if device.type == "cuda" else None,
    }


def set_rng_state(state: dict[str, Any], device: torch.device) -> None:
    random.setstate(state["python"])
    n = state["numpy"]
    np.random.set_state((n["kind"], n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["cached_gaussian"]))
    torch.set_rng_state(state["torch"])
    if device.type == "cuda" and state.get("cuda") is not None:
        torch.cuda.set_rng_state(state["cuda"], device)


def checkpoint_path(run_dir: str | os.PathLike) -> Path:
    """Where a run keeps its latest checkpoint."""
    return Path(run_dir) / "checkpoints" / "last.pt"


def load_checkpoint(path: str | os.PathLike) -> dict[str, Any]:
    """Read a Trainer checkpoint onto the CPU; a missing or foreign file gives one clear error."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path}")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # noqa: BLE001 - any unpickling failure means the same thing here
        first = (str(err).splitlines() or [type(err).__name__])[0][:200]  # an empty file's error has no text
        raise CheckpointError(f"cannot read checkpoint {path}: {first} (delete it to train from the start)") from None
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path} is not a g2g training checkpoint")
    return state


def load_weights(run_dir: str | os.PathLike, ema: bool = True) -> dict[str, torch.Tensor]:
    """The model state_dict of a run's last checkpoint, with EMA weights when ``ema`` and the run kept an EMA."""
    return checkpoint_weights(load_checkpoint(checkpoint_path(run_dir)), ema)


def checkpoint_weights(state: dict[str, Any], ema: bool = True) -> dict[str, torch.Tensor]:
    """The model state_dict held by a loaded checkpoint, with its EMA weights when ``ema`` and it kept an EMA."""
    weights = dict(state["model"])
    if ema and state.get("ema") is not None:
        weights.update(state["ema"]["shadow"])
    return weights


class _StopRequest:
    """SIGINT/SIGTERM set a flag the loop reads after each step; a second SIGINT abandons the step at once."""

    def __init__(self) -> None:
        self.reason: str | None = None
        self._previous: dict[int, Any] = {}

    def _handle(self, signum: int, frame: Any) -> None:
        if signum == signal.SIGINT and self.reason is not None:
            raise KeyboardInterrupt
        if self.reason is None:
            self.reason = signal.Signals(signum).name

    @contextlib.contextmanager
    def installed(self) -> Iterator["_StopRequest"]:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                if signal.getsignal(sig) is signal.SIG_IGN:  # a background job's (`g2g sweep ... &`) ignored Ctrl-C:
                    continue  # its stages ignore it too, else a terminal's Ctrl-C failed them while the sweep went on
                self._previous[sig] = signal.signal(sig, self._handle)
        try:
            yield self
        finally:
            for sig, handler in self._previous.items():
                signal.signal(sig, handler)
            self._previous.clear()


class _Window:
    """Running sums of loss, gradient norm and module metrics between two log lines (kept on the device)."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.count = 0
        self.sums: dict[str, torch.Tensor | float] = {}
        self.started = time.perf_counter()

    def add(self, values: dict[str, Any]) -> None:
        self.count += 1
        for key, value in values.items():
            value = value.detach().float() if isinstance(value, torch.Tensor) else float(value)
            self.sums[key] = self.sums[key] + value if key in self.sums else value

    def state(self) -> dict[str, Any]:
        """The sums so far, for a checkpoint: a resume then logs the same window means as an uninterrupted run."""
        return {"count": self.count, "sums": {k: v.detach().cpu() if isinstance(v, torch.Tensor) else float(v)
                                              for k, v in self.sums.items()}}

    def load(self, state: dict[str, Any], device: torch.device) -> None:
        self.reset()
        self.count = int(state.get("count", 0))
        self.sums = {k: v.to(device) if isinstance(v, torch.Tensor) else float(v) for k, v in state.get("sums", {}).items()}

    def means(self, device: torch.device) -> dict[str, float]:
        """Window means, averaged over ranks too (one all-reduce)."""
        keys = sorted(self.sums)
        stacked = torch.stack([torch.as_tensor(self.sums[k], dtype=torch.float32, device=device).reshape(()) for k in keys])
        stacked = distributed.mean_over_ranks(stacked) / max(1, self.count)
        return dict(zip(keys, stacked.tolist()))


class Trainer:
    """Fits a :class:`TrainModule` under ``run_dir``: metrics.jsonl, checkpoints/last.pt, resume."""

    def __init__(self, cfg: TrainerConfig, run_dir: str | os.PathLike) -> None:
        self.cfg = cfg
        self.run_dir = Path(run_dir)
        self.device = torch.device("cpu")
        self.dist = DistInfo()
        self.precision = "fp32"
        self.step = 0
        self.module: TrainModule | None = None
        self.optimizer: torch.optim.Optimizer | None = None
        self.scheduler: LambdaLR | None = None
        self.ema: EMA | None = None
        self._updating = False
        self._step_start_rng: dict[str, Any] | None = None
        self._window = _Window()

    # ------------------------------------------------------------------ paths

    @property
    def checkpoint_dir(self) -> Path:
        return self.run_dir / "checkpoints"

    @property
    def last_checkpoint(self) -> Path:
        return checkpoint_path(self.run_dir)

    @property
    def metrics_path(self) -> Path:
        return self.run_dir / "metrics.jsonl"

    # ------------------------------------------------------------------ fit

    def fit(self, module: TrainModule, resume: bool = True) -> dict[str, Any]:
        """Train ``module`` up to ``cfg.steps``, continuing from ``run_dir``'s checkpoint when ``resume``.

        Returns a summary (final step, steps run, seconds, steps/s, last metrics, checkpoint path).
        Raises :class:`TrainingInterrupted` after saving a checkpoint when SIGINT/SIGTERM arrives.
        """
        cfg = self.cfg
        self.device = self._resolve_device()
        self.dist = distributed.setup(self.device)
        self.precision = "bf16" if cfg.precision == "bf16" or (cfg.precision == "auto" and self.device.type == "cuda") else "fp32"
        self.module = module.to(self.device)
        module.train()
        if cfg.compile and not module.compile_networks():
            raise ValueError(f"compile = true: {type(module).__name__} names no networks to compile")
        runner = distributed.wrap(module, self.device)  # DDP broadcasts rank 0's weights here
        self.optimizer = module.configure_optimizers(cfg)
        self.scheduler = LambdaLR(self.optimizer, LearningRateFactor(cfg.warmup_steps, cfg.steps, cfg.lr_schedule,
                                                                     cfg.final_lr_ratio))
        self.ema = EMA(module, cfg.ema_decay, cfg.ema_start) if cfg.ema_decay > 0 else None

        start = 0
        self._window = window = _Window()
        if resume and self.last_checkpoint.is_file():
            start = self._restore(load_checkpoint(self.last_checkpoint))
        else:
            seed_everything(mix_seed(1, cfg.seed, self.dist.rank))
        self.step = start
        if self.dist.is_main:
            self._trim_metrics(start)
        distributed.barrier()
        module.on_fit_start(self)

        began = time.perf_counter()
        last_record: dict[str, Any] = {}
        last_val: dict[str, float] = {}
        bar = self._progress_bar(start)
        stop = _StopRequest()
        window.started = time.perf_counter()
        params = [p for group in self.optimizer.param_groups for p in group["params"]]
        try:
            with stop.installed(), self._metrics_file() as metrics_file:
                for s in range(start, cfg.steps):
                    self._step_start_rng = rng_state(self.device)
                    generator = batch_generator(cfg.seed, s, self.dist.rank)
                    batch = module.transfer_batch(module.train_batch(s, self.dist.rank, self.dist.world_size, generator), self.device)
                    with self._autocast():
                        loss, metrics = runner(batch, s)
                    self.optimizer.zero_grad(set_to_none=True)
                    loss.backward()
                    grad_norm = torch.nn.utils.clip_grad_norm_(params, cfg.grad_clip if cfg.grad_clip > 0 else math.inf)
                    lr = float(self.optimizer.param_groups[0]["lr"])
                    self._updating = True
                    self.optimizer.step()
                    self.scheduler.step()
                    self.step = s + 1
                    if self.ema is not None:
                        self.ema.update(module, self.step)
                    self._updating = False
                    window.add({"loss": loss, "grad_norm": grad_norm, **metrics})
                    bar.update(1)

                    record: dict[str, Any] = {}
                    if self.step % cfg.log_every == 0 or self.step == cfg.steps:
                        elapsed = time.perf_counter() - window.started
                        means = window.means(self.device)
                        record.update(loss=means.pop("loss"), lr=lr, grad_norm=means.pop("grad_norm"),
                                      steps_per_s=window.count / max(elapsed, 1e-9), **means)
                        bar.set_postfix(loss=f"{record['loss']:.4g}", refresh=False)
                        window.reset()
                    if cfg.val_every and (self.step % cfg.val_every == 0 or self.step == cfg.steps):
                        last_val = self.validate() if self.dist.is_main else {}
                        record.update(last_val)
                    if record and self.dist.is_main:
                        record = {"step": self.step, **record, "time": time.perf_counter() - began}
                        metrics_file.write(json.dumps(record) + "\n")
                        metrics_file.flush()
                        last_record = record

                    stopping = distributed.any_rank(stop.reason is not None, self.device)
                    if stopping or self.step % cfg.ckpt_every == 0 or self.step == cfg.steps:
                        self.save_checkpoint(numbered=self.step % cfg.ckpt_every == 0)
                    if stopping:
                        raise TrainingInterrupted(self.step, self.last_checkpoint, stop.reason or "a signal on another rank")
        except KeyboardInterrupt:
            raise self._abandon() from None
        finally:
            bar.close()
        seconds = time.perf_counter() - began
        return {
            "step": self.step,
            "start_step": start,
            "steps_run": self.step - start,
            "seconds": seconds,
            "steps_per_s": (self.step - start) / seconds if seconds > 0 else 0.0,
            "metrics": last_record,
            "val": last_val,
            "checkpoint": str(self.last_checkpoint),
            "world_size": self.dist.world_size,
            "device": str(self.device),
            "precision": self.precision,
        }

    def _abandon(self) -> TrainingInterrupted:
        """A KeyboardInterrupt inside a step: keep the last completed step's state where that is safe."""
        if not distributed.active() and not self._updating and self.dist.is_main:
            self.save_checkpoint(numbered=False, rng=self._step_start_rng)
            return TrainingInterrupted(self.step, self.last_checkpoint, "SIGINT")
        saved = self.last_checkpoint if self.last_checkpoint.is_file() else None
        return TrainingInterrupted(self.step, saved, "SIGINT")

    # ------------------------------------------------------------------ validation

    @torch.no_grad()
    def validate(self) -> dict[str, float]:
        """Mean validation metrics as 'val/KEY', and 'val_ema/KEY' with the EMA weights once averaging began."""
        assert self.module is not None
        out = {f"val/{k}": v for k, v in self._val_pass().items()}
        if self.ema is not None and self.step >= self.ema.start:
            with self.ema.swapped(self.module):
                out.update({f"val_ema/{k}": v for k, v in self._val_pass().items()})
        return out

    def _val_pass(self) -> dict[str, float]:
        module = self.module
        assert module is not None
        module.eval()
        sums: dict[str, float] = {}
        count = 0
        try:
            for batch in module.val_batches():
                with self._autocast():
                    metrics = module.validation_step(module.transfer_batch(batch, self.device), self.step)
                for key, value in metrics.items():
                    sums[key] = sums.get(key, 0.0) + float(value)
                count += 1
        finally:
            module.train()
        return {k: v / count for k, v in sums.items()} if count else {}

    # ------------------------------------------------------------------ checkpoints

    def save_checkpoint(self, numbered: bool = False, rng: dict[str, Any] | None = None) -> Path:
        """Write checkpoints/last.pt atomically on rank 0 (every rank must call this; RNGs are gathered)."""
        assert self.module is not None and self.optimizer is not None and self.scheduler is not None
        rngs = distributed.all_gather_object(rng if rng is not None else rng_state(self.device))
        windows = distributed.all_gather_object(self._window.state())
        if self.dist.is_main:
            state = {
                "format": CHECKPOINT_FORMAT,
                "version": CHECKPOINT_VERSION,
                "step": self.step,
                "world_size": self.dist.world_size,
                "config": to_dict(self.cfg),
                "model": self.module.state_dict(),
                "optimizer": self.optimizer.state_dict(),
                "scheduler": self.scheduler.state_dict(),
                "ema": self.ema.state_dict() if self.ema is not None else None,
                "rng": rngs,
                "log_window": windows,  # the metrics summed since the last metrics.jsonl line, per rank
            }
            with atomic_path(self.last_checkpoint) as tmp:
                torch.save(state, tmp)
            if numbered and self.cfg.keep_checkpoints > 0:
                with atomic_path(self.checkpoint_dir / f"step_{self.step:08d}.pt") as tmp:
                    shutil.copyfile(self.last_checkpoint, tmp)
                copies = sorted(self.checkpoint_dir.glob("step_*.pt"))
                for old in copies[: -self.cfg.keep_checkpoints]:
                    old.unlink(missing_ok=True)
        distributed.barrier()
        return self.last_checkpoint

    def _restore(self, state: dict[str, Any]) -> int:
        """Load a checkpoint into the module, optimiser, schedule, EMA and RNGs; the step it was saved at."""
        assert self.module is not None and self.optimizer is not None and self.scheduler is not None
        if state.get("inference_only"):
            raise ValueError(f"{self.last_checkpoint}: an inference-only checkpoint (EMA weights, no optimiser state; "
                             "bench/device_pack.py) cannot resume training")
        self.module.load_state_dict(state["model"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.scheduler.load_state_dict(state["scheduler"])
        if self.ema is not None:
            if state.get("ema") is not None:
                self.ema.load_state_dict(state["ema"])
            else:
                self.ema = EMA(self.module, self.cfg.ema_decay, self.cfg.ema_start)
        step = int(state["step"])
        rngs = state.get("rng") or []
        windows = state.get("log_window") or []
        if len(windows) == self.dist.world_size:
            self._window.load(windows[self.dist.rank], self.device)
        if len(rngs) == self.dist.world_size:
            set_rng_state(rngs[self.dist.rank], self.device)
        else:  # another world size: reproducible, but not the uninterrupted run's random stream
            seed_everything(mix_seed(2, self.cfg.seed, self.dist.rank, step))
        return step

    # ------------------------------------------------------------------ helpers

    def _resolve_device(self) -> torch.device:
        device = resolve_device(self.cfg.device)
        if device.type == "cuda":
            if device.index is None:
                device = torch.device("cuda", dist_info().local_rank % torch.cuda.device_count())
            torch.cuda.set_device(device)
        return device

    def _autocast(self) -> contextlib.AbstractContextManager:
        if self.precision == "bf16":
            return torch.autocast(device_type=self.device.type, dtype=torch.bfloat16)
        return contextlib.nullcontext()

    def _trim_metrics(self, step: int) -> None:
        """Keep only metrics lines up to ``step`` (all of them gone on a fresh start), so none is duplicated."""
        path = self.metrics_path
        if not path.exists():
            return
        kept = []
        if step > 0:
            for line in path.read_text().splitlines():
                try:
                    if json.loads(line)["step"] <= step:
                        kept.append(line)
                except (ValueError, KeyError, TypeError):
                    continue  # a line cut short by a kill
        atomic_write_text(path, "".join(line + "\n" for line in kept))

    @contextlib.contextmanager
    def _metrics_file(self) -> Iterator[Any]:
        if not self.dist.is_main:
            yield _NullFile()
            return
        self.run_dir.mkdir(parents=True, exist_ok=True)
        with self.metrics_path.open("a") as fh:
            yield fh

    def _progress_bar(self, start: int) -> Any:
        from tqdm import tqdm

        return tqdm(total=self.cfg.steps, initial=start, disable=not (self.cfg.progress and self.dist.is_main),
                    desc=self.run_dir.name, dynamic_ncols=True, file=sys.stderr)


class _NullFile:
    def write(self, text: str) -> None:
        pass

    def flush(self) -> None:
        pass
