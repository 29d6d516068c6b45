"""A tiny regression TrainModule for the trainer tests, runnable as a script (subprocess and torchrun tests)."""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import sys
from pathlib import Path

import torch
from torch import nn

from g2g.train import distributed
from g2g.train.config import TrainerConfig
from g2g.train.module import TrainModule
from g2g.train.trainer import Trainer, TrainingInterrupted

DIM = 4


class ToyRegression(TrainModule):
    """y = x . w_true + noise, fitted by a small MLP with dropout (dropout exercises the global RNG on resume).

    shard="generator": each rank draws its own batch from the trainer's (seed, step, rank) generator.
    shard="global": a global batch that depends on the step only; rank r takes the r-th equal slice, so a
    DDP run and a single-process run see the same global batch.
    """

    def __init__(self, batch: int = 8, hidden: int = 16, dropout: float = 0.1, shard: str = "generator") -> None:
        super().__init__()
        self.net = nn.Sequential(nn.Linear(DIM, hidden), nn.Tanh(), nn.Dropout(dropout), nn.Linear(hidden, 1))
        self.register_buffer("w_true", torch.linspace(-1.0, 1.0, DIM))
        self.batch = batch
        self.shard = shard
        self.die_at: int | None = None
        self.signal_at: dict[int, list[int]] = {}  # step -> signals this process sends itself in that step

    def _data(self, n: int, gen: torch.Generator) -> dict[str, torch.Tensor]:
        x = torch.randn(n, DIM, generator=gen)
        y = x @ self.w_true.cpu() + 0.1 * torch.randn(n, generator=gen)
        return {"x": x, "y": y}

    def train_batch(self, step, rank, world_size, generator):
        if self.shard == "generator":
            return self._data(self.batch, generator)
        per = self.batch // world_size
        data = self._data(self.batch, torch.Generator().manual_seed(7919 * step + 17))
        return {k: v[rank * per:(rank + 1) * per] for k, v in data.items()}

    def training_step(self, batch, step):
        if self.die_at == step:
            os.kill(os.getpid(), signal.SIGKILL)
        for sig in self.signal_at.get(step, []):
            os.kill(os.getpid(), sig)
        pred = self.net(batch["x"]).squeeze(-1)
        loss = ((pred - batch["y"]) ** 2).mean()
        return loss, {"abs_err": (pred - batch["y"]).abs().mean().detach()}

    def validation_step(self, batch, step):
        pred = self.net(batch["x"]).squeeze(-1)
        return {"mse": float(((pred - batch["y"]) ** 2).mean())}

    def val_batches(self):
        return [self._data(16, torch.Generator().manual_seed(123))]


def ddp_worker(rank: int, world: int, port: int, out: str) -> None:
    """One rank of the 2-process gloo test (torch.multiprocessing.spawn target)."""
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), RANK=str(rank),
                      WORLD_SIZE=str(world), LOCAL_RANK=str(rank))
    torch.set_num_threads(1)
    out_dir = Path(out)
    cfg = ddp_config()
    torch.manual_seed(1000 + rank)  # each rank starts different: DDP must broadcast rank 0's weights
    module = ToyRegression(dropout=0.0, shard="global")
    trainer = Trainer(cfg, out_dir / "a")
    trainer.fit(module)
    torch.save({"model": module.state_dict(), "ema": trainer.ema.shadow}, out_dir / f"a_rank{rank}.pt")

    # Resume a DDP run from its step-6 checkpoint; rank 1 alone gets SIGTERM during step index 8.
    if rank == 0:
        (out_dir / "b" / "checkpoints").mkdir(parents=True)
        shutil.copyfile(out_dir / "a" / "checkpoints" / "step_00000006.pt", out_dir / "b" / "checkpoints" / "last.pt")
    torch.distributed.barrier()
    torch.manual_seed(2000 + rank)
    module = ToyRegression(dropout=0.0, shard="global")
    if rank == 1:
        module.signal_at = {8: [signal.SIGTERM]}
    stopped = None
    try:
        Trainer(cfg, out_dir / "b").fit(module)
    except TrainingInterrupted as err:
        stopped = err.step
    module = ToyRegression(dropout=0.0, shard="global")
    trainer = Trainer(cfg, out_dir / "b")
    summary = trainer.fit(module)
    torch.save({"model": module.state_dict(), "ema": trainer.ema.shadow, "stopped": stopped,
                "start_step": summary["start_step"]}, out_dir / f"b_rank{rank}.pt")
    torch.distributed.destroy_process_group()


def ddp_config() -> TrainerConfig:
    return TrainerConfig(steps=12, lr=1e-2, warmup_steps=3, ema_decay=0.9, ema_start=0, ckpt_every=6,
                         keep_checkpoints=2, log_every=3, device="cpu", progress=False, seed=5)


def script_config(steps: int) -> TrainerConfig:
    """The script's run: checkpoints every 5 steps, a metrics line every 2."""
    return TrainerConfig(steps=steps, lr=1e-2, warmup_steps=4, ema_decay=0.8, ema_start=3, ckpt_every=5,
                         log_every=2, device="cpu", progress=False, seed=3)


def script_module() -> ToyRegression:
    torch.manual_seed(0)
    return ToyRegression()


def main() -> int:
    """Train the toy in RUN_DIR (resuming); --die-at N SIGKILLs this process inside step N."""
    parser = argparse.ArgumentParser()
    parser.add_argument("run_dir")
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--die-at", type=int)
    args = parser.parse_args()
    torch.set_num_threads(1)
    module = script_module()
    module.die_at = args.die_at
    cfg = script_config(args.steps)
    try:
        summary = Trainer(cfg, args.run_dir).fit(module)
    except TrainingInterrupted as err:
        print(err, file=sys.stderr)
        return 130
    finally:
        distributed.shutdown()
    if summary["world_size"] == 1 or int(os.environ.get("RANK", "0")) == 0:
        print(json.dumps({"start_step": summary["start_step"], "step": summary["step"],
                          "world_size": summary["world_size"]}))
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    sys.exit(main())
