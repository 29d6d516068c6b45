"""Trainer pieces against hand computations: config, warm-up, clipping, EMA, metrics, checkpoints, batches."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from torch import nn

from g2g.config import ConfigError, field_docs, from_dict
from g2g.train.config import TrainerConfig
from g2g.train.ema import EMA
from g2g.train.module import TrainModule, move_to
from g2g.train.trainer import LearningRateFactor, Trainer, batch_generator, load_checkpoint, load_weights

sys.path.insert(0, str(Path(__file__).parent))
from _train_toy import ToyRegression  # noqa: E402

GRAD = torch.tensor([6.0, 8.0])  # norm 10


class ConstantGrad(TrainModule):
    """loss = w . GRAD, so every step's gradient is GRAD; plain SGD makes the weights a hand computation."""

    def __init__(self, sgd_lr: float = 0.5) -> None:
        super().__init__()
        self.w = nn.Parameter(torch.tensor([1.0, -2.0]))
        self.register_buffer("counter", torch.zeros(()))
        self.sgd_lr = sgd_lr

    def configure_optimizers(self, cfg):
        return torch.optim.SGD(self.parameters(), lr=self.sgd_lr)

    def train_batch(self, step, rank, world_size, generator):
        return {"g": GRAD.clone()}

    def training_step(self, batch, step):
        self.counter += 1
        return (self.w * batch["g"]).sum(), {"w0": float(self.w[0].detach())}


def _cfg(**kw) -> TrainerConfig:
    base = dict(steps=6, device="cpu", progress=False, log_every=1, ckpt_every=100, ema_decay=0.0)
    base.update(kw)
    return TrainerConfig(**base)


def test_config_fields_documented_and_checked() -> None:
    docs = field_docs(TrainerConfig)
    assert all(docs.get(f.name) for f in dataclasses.fields(TrainerConfig))
    cfg = from_dict(TrainerConfig, {"betas": [0.8, 0.9], "precision": "bf16", "steps": 5})
    assert cfg.betas == (0.8, 0.9) and cfg.precision == "bf16"
    assert TrainerConfig().lr == 3e-4 and TrainerConfig().grad_clip == 1.0
    assert (TrainerConfig().ema_decay, TrainerConfig().ema_start) == (0.999, 10000)
    with pytest.raises(ConfigError, match="precision"):
        from_dict(TrainerConfig, {"precision": "fp16"})
    with pytest.raises(ConfigError, match="steps"):
        from_dict(TrainerConfig, {"steps": 0})


def test_config_import_is_light() -> None:
    code = "import sys, g2g.train; from g2g.train import TrainerConfig; assert 'torch' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True, cwd=Path(__file__).parents[1])


def test_warmup_schedule_is_linear(tmp_path: Path) -> None:
    cfg = _cfg(steps=7, warmup_steps=4, grad_clip=0.0)
    Trainer(cfg, tmp_path).fit(ConstantGrad(sgd_lr=0.3))
    lrs = [json.loads(line)["lr"] for line in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert lrs == pytest.approx([0.3 * min(1.0, (s + 1) / 4) for s in range(7)])
    assert [LearningRateFactor(0)(s) for s in range(3)] == [1.0, 1.0, 1.0]


def test_cosine_schedule_anneals_to_the_final_ratio(tmp_path: Path) -> None:
    import math

    cfg = _cfg(steps=9, warmup_steps=3, grad_clip=0.0, lr_schedule="cosine", final_lr_ratio=0.1)
    Trainer(cfg, tmp_path).fit(ConstantGrad(sgd_lr=0.3))
    lrs = [json.loads(line)["lr"] for line in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    # warm-up 0.1, 0.2, 0.3 (steps 0-2), then half a cosine from step 2 (peak) to step 8 (0.1 x peak)
    cosine = [0.3 * (0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * (s - 2) / 6))) for s in range(3, 9)]
    assert lrs == pytest.approx([0.1, 0.2, 0.3] + cosine)
    assert lrs[-1] == pytest.approx(0.03) and all(a > b for a, b in zip(lrs[2:], lrs[3:]))
    with pytest.raises(ValueError, match="lr_schedule"):
        _cfg(lr_schedule="linear")
    with pytest.raises(ValueError, match="final_lr_ratio"):
        _cfg(lr_schedule="cosine", final_lr_ratio=1.5)


def test_clipping_and_weights_match_hand_computation(tmp_path: Path) -> None:
    module = ConstantGrad(sgd_lr=0.5)
    Trainer(_cfg(steps=3, grad_clip=1.0), tmp_path / "clip").fit(module)
    expected = torch.tensor([1.0, -2.0]) - 3 * 0.5 * GRAD / 10.0  # clipped to norm 1 every step
    assert torch.allclose(module.w.detach(), expected, atol=1e-6)
    lines = [json.loads(line) for line in (tmp_path / "clip" / "metrics.jsonl").read_text().splitlines()]
    assert [r["grad_norm"] for r in lines] == pytest.approx([10.0] * 3)  # the norm before clipping

    free = ConstantGrad(sgd_lr=0.01)
    Trainer(_cfg(steps=2, grad_clip=0.0), tmp_path / "free").fit(free)
    assert torch.allclose(free.w.detach(), torch.tensor([1.0, -2.0]) - 2 * 0.01 * GRAD, atol=1e-6)


