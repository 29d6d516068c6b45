"""Evaluation: every metric through one interface, the oracle on dataset files, the eval CLI, file formats."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import os
from pathlib import Path

import numpy as np
import pytest

from g2g.eval.config import EvalConfig
from g2g.eval.evaluate import (EvalError, evaluate, oracle_translations, read_translations,
                               score, select_source_grasps, write_outputs, write_translations)
from g2g.physics.config import PhysicsTestConfig

ROOT = Path(__file__).resolve().parent.parent
DATA = Path("/work/main/data/g2g-default")
OBJ = "sphere_000"


@pytest.fixture(scope="module")
def data_root(tmp_path_factory) -> Path:
    """A copy of two files of the default dataset (human and allegro on one object)."""
    if not (DATA / "grasps/allegro" / f"{OBJ}.npz").exists() or not (DATA / "grasps/human" / f"{OBJ}.npz").exists():
        pytest.skip(f"default dataset not at {DATA}")
    root = tmp_path_factory.mktemp("data")
    for hand in ("human", "allegro"):
        (root / "grasps" / hand).mkdir(parents=True)
        shutil.copy(DATA / "grasps" / hand / f"{OBJ}.npz", root / "grasps" / hand)
    return root


CFG = EvalConfig(source_grasps=2, samples_per_grasp=2, options={"gwh_iou_6d": {"num_samples": 4000}})


@pytest.fixture(scope="module")
def oracle(data_root: Path):
    from g2g.objects import load_object_set

    items = oracle_translations(CFG, data_root, data_root, "human", "allegro", [OBJ])
    items[0].seconds = 0.8  # as if produced in 0.8 s, to check seconds per grasp
    return items, evaluate(CFG, PhysicsTestConfig(workers=1), "human", "allegro", load_object_set("procedural"), items)


def test_source_selection_is_stable_and_successful(data_root: Path) -> None:
    from g2g.data.storage import load_grasps

    g, rows = select_source_grasps(CFG, data_root, "human", OBJ)
    g2, rows2 = select_source_grasps(CFG, data_root, "human", OBJ)
    rs = load_grasps(data_root / "grasps/human" / f"{OBJ}.npz")
    assert rows.tolist() == rows2.tolist() and len(rows) == 2 and rs.success[rows].all()
    assert np.array_equal(g, rs.g[rows])
    other = select_source_grasps(EvalConfig(source_grasps=2, seed=5), data_root, "human", OBJ)[1]
    assert len(set(other) | set(rows)) >= 2


def test_oracle_scores_every_metric(oracle) -> None:
    items, res = oracle
    it = items[0]
    assert it.target_g.shape == (2, 2, 9 + 16) and it.source_g.shape == (2, 9 + 20)
    assert set(res.metrics) >= {"success_rate", "diversity", "gwh_iou_6d", "contact_alignment", "seconds_per_grasp"}
    assert len(res.records) == 4 and {r["source"] for r in res.records} == {0, 1}
    succ = [r["success"] for r in res.records]
    assert res.metrics["success_rate"].value == pytest.approx(100 * np.mean(succ))
    q = it.target_g.reshape(4, -1)[:, 9:]
    assert res.metrics["diversity"].value == pytest.approx(q.std(axis=0).mean(), rel=1e-6)
    assert res.metrics["seconds_per_grasp"].value == pytest.approx(0.8 / 4)
    iou = [r["gwh_iou_6d"] for r in res.records if r["gwh_iou_6d"] is not None]
    assert res.metrics["gwh_iou_6d"].value == pytest.approx(np.mean(iou)) and res.metrics["gwh_iou_6d"].stderr >= 0
    assert all(len(r["displacement"]) == 6 and len(r["g"]) == 25 for r in res.records)
    assert res.per_object[OBJ]["num_grasps"] == 4


def test_outputs_and_translations_round_trip(oracle, tmp_path: Path) -> None:
    items, res = oracle
    paths = write_outputs(res, tmp_path)
    m = json.loads(Path(paths["metrics_file"]).read_text())
    assert m["format"] == "g2g.metrics/1" and m["target_hand"] == "allegro" and m["num_grasps"] == 4
    assert m["metrics"]["success_rate"]["unit"] == "%"
    assert len(Path(paths["records_file"]).read_text().splitlines()) == 4
    write_translations(tmp_path / "tr", items[0], "human", "allegro")
    back, s, t = read_translations(tmp_path / "tr")
    assert (s, t) == ("human", "allegro") and np.array_equal(back[0].target_g, items[0].target_g)
    assert back[0].source_index.tolist() == items[0].source_index.tolist()
    np.savez(tmp_path / "bad.npz", source_g=np.zeros((2, 3)))
    with pytest.raises(EvalError, match="bad.npz: key 'object_id' missing"):
        read_translations(tmp_path / "bad.npz")


def test_metric_interface_fills_inputs_by_name() -> None:
    class Needs:
        def compute(self, records, nonsense):  # noqa: ANN001
            return None

        __call__ = compute

    class Inputs:
        def get(self, name):  # noqa: ANN001
            if name == "records":
                return [1]
            raise EvalError(f"metric input {name!r} is not provided")

    with pytest.raises(EvalError, match="'nonsense'"):
        score(Needs(), Inputs())


def test_eval_cli_grasps_and_source_grasps(data_root: Path, tmp_path: Path) -> None:
    from g2g.data.storage import load_grasps

    src = load_grasps(data_root / "grasps/human" / f"{OBJ}.npz").g[:2]
    tgt = load_grasps(data_root / "grasps/allegro" / f"{OBJ}.npz").g[:2]
    np.savez(tmp_path / "src.npz", g=src, object_id=np.asarray(OBJ))
    np.savez(tmp_path / "tgt.npz", g=tgt, object_id=np.asarray(OBJ), seconds=np.asarray(1.0))
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "g2g", "eval", "--grasps", str(tmp_path / "tgt.npz"), "--source-grasps",
           str(tmp_path / "src.npz"), "--out", str(tmp_path / "ev"), "--no-oracle", "--set", "physics.workers=1",
           "--set", "eval.metrics=[\"success_rate\",\"seconds_per_grasp\",\"diversity\"]", "--rerun"]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr
    m = json.loads((tmp_path / "ev/metrics.json").read_text())
    assert set(m["metrics"]) == {"success_rate", "strict_success_rate", "seconds_per_grasp", "diversity"}
    assert m["metrics"]["seconds_per_grasp"]["value"] == pytest.approx(0.5) and m["samples_per_grasp"] == 1
    assert "success_rate" in proc.stdout
    from g2g.viz.rerun_log import read_rrd_summary

    summary = read_rrd_summary(tmp_path / "ev/translations.rrd")
    assert f"/world/{OBJ}/src0/k0/verdict" in summary and f"/world/{OBJ}/src1/k0/target_hand" in summary
    bad = subprocess.run(cmd[:5] + [str(tmp_path / "nope.npz"), *cmd[6:]], capture_output=True, text=True, env=env, timeout=300)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "nope.npz" in bad.stderr


def test_eval_stage_scores_a_translations_folder(oracle, tmp_path: Path) -> None:
    """The shipped eval stage function, as the sweep runner calls it."""
    from g2g.config import load_config
    from g2g.experiment import ExperimentConfig
    from g2g.experiments.builtin import eval_stage
    from g2g.experiments.stages import STAGES, load_stage_modules

    load_stage_modules()
    assert STAGES["eval"] is eval_stage and "data" in STAGES and "oracle" in STAGES
    items, _ = oracle
    write_translations(tmp_path / "tr", items[0], "human", "allegro")
    cfg = load_config(ExperimentConfig, None, ["physics.workers=1", 'eval.metrics=["success_rate","diversity"]'])
    out = eval_stage(cfg, tmp_path / "stage", {"translations": {"translations": str(tmp_path / "tr")}})
    m = json.loads(Path(out["metrics_file"]).read_text())
    assert set(m["metrics"]) == {"success_rate", "strict_success_rate", "diversity"} and m["num_grasps"] == 4
    assert Path(out["records_file"]).exists()
