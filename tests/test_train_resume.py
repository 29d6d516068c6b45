"""Exact resume: a SIGKILLed subprocess run and in-process SIGINT/SIGTERM stops end bitwise equal to uninterrupted runs."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from g2g.train.config import TrainerConfig
from g2g.train.trainer import Trainer, TrainingInterrupted, load_checkpoint

sys.path.insert(0, str(Path(__file__).parent))
import _train_toy  # noqa: E402
from _train_toy import ToyRegression  # noqa: E402

ROOT = Path(__file__).parents[1]
TOY = Path(__file__).parent / "_train_toy.py"


def assert_same_state(a_dir: Path, b_dir: Path) -> None:
    """Model, EMA and optimiser state of two runs' last checkpoints are bitwise equal."""
    a, b = load_checkpoint(a_dir / "checkpoints" / "last.pt"), load_checkpoint(b_dir / "checkpoints" / "last.pt")
    assert a["step"] == b["step"]
    for key in a["model"]:
        assert torch.equal(a["model"][key], b["model"][key]), key
    for key in a["ema"]["shadow"]:
        assert torch.equal(a["ema"]["shadow"][key], b["ema"]["shadow"][key]), key
    for pid, pstate in a["optimizer"]["state"].items():
        for name, value in pstate.items():
            assert torch.equal(torch.as_tensor(value), torch.as_tensor(b["optimizer"]["state"][pid][name])), (pid, name)
    assert a["scheduler"]["last_epoch"] == b["scheduler"]["last_epoch"]


def metric_lines(run: Path) -> list[dict]:
    return [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]


def _toy(run: Path, *extra: str) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen([sys.executable, str(TOY), str(run), "--steps", "20", *extra], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_sigkill_midway_then_resume_is_bitwise_exact(tmp_path: Path) -> None:
    ref, run = tmp_path / "ref", tmp_path / "run"
    killed = _toy(run, "--die-at", "12")  # checkpoints every 5 steps: dies 2 steps after step 10's
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as in the script
    try:  # the uninterrupted reference, in this process meanwhile
        Trainer(_train_toy.script_config(20), ref).fit(_train_toy.script_module())
    finally:
        torch.set_num_threads(threads)
    killed.communicate(timeout=600)
    assert killed.returncode == -signal.SIGKILL
    assert load_checkpoint(run / "checkpoints" / "last.pt")["step"] == 10
    assert max(r["step"] for r in metric_lines(run)) == 12  # lines past the checkpoint exist before resume

    resumed = _toy(run)
    out, err = resumed.communicate(timeout=600)
    assert resumed.returncode == 0, err
    assert json.loads(out.strip().splitlines()[-1]) == {"start_step": 10, "step": 20, "world_size": 1}
    assert_same_state(ref, run)
    lines, ref_lines = metric_lines(run), metric_lines(ref)
    steps = [r["step"] for r in lines]
    assert steps == sorted(set(steps)) == [r["step"] for r in ref_lines]  # no duplicates after resume
    assert [(r["loss"], r["grad_norm"], r["lr"]) for r in lines] == [(r["loss"], r["grad_norm"], r["lr"]) for r in ref_lines]


CFG = dict(steps=14, lr=1e-2, warmup_steps=3, ema_decay=0.8, ema_start=4, ckpt_every=5, log_every=1,
           device="cpu", progress=False, seed=11)


def _module(signals: dict[int, list[int]] | None = None) -> ToyRegression:
    torch.manual_seed(0)
    module = ToyRegression()  # dropout 0.1: resume must restore the global torch RNG
    module.signal_at = signals or {}
    return module


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    run = tmp_path_factory.mktemp("reference")
    Trainer(TrainerConfig(**CFG), run).fit(_module())
    return run


@pytest.mark.parametrize(
    "signals, stopped_at",
    [
        ({6: [signal.SIGINT]}, 7),  # Ctrl-C: the step finishes, then a checkpoint
        ({8: [signal.SIGTERM]}, 9),  # SIGTERM (torchrun, schedulers): the same
        ({6: [signal.SIGINT, signal.SIGINT]}, 6),  # Ctrl-C twice: step 6 abandoned, state of step 6 kept
    ],
    ids=["sigint", "sigterm", "double-sigint"],
)
def test_in_process_interrupt_and_resume(tmp_path: Path, reference: Path, signals, stopped_at: int,
                                      terminal_sigint) -> None:
    handlers = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    with pytest.raises(TrainingInterrupted) as info:
        Trainer(TrainerConfig(**CFG), tmp_path).fit(_module(signals))
    assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == handlers  # restored
    assert info.value.step == stopped_at
    assert info.value.checkpoint == tmp_path / "checkpoints" / "last.pt"
    assert load_checkpoint(info.value.checkpoint)["step"] == stopped_at
    assert "resume" in str(info.value)

    summary = Trainer(TrainerConfig(**CFG), tmp_path).fit(_module())
    assert summary["start_step"] == stopped_at and summary["step"] == CFG["steps"]
    assert_same_state(reference, tmp_path)
    assert [r["step"] for r in metric_lines(tmp_path)] == list(range(1, CFG["steps"] + 1))
    assert [r["loss"] for r in metric_lines(tmp_path)] == [r["loss"] for r in metric_lines(reference)]


def test_an_ignored_sigint_stays_ignored(tmp_path: Path, reference: Path) -> None:
    """A background job (`g2g sweep ... &`) ignores Ctrl-C; its training must too, not fail while the sweep goes on."""
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        summary = Trainer(TrainerConfig(**CFG), tmp_path).fit(_module({6: [signal.SIGINT]}))
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, previous)
    assert summary["step"] == CFG["steps"]
    assert_same_state(reference, tmp_path)


def test_finished_run_resumes_to_nothing_and_extends(tmp_path: Path, reference: Path) -> None:
    cfg = dict(CFG, steps=9)
    Trainer(TrainerConfig(**cfg), tmp_path).fit(_module())
    again = Trainer(TrainerConfig(**cfg), tmp_path).fit(_module())
    assert again["steps_run"] == 0 and again["step"] == 9
    more = Trainer(TrainerConfig(**CFG), tmp_path).fit(_module())  # more steps: continues from 9
    assert more["start_step"] == 9
    assert_same_state(reference, tmp_path)
    fresh = Trainer(TrainerConfig(**cfg), tmp_path).fit(_module(), resume=False)
    assert fresh["start_step"] == 0 and [r["step"] for r in metric_lines(tmp_path)] == list(range(1, 10))