def test_ema_matches_hand_computation(tmp_path: Path) -> None:
    decay, start, lr = 0.7, 3, 0.1
    module = ConstantGrad(sgd_lr=lr)
    trainer = Trainer(_cfg(steps=6, grad_clip=0.0, ema_decay=decay, ema_start=start), tmp_path)
    trainer.fit(module)
    w = torch.tensor([1.0, -2.0])
    ema = w.clone()
    for step in range(1, 7):
        w = w - lr * GRAD
        ema = w.clone() if step < start else decay * ema + (1 - decay) * w
    assert torch.allclose(trainer.ema.shadow["w"], ema, atol=1e-6)
    assert torch.allclose(module.w.detach(), w, atol=1e-6)
    with trainer.ema.swapped(module):
        assert torch.allclose(module.w.detach(), ema, atol=1e-6)
    assert torch.allclose(module.w.detach(), w, atol=1e-6)  # restored
    exported = trainer.ema.ema_state_dict(module)
    assert set(exported) == {"w", "counter"} and torch.allclose(exported["w"], ema)
    weights = load_weights(tmp_path)
    assert torch.allclose(weights["w"], ema) and float(weights["counter"]) == 6
    assert torch.allclose(load_weights(tmp_path, ema=False)["w"], w)


def test_ema_copy_before_start() -> None:
    model = nn.Linear(2, 1)
    ema = EMA(model, decay=0.9, start=5)
    with torch.no_grad():
        model.weight.add_(1.0)
    ema.update(model, step=4)
    assert torch.equal(ema.shadow["weight"], model.weight) and ema.num_averaged == 0
    with pytest.raises(ValueError):
        EMA(model, decay=1.0)


def test_training_interrupted_survives_pickling() -> None:
    """A sweep worker's interrupted stage returns this exception through a process pool: it must unpickle."""
    import pickle

    from g2g.train.trainer import TrainingInterrupted

    err = pickle.loads(pickle.dumps(TrainingInterrupted(7, Path("run/checkpoints/last.pt"), "SIGINT")))
    assert (err.step, err.checkpoint, err.reason) == (7, Path("run/checkpoints/last.pt"), "SIGINT")
    assert "at step 7" in str(err) and "run the same command to resume" in str(err)


def test_ema_update_is_bitwise_the_per_tensor_rule() -> None:
    """The multi-tensor EMA update gives exactly what one lerp_ per parameter gives (and a copy before start)."""
    torch.manual_seed(0)
    model = nn.Sequential(nn.Linear(5, 7), nn.LayerNorm(7), nn.Linear(7, 3))
    ema = EMA(model, decay=0.97, start=2)
    reference = {k: v.clone() for k, v in ema.shadow.items()}
    for step in range(1, 6):
        with torch.no_grad():
            for p in model.parameters():
                p.add_(torch.randn_like(p))
        ema.update(model, step)
        for name, p in model.named_parameters():
            if step >= 2:
                reference[name].lerp_(p.detach(), 1.0 - 0.97)
            else:
                reference[name].copy_(p.detach())
            assert torch.equal(ema.shadow[name], reference[name]), (step, name)
    assert ema.num_averaged == 4


def test_metrics_jsonl_and_validation(tmp_path: Path) -> None:
    torch.manual_seed(0)
    cfg = _cfg(steps=8, log_every=4, val_every=4, ema_decay=0.5, ema_start=0, ckpt_every=4, keep_checkpoints=1)
    summary = Trainer(cfg, tmp_path).fit(ToyRegression())
    lines = [json.loads(line) for line in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in lines] == [4, 8]
    for key in ("loss", "lr", "grad_norm", "steps_per_s", "abs_err", "val/mse", "val_ema/mse", "time"):
        assert all(key in r for r in lines), key
    assert summary["step"] == 8 and summary["steps_run"] == 8 and summary["metrics"]["step"] == 8
    assert summary["precision"] == "fp32" and summary["device"] == "cpu"
    # keep_checkpoints=1: only the newest numbered copy stays beside last.pt
    assert sorted(p.name for p in (tmp_path / "checkpoints").iterdir()) == ["last.pt", "step_00000008.pt"]


