"""`g2g physics rejudge`: a data root's stored grasps get the current judge's records, written to a
new root atomically, resumable; `g2g data show` then reports both success rates."""

from __future__ import annotations

import numpy as np

from g2g.data.stats import dataset_stats, format_stats
from g2g.data.storage import GraspRecordSet, load_grasps, save_grasps, write_manifest
from g2g.physics import PhysicsTestConfig
from g2g.data.rejudge import rejudge_dataset
from test_physics_cases import RATTLE


def _old_root(tmp_path):
    root = tmp_path / "old"
    far = np.array(RATTLE, dtype=np.float32)
    far[:3] += np.array([0.0, 0.0, 0.3], dtype=np.float32)  # 30 cm away
    g = np.stack([np.array(RATTLE, dtype=np.float32), far])
    rs = GraspRecordSet(hand="allegro", object_id="sphere_000", g=g, success=np.array([True, True]),
                        records={"reason": np.array(["ok", "ok"])}, object_set="procedural", split="train")
    save_grasps(root / "grasps" / "allegro" / "sphere_000.npz", rs)
    write_manifest(root)
    return root


def test_rejudge_writes_new_records_and_both_rates(tmp_path):
    root = _old_root(tmp_path)
    before = format_stats(dataset_stats(root))
    assert "-" in before.splitlines()[1].split()  # no strict verdicts yet
    out = tmp_path / "new"
    cfg = PhysicsTestConfig(workers=1)
    summary = rejudge_dataset(root, out, cfg)
    assert summary["allegro"] == {"files": 1, "skipped": 0, "grasps": 2, "success": 1, "strict": 0, "success_before": 2}
    rs = load_grasps(out / "grasps" / "allegro" / "sphere_000.npz")
    assert rs.success.tolist() == [True, False]  # the paper's verdict by default
    assert rs.records["strict_reason"].tolist() == ["drift", "failed"]
    assert rs.records["success_before"].tolist() == [True, True]
    assert load_grasps(root / "grasps" / "allegro" / "sphere_000.npz").records.keys() == {"reason"}  # source untouched
    stats = dataset_stats(out)["allegro"]
    assert stats["paper_success_rate"] == 0.5 and stats["strict_success_rate"] == 0.0
    # resumable: a second run with the same config skips the file; require_strict re-judges it
    assert rejudge_dataset(root, out, cfg)["allegro"]["skipped"] == 1
    rejudge_dataset(root, out, cfg, require_strict=True)
    assert load_grasps(out / "grasps" / "allegro" / "sphere_000.npz").success.tolist() == [False, False]


def test_rejudge_cli_bad_root(tmp_path, capsys):
    from g2g.cli import main

    assert main(["physics", "rejudge", str(tmp_path / "nothing")]) == 2
    err = capsys.readouterr().err
    assert "manifest" in err and len(err.strip().splitlines()) == 1


def test_synthesis_can_require_strict_success():
    from g2g.data.config import SynthConfig
    from g2g.data.synth import synthesize_pair
    from g2g.hands import load_hand
    from g2g.objects import load_object_set
    from g2g.physics import PhysicsRecord

    def judge(hand, obj, g):  # a stand-in judge: every grasp passes the paper's test, odd rows strictly
        return [PhysicsRecord(success=True, reason="ok", strict_success=i % 2 == 1, strict_reason="ok" if i % 2 else "drift")
                for i in range(len(g))]

    hand, obj = load_hand("allegro"), load_object_set("procedural").get("box_000")
    tiny = dict(candidates=4, iterations=2, rounds=1, num_valid=1, object_points=32, hand_points=64, sdf_grid=16, seed=1)
    paper = synthesize_pair(hand, obj, SynthConfig(**tiny), physics=judge)
    strict = synthesize_pair(hand, obj, SynthConfig(require_strict=True, **tiny), physics=judge)
    assert paper.success.tolist() == [True] * 4
    assert strict.success.tolist() == [False, True, False, True]
    assert SynthConfig(**tiny).digest() != SynthConfig(require_strict=True, **tiny).digest()


def _runs_judge(runs):
    """A stand-in judge whose records carry ensemble run letters (verdicts: their majority)."""
    from g2g.physics import PhysicsRecord
    from g2g.physics.record import majority_verdict

    def judge(hand, obj, g):
        out = []
        for i in range(len(g)):
            ok, strict = majority_verdict(runs[i % len(runs)])
            out.append(PhysicsRecord(success=ok, reason="ok" if ok else "moved", strict_success=strict,
                                     strict_reason="ok" if strict else "drift", runs=runs[i % len(runs)]))
        return out
    return judge


def test_synthesis_can_require_unanimous_runs():
    from g2g.data.config import SynthConfig
    from g2g.data.synth import synthesize_pair
    from g2g.hands import load_hand
    from g2g.objects import load_object_set

    judge = _runs_judge(["PPP", "PFP", "SSS", "SPS"])
    hand, obj = load_hand("allegro"), load_object_set("procedural").get("box_000")
    tiny = dict(candidates=4, iterations=2, rounds=1, num_valid=1, object_points=32, hand_points=64, sdf_grid=16, seed=1)
    majority = synthesize_pair(hand, obj, SynthConfig(**tiny), physics=judge)
    unanimous = synthesize_pair(hand, obj, SynthConfig(require_unanimous=True, **tiny), physics=judge)
    both = synthesize_pair(hand, obj, SynthConfig(require_unanimous=True, require_strict=True, **tiny), physics=judge)
    assert majority.success.tolist() == [True, True, True, True]
    assert unanimous.success.tolist() == [True, False, True, True]  # PFP is a coin toss
    assert both.success.tolist() == [False, False, True, False]  # every run strict: SSS only
    assert SynthConfig(**tiny).digest() != SynthConfig(require_unanimous=True, **tiny).digest()


def test_unanimous_without_an_ensemble_is_refused_in_one_line(tmp_path, capsys):
    from g2g.cli import main

    assert main(["data", "synth", "--out", str(tmp_path / "d"), "--set", "data.require_unanimous=true"]) == 2
    err = capsys.readouterr().err
    assert "physics.ensemble" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "d" / "grasps").exists()  # checked before any work
    root = _old_root(tmp_path)
    assert main(["physics", "rejudge", str(root), "--out", str(tmp_path / "r"), "--require-unanimous"]) == 2
    err = capsys.readouterr().err
    assert "physics.ensemble" in err and len(err.strip().splitlines()) == 1


def test_rejudge_with_an_ensemble_keeps_only_unanimous_grasps(tmp_path):
    """Real physics, 3 runs a grasp: the valid mask equals 'every run passed', recomputed from the stored letters."""
    root = _old_root(tmp_path)
    cfg = PhysicsTestConfig(workers=1, ensemble=3)
    rejudge_dataset(root, tmp_path / "u", cfg, require_unanimous=True)
    rs = load_grasps(tmp_path / "u" / "grasps" / "allegro" / "sphere_000.npz")
    runs = [str(r) for r in rs.records["runs"]]
    assert [len(r) for r in runs] == [3, 3]
    assert rs.success.tolist() == [all(c in "SP" for c in r) for r in runs]
    assert rs.success.tolist()[1] is False  # the far hand fails every run
    assert rs.meta["rejudge"]["require_unanimous"] is True
