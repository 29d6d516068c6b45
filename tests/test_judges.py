"""g2g judges: a sweep's evaluated translations judged again by a second engine, and each run's agreement."""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import numpy as np
import pytest

import g2g.experiments.judges as J
from g2g.experiments.runner import plan_sweep
from g2g.experiments.sweep import parse_sweep
from g2g.method.runs import build_hand
from g2g.objects import load_object_set
from g2g.physics.judging import judge
from g2g.physics.record import PhysicsRecord

ROOT = Path(__file__).resolve().parents[1]


def sweep_file(tmp: Path) -> Path:
    p = tmp / "s.toml"
    p.write_text(textwrap.dedent(f"""
        title = "two rows"
        metrics = ["success_rate"]
        [base]
        preset = "{(ROOT / 'conf' / 'smoke.toml').as_posix()}"
        set = {{ source_hand.name = "human", target_hand.name = "allegro" }}
        [[rows]]
        name = "a"
        set = {{ }}
        [[rows]]
        name = "b"
        set = {{ eval.seed = 7 }}
        """))
    return p


def write_records(tmp: Path, sweep, run: str, g: np.ndarray, oid: str) -> list[dict]:
    """Fake first-judge records of ``run``'s eval stage: ``g`` on ``oid``, verdicts alternating."""
    p = next(p for p in plan_sweep(sweep, sweep.runs, tmp) if p.run.name == run)
    folder = tmp / "stages" / p.roles["eval"].id
    folder.mkdir(parents=True)
    recs = [{"object_id": oid, "source": i, "sample": 0, "success": i % 2 == 0, "strict_success": i % 4 == 0,
             "g": g[i].tolist()} for i in range(len(g))]
    (folder / J.RECORDS).write_text("".join(json.dumps(r) + "\n" for r in recs))
    return recs


def test_agreement_bookkeeping_cache_and_errors(tmp_path: Path, monkeypatch) -> None:
    sweep = parse_sweep(sweep_file(tmp_path))
    cfg = plan_sweep(sweep, sweep.runs, tmp_path)[0].cfg
    oid = load_object_set(cfg.objects).ids()[0]
    g = np.random.default_rng(0).normal(size=(8, 9 + 16)).astype(np.float32)
    first = write_records(tmp_path, sweep, "a", g, oid)
    calls = []

    def fake_judge_many(hand, jobs, physics, workers=None):  # verdicts from the grasps: success when g[0] > 0
        calls.append(physics.engine)
        return [[PhysicsRecord(success=bool(x[0] > 0), reason="ok", object_id=oid, index=i,
                               strict_success=bool(x[0] > 1))
                 for i, x in enumerate(gg)] for _, gg in jobs]

    monkeypatch.setattr(J, "judge_many", fake_judge_many)
    rows = J.second_judge(sweep, sweep.runs, tmp_path, "mujoco")
    assert [r.run for r in rows] == ["a", "b"] and rows[1].grasps == 0  # b: not evaluated yet
    a, s = np.array([[r["success"], r["strict_success"]] for r in first]), np.stack([g[:, 0] > 0, g[:, 0] > 1], 1)
    assert rows[0].grasps == 8 and calls == ["mujoco"]
    assert rows[0].paper_agreement == pytest.approx((a[:, 0] == s[:, 0]).mean())
    assert rows[0].strict_agreement == pytest.approx((a[:, 1] == s[:, 1]).mean())
    assert rows[0].success_second == pytest.approx(s[:, 0].mean()) and rows[0].success_first == 0.5
    J.second_judge(sweep, sweep.runs, tmp_path, "mujoco")
    assert calls == ["mujoco"]  # the second engine's records are kept: a second call only reads them
    J.second_judge(sweep, sweep.runs, tmp_path, "mujoco", ["mujoco.impratio=30"])
    assert calls == ["mujoco", "mujoco"]  # another protocol is judged anew
    with pytest.raises(J.JudgeError, match="judged with that engine and protocol already"):
        J.second_judge(sweep, sweep.runs, tmp_path, cfg.physics.engine)
    with pytest.raises(J.JudgeError, match="--engine/--set"):
        J.second_judge(sweep, sweep.runs, tmp_path, "mujoco", ["mujoco.nope=1"])


def test_second_engine_verdicts_are_the_engines_own(tmp_path: Path) -> None:
    """With the real MuJoCo judge: the stored second verdicts equal judge() called directly on the same grasps."""
    pytest.importorskip("mujoco")
    sweep = parse_sweep(sweep_file(tmp_path))
    cfg = plan_sweep(sweep, sweep.runs, tmp_path)[0].cfg
    objects = load_object_set(cfg.objects)
    oid = objects.ids()[0]
    hand = build_hand(cfg.target_hand)
    g = np.zeros((3, 9 + hand.dof), dtype=np.float32)
    g[:, 3], g[:, 7] = 1.0, 1.0  # identity rotation (6-D), palm at the object's centre and beside it
    g[1, 0], g[2, 1] = 0.08, -0.09
    write_records(tmp_path, sweep, "a", g, oid)
    rows = J.second_judge(sweep, sweep.runs[:1], tmp_path, "mujoco", workers=1)
    physics = J.second_physics(cfg.physics, "mujoco", [])
    direct = judge(hand, objects.get(oid), g, physics, workers=1)
    kept = (tmp_path / "judges" / "mujoco").glob("*.jsonl")
    stored = [json.loads(line) for f in kept for line in f.read_text().splitlines()]
    assert [(r["success"], r["strict_success"]) for r in stored] == [(d.success, d.strict_success) for d in direct]
    assert all(r["engine"] == "mujoco" for r in stored) and rows[0].grasps == 3