def test_checkpoint_contents_and_atomic_save(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    trainer = Trainer(_cfg(steps=3, ema_decay=0.9, ema_start=0), tmp_path)
    trainer.fit(ConstantGrad())
    path = tmp_path / "checkpoints" / "last.pt"
    state = load_checkpoint(path)
    assert state["step"] == 3 and state["world_size"] == 1
    assert {"model", "optimizer", "scheduler", "ema", "rng", "config"} <= set(state)
    assert set(state["rng"][0]) == {"python", "numpy", "torch", "cuda"}
    assert state["config"]["steps"] == 3
    before = path.read_bytes()

    def broken_save(obj, f, *a, **k):
        Path(f).write_bytes(b"half a checkpoint")
        raise OSError("disk full")

    monkeypatch.setattr(torch, "save", broken_save)
    with pytest.raises(OSError):
        trainer.save_checkpoint()
    assert path.read_bytes() == before  # the old checkpoint survives a failed save
    assert [p.name for p in path.parent.iterdir()] == ["last.pt"]  # no temporary left behind
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(before[: len(before) // 2])
    with pytest.raises(ValueError, match="cannot read checkpoint"):
        load_checkpoint(truncated)


def test_foreign_checkpoint_is_refused(tmp_path: Path) -> None:
    torch.save({"x": torch.ones(1)}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="not a g2g training checkpoint"):
        load_checkpoint(tmp_path / "other.pt")
    with pytest.raises(FileNotFoundError):
        load_weights(tmp_path / "nothing")


def test_bf16_precision_on_cpu(tmp_path: Path) -> None:
    seen = []

    class Probe(ToyRegression):
        def training_step(self, batch, step):
            seen.append(self.net[0](batch["x"]).dtype)
            return super().training_step(batch, step)

    summary = Trainer(_cfg(steps=2, precision="bf16"), tmp_path).fit(Probe())
    assert summary["precision"] == "bf16" and seen == [torch.bfloat16] * 2


def test_batches_are_a_function_of_seed_step_rank() -> None:
    draw = lambda *k: torch.randn(3, generator=batch_generator(*k))  # noqa: E731
    assert torch.equal(draw(1, 5, 0), draw(1, 5, 0))
    assert not torch.equal(draw(1, 5, 0), draw(1, 5, 1))
    assert not torch.equal(draw(1, 5, 0), draw(1, 6, 0))
    assert not torch.equal(draw(1, 5, 0), draw(2, 5, 0))


@dataclasses.dataclass
class _Pair:
    a: torch.Tensor
    tag: str


def test_transfer_batch_moves_nested_tensors() -> None:
    batch = {"x": torch.ones(2), "rest": [(torch.zeros(1), 3)], "pair": _Pair(torch.ones(1, dtype=torch.float64), "t")}
    moved = move_to(batch, torch.device("meta"))
    assert moved["x"].device.type == "meta" and moved["rest"][0][0].device.type == "meta"
    assert moved["rest"][0][1] == 3 and isinstance(moved["rest"][0], tuple)
    assert isinstance(moved["pair"], _Pair) and moved["pair"].a.device.type == "meta" and moved["pair"].tag == "t"


class CompiledToy(ToyRegression):
    def compile_networks(self) -> list[str]:
        from g2g.train.module import compile_in_place

        return compile_in_place(self, ["net"], "")


def test_compile_trains_the_same_weights_and_checkpoints(tmp_path: Path) -> None:
    """`compile = true`: the same run as eager to float tolerance, with checkpoints a plain module loads; a module
    that names no networks is refused in one line."""
    cfg = _cfg(steps=5, lr=1e-2, ema_decay=0.9, ema_start=0, ckpt_every=5)
    torch.manual_seed(0)
    eager = ToyRegression(dropout=0.0)
    torch.manual_seed(0)
    compiled = CompiledToy(dropout=0.0)
    Trainer(cfg, tmp_path / "eager").fit(eager)
    Trainer(dataclasses.replace(cfg, compile=True), tmp_path / "compiled").fit(compiled)
    assert compiled.state_dict().keys() == eager.state_dict().keys()
    for key, value in eager.state_dict().items():
        assert torch.allclose(compiled.state_dict()[key], value, atol=1e-5), key
    plain = ToyRegression(dropout=0.0)
    plain.load_state_dict(load_weights(tmp_path / "compiled", ema=False))
    assert torch.allclose(plain.net[0].weight, compiled.net[0].weight)
    with pytest.raises(ValueError, match="ToyRegression names no networks to compile"):
        Trainer(dataclasses.replace(cfg, compile=True), tmp_path / "refused").fit(ToyRegression(dropout=0.0))


def test_seeded_init_depends_on_the_seed_alone() -> None:
    """A model built under seeded_init has the same weights whatever the process drew before, other weights
    for another seed, and the global generator is left as it was."""
    from g2g.train.trainer import seeded_init

    def build(seed: int) -> torch.Tensor:
        with seeded_init(seed):
            return nn.Linear(4, 3).weight.detach().clone()

    first = build(7)
    torch.randn(100)  # what an earlier stage in the same worker would leave behind
    before = torch.random.get_rng_state()
    assert torch.equal(build(7), first)
    assert torch.equal(torch.random.get_rng_state(), before)
    assert not torch.allclose(build(8), first)
