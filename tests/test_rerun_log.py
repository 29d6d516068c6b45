"""Rerun recordings: write an .rrd from a translations file and read it back (entities, bridge_t steps)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from g2g.eval.evaluate import ObjectTranslations, write_translations
from g2g.viz.rerun_log import log_translations, read_rrd_summary

pytest.importorskip("rerun")


def make_fake_run(run: Path) -> Path:
    """A fake run: one object, one source grasp, one target sample with a 5-step trajectory, and a record."""
    from g2g.hands import load_hand
    from g2g.objects import load_object_set

    objects = load_object_set("procedural")
    oid = objects.test_ids()[0]
    src, tgt = load_hand("human"), load_hand("allegro")
    gs = src.canonical_g()[None].numpy()
    gt = tgt.canonical_g().numpy()
    gt[2] = -0.08  # palm 8 cm under the object centre, facing +z
    traj = np.stack([gt + np.r_[np.zeros(9), np.full(tgt.dof, 0.1 * i)].astype(np.float32) for i in range(5)])
    write_translations(run / "translations", ObjectTranslations(oid, gs, traj[-1][None, None], 0.5, np.array([3]),
                                                                traj[None, None], np.linspace(0, 1, 5)), "human", "allegro")
    rec = {"object_id": oid, "source": 0, "sample": 0, "success": False, "reason": "moved_+z",
           "displacement": [0.001, 0.002, 0.0, 0.0, 0.05, None]}
    (run / "metrics.records.jsonl").write_text(json.dumps(rec) + "\n")
    return run


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    return make_fake_run(tmp_path_factory.mktemp("run"))


def test_rrd_has_object_hands_trajectory_contacts_and_verdict(run_dir: Path) -> None:
    from g2g.objects import load_object_set

    rrd = log_translations(run_dir / "translations", run_dir / "t.rrd", objects=load_object_set("procedural"))
    summary = read_rrd_summary(rrd)
    oid = next(iter(p.stem for p in (run_dir / "translations").glob("*.npz")))
    base = f"/world/{oid}"
    for ent in ("object", "src0/source_hand", "src0/k0/target_hand", "src0/k0/trajectory", "src0/k0/contacts",
                "src0/k0/anchors", "src0/k0/verdict", "src0/k0/pushes", "src0/k0/t"):
        assert f"{base}/{ent}" in summary, (ent, sorted(summary))
    hand = summary[f"{base}/src0/k0/target_hand"]
    assert hand["steps"] == {0, 1, 2, 3, 4} and "bridge_t" in hand["timelines"]
    assert any(c.startswith("Mesh3D:") for c in hand["columns"])
    assert any(c.startswith("Arrows3D:") for c in summary[f"{base}/src0/k0/pushes"]["columns"])


def test_view_log_only_cli(run_dir: Path, capsys) -> None:
    from g2g.cli import main

    assert main(["view", str(run_dir), "--log-only", "--out", str(run_dir / "v.rrd")]) == 0
    assert (run_dir / "v.rrd").stat().st_size > 1000
    assert main(["view", str(run_dir / "missing")]) == 2
