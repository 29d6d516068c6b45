"""Two-process gloo DDP on the CPU (loopback): ranks stay identical, match one process at equal global batch, resume."""

from __future__ import annotations

import socket
import sys
from pathlib import Path

import torch
import torch.multiprocessing as mp

from g2g.train.trainer import Trainer, load_checkpoint

sys.path.insert(0, str(Path(__file__).parent))
import _train_toy  # noqa: E402


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_two_process_gloo_ddp(tmp_path: Path) -> None:
    mp.spawn(_train_toy.ddp_worker, args=(2, _free_port(), str(tmp_path)), nprocs=2, join=True)
    a0, a1 = (torch.load(tmp_path / f"a_rank{r}.pt") for r in (0, 1))

    # ranks began from different random weights; DDP broadcast rank 0's and synced every gradient
    for key in a0["model"]:
        assert torch.equal(a0["model"][key], a1["model"][key]), key
    for key in a0["ema"]:
        assert torch.equal(a0["ema"][key], a1["ema"][key]), key
    ckpt = load_checkpoint(tmp_path / "a" / "checkpoints" / "last.pt")
    assert ckpt["world_size"] == 2 and len(ckpt["rng"]) == 2 and ckpt["step"] == 12
    lines = (tmp_path / "a" / "metrics.jsonl").read_text().splitlines()
    assert len(lines) == 4  # written by rank 0 alone: steps 3, 6, 9, 12

    # one process, the same global batch of 8 (the ranks took halves), rank 0's initial weights
    torch.manual_seed(1000)
    single = _train_toy.ToyRegression(dropout=0.0, shard="global")
    trainer = Trainer(_train_toy.ddp_config(), tmp_path / "single")
    trainer.fit(single)
    for key, value in single.state_dict().items():
        assert torch.allclose(value, a0["model"][key], atol=1e-5, rtol=1e-5), key
    for key, value in trainer.ema.shadow.items():
        assert torch.allclose(value, a0["ema"][key], atol=1e-5, rtol=1e-5), key

    # the DDP run resumed from its step-6 checkpoint, stopped by SIGTERM on rank 1 only, resumed again
    b0, b1 = (torch.load(tmp_path / f"b_rank{r}.pt") for r in (0, 1))
    assert b0["stopped"] == b1["stopped"] == 9  # both ranks stopped after the same step
    assert b0["start_step"] == b1["start_step"] == 9
    for key in a0["model"]:
        assert torch.equal(b0["model"][key], a0["model"][key]), key
        assert torch.equal(b1["model"][key], a0["model"][key]), key
    for key in a0["ema"]:
        assert torch.equal(b0["ema"][key], a0["ema"][key]), key
    steps = [int(line.split(",")[0].split(":")[1]) for line in (tmp_path / "b" / "metrics.jsonl").read_text().splitlines()]
    assert steps == sorted(set(steps))
