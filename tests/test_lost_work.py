"""Issue 33, "Bad input and lost work": a trained run is never overwritten by a different config, no file runs
code, outputs chain into each other, output paths are checked before the work, and each bad input is one line."""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from g2g.cli import main
from test_bad_input import one_line_error  # tests/ is on sys.path under pytest (no package)
from test_method_pipeline import fake_dataset, tiny_overrides

ROOT = Path(__file__).resolve().parents[1]
OBJ = ["--set", "objects.count=16"]  # the object set of fake_dataset


def snapshot(folder: Path) -> dict[str, tuple[bytes, int]]:
    """Every file under ``folder``: its bytes and modification time (what "untouched" means)."""
    return {str(p.relative_to(folder)): (p.read_bytes(), p.stat().st_mtime_ns)
            for p in sorted(folder.rglob("*")) if p.is_file()}


def sets(overrides: list[str]) -> list[str]:
    return [a for o in overrides for a in ("--set", o)]


# ----------------------------------------------------------------------------- 1. a trained run stays as it is


@pytest.fixture(scope="module")
def trained_vae(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("vae")
    fake_dataset(tmp / "data")
    args = sets(tiny_overrides(tmp / "data", tmp / "run"))
    assert main(["train", "vae", "--hand", "target", *args]) == 0
    return tmp, args


def test_a_changed_config_is_refused_before_touching_the_run(trained_vae, capsys):
    tmp, args = trained_vae
    run = tmp / "run" / "vae-allegro"
    before = snapshot(run)
    capsys.readouterr()
    err = one_line_error(capsys, main(["train", "vae", "--hand", "target", *args, "--set", "vae.latent_dim=8"]),
                         "made with a different config")
    assert "vae.latent_dim 16 -> 8" in err and str(run) in err
    assert snapshot(run) == before  # config.toml, stage.json, checkpoint, metrics: all as they were


def test_more_steps_on_the_same_config_resume(trained_vae, capsys):
    tmp, args = trained_vae
    assert main(["train", "vae", "--hand", "target", *args, "--set", "train.vae.steps=8"]) == 0
    lines = (tmp / "run" / "vae-allegro" / "metrics.jsonl").read_text().splitlines()
    assert json.loads(lines[-1])["step"] == 8


def test_train_bridge_before_the_vaes_is_one_line(tmp_path, capsys):
    fake_dataset(tmp_path / "data")
    args = sets(tiny_overrides(tmp_path / "data", tmp_path / "run"))
    one_line_error(capsys, main(["train", "bridge", *args]), "vae-human")


# ----------------------------------------------------------------------------- 2. no file runs code


def test_every_torch_load_is_weights_only():
    """Any torch.load in the package passes weights_only=True (TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD=1 flips the default)."""
    offenders = []
    for path in sorted((ROOT / "g2g").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "load" \
                    and isinstance(node.func.value, ast.Name) and node.func.value.id == "torch":
                safe = any(k.arg == "weights_only" and isinstance(k.value, ast.Constant) and k.value.value is True
                           for k in node.keywords)
                if not safe:
                    offenders.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert not offenders, offenders


class _Planted:
    """A pickle that touches a file when unpickled: what a crafted cache file does."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (self.marker,))


def test_a_planted_bench_cache_file_runs_no_code(tmp_path, monkeypatch):
    import pickle
    from types import SimpleNamespace

    import torch

    from g2g.bench.physics import _cached_grasps

    marker = tmp_path / "ran"
    monkeypatch.setenv("G2G_CACHE", str(tmp_path))
    monkeypatch.setenv("TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD", "1")  # flips torch.load's default, not an explicit True
    (tmp_path / "bench_physics").mkdir()
    torch.save(_Planted(marker), tmp_path / "bench_physics" / "allegro-box_000-4-0-v2.pt")
    with pytest.raises(pickle.UnpicklingError):
        _cached_grasps(SimpleNamespace(name="allegro"), SimpleNamespace(id="box_000"), 4, 0)
    assert not marker.exists()


@pytest.mark.parametrize("name", ["../outside", "/etc/passwd", "sub/bridge", ".."])
def test_pretrained_index_paths_stay_in_the_package(tmp_path, capsys, name):
    from g2g.method.pretrained import PretrainedError, read_index

    pkg = tmp_path / "pkg"
    pkg.mkdir()
    index = json.loads((ROOT / "g2g" / "pretrained" / "index.json").read_text())
    entry = index["pairs"]["human->allegro"]
    entry["bridge"] = name
    index["pairs"] = {"human->allegro": entry}
    (pkg / "index.json").write_text(json.dumps(index))
    with pytest.raises(PretrainedError, match="not a file name inside the package"):
        read_index(pkg)
    one_line_error(capsys, main(["pretrained", "list", "--dir", str(pkg)]), "bridge")


# ----------------------------------------------------------------------------- 3. outputs chain


@pytest.fixture(scope="module")
def translated(tmp_path_factory):
    """A fake dataset, `g2g data observe --pretrained` on it, then `g2g translate --pretrained --out tr.npz`."""
    tmp = tmp_path_factory.mktemp("chain")
    fake_dataset(tmp / "data")
    grasps = tmp / "data" / "grasps" / "human" / "box_000.npz"
    assert main(["data", "observe", "--hand", "human", "--grasps", str(grasps), "--rows", "0:3",
                 "--out", str(tmp / "obs.npz"), "--pretrained", "--target", "allegro", *OBJ]) == 0
    assert main(["translate", "--pretrained", "--target", "allegro", "--obs", str(tmp / "obs.npz"),
                 "--out", str(tmp / "tr.npz"), "--samples", "2", "--device", "cpu"]) == 0
    return tmp


def test_eval_reads_translate_output(translated, capsys, tmp_path):
    capsys.readouterr()
    assert main(["eval", "--grasps", str(translated / "tr.npz"), "--out", str(tmp_path / "ev"), "--no-oracle",
                 *OBJ, "--set", "eval.physics_workers=1"]) == 0, capsys.readouterr().err
    metrics = json.loads((tmp_path / "ev" / "metrics.json").read_text())
    assert metrics["num_grasps"] == 6 and metrics["samples_per_grasp"] == 2  # 3 observed grasps x 2 samples


def test_physics_test_reads_translate_output(translated, capsys, tmp_path):
    out = tmp_path / "rec.jsonl"
    assert main(["physics", "test", "--hand", "allegro", "--grasps", str(translated / "tr.npz"), "--out", str(out),
                 *OBJ]) == 0, capsys.readouterr().err
    records = [json.loads(line) for line in out.read_text().splitlines()]
    assert [r["index"] for r in records] == list(range(6)) and {r["object_id"] for r in records} == {"box_000"}


def test_view_and_refine_read_translate_output(translated, capsys, tmp_path):
    rrd = tmp_path / "tr.rrd"
    assert main(["view", str(translated / "tr.npz"), "--out", str(rrd), "--log-only"]) == 0, capsys.readouterr().err
    assert rrd.read_bytes()[:3] == b"RRF"
    assert main(["refine", str(translated / "tr.npz"), "--out", str(tmp_path / "ref"), "--steps", "1", *OBJ]) == 0
    from g2g.eval.evaluate import read_translations

    items, src, tgt = read_translations(tmp_path / "ref" / "translations")
    assert (src, tgt) == ("human", "allegro") and items[0].target_g.shape == (3, 2, 25)


def test_view_opens_the_recording_of_the_folder_g2g_run_prints(tmp_path, capsys):
    """`g2g run` writes RUNS/<sweep>/<run>/translations.rrd beside stages.json (no translations/ folder)."""
    run = tmp_path / "quickstart" / "g2g"
    run.mkdir(parents=True)
    (run / "stages.json").write_text("{}")
    rrd = run / "translations.rrd"
    rrd.write_bytes(b"RRF2" + bytes(12))
    for target in (run, run.parent):
        before = snapshot(tmp_path)
        assert main(["view", str(target), "--log-only"]) == 0, capsys.readouterr().err
        assert f"recording: {rrd}" in capsys.readouterr().out
        assert snapshot(tmp_path) == before


# ----------------------------------------------------------------------------- 4. output paths first


def _readonly_folder(tmp_path: Path) -> Path:
    """A folder this process cannot create files in (chmod 555; as root, /sys, a read-only mount)."""
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    for candidate in (folder, Path("/sys")):
        try:
            (candidate / ".probe").touch()
            (candidate / ".probe").unlink()
        except OSError:
            return candidate
    pytest.skip("no read-only folder here")


@pytest.mark.parametrize("case", ["file-for-folder", "folder-for-file", "read-only"])
def test_output_paths_are_checked_before_the_work(translated, tmp_path, capsys, monkeypatch, case):
    import g2g.method.cli as method_cli
    import g2g.eval.evaluate as evaluate

    def no_work(*args, **kwargs):
        raise AssertionError("the work ran before the output path was checked")

    monkeypatch.setattr(evaluate, "evaluate", no_work)
    monkeypatch.setattr(method_cli, "_observed_object", no_work)
    monkeypatch.setattr("g2g.physics.runner.run_physics_tests", no_work)
    monkeypatch.setattr("g2g.method.refine.refine_timed", no_work)
    existing_file, existing_dir = tmp_path / "exists.txt", tmp_path / "exists"
    existing_file.write_text("keep me")
    existing_dir.mkdir()
    ro = _readonly_folder(tmp_path) if case == "read-only" else None
    file_out = existing_dir if case == "folder-for-file" else (ro / "x.npz" if ro else None)
    dir_out = existing_file if case == "file-for-folder" else (ro / "out" if ro else None)
    tr, obs = str(translated / "tr.npz"), str(translated / "obs.npz")
    commands = []
    if file_out is not None:
        commands += [
            ["translate", "--pretrained", "--target", "allegro", "--obs", obs, "--out", str(file_out)],
            ["data", "observe", "--hand", "human", "--grasps", str(translated / "data/grasps/human/box_000.npz"),
             "--out", str(file_out), *OBJ],
            ["physics", "test", "--hand", "allegro", "--grasps", tr, "--out", str(file_out), *OBJ],
            ["view", tr, "--out", str(file_out), "--log-only"],
        ]
    if dir_out is not None:
        commands += [
            ["eval", "--grasps", tr, "--out", str(dir_out), *OBJ],
            ["refine", tr, "--out", str(dir_out), "--steps", "1", *OBJ],
            ["physics", "rejudge", str(translated / "data"), "--out", str(dir_out)],
            ["sweep", str(ROOT / "conf" / "quickstart.toml"), "--out", str(dir_out)],
            ["report", str(ROOT / "conf" / "quickstart.toml"), "--out", str(dir_out)],
            ["train", "vae", "--set", f"output_dir={json.dumps(str(dir_out))}"],
        ]
    before = snapshot(tmp_path)
    for cmd in commands:
        capsys.readouterr()
        one_line_error(capsys, main(cmd), "--out" if cmd[0] != "train" else "output_dir")
    assert snapshot(tmp_path) == before


# ----------------------------------------------------------------------------- 5. one line, not a traceback


def test_unreadable_config_files_are_one_line(tmp_path, capsys):
    (tmp_path / "latin1.toml").write_bytes("# caf\xe9\nseed = 1\n".encode("latin-1"))
    (tmp_path / "folder.toml").mkdir()
    one_line_error(capsys, main(["config", "-c", str(tmp_path / "latin1.toml")]), "not UTF-8")
    one_line_error(capsys, main(["config", "-c", str(tmp_path / "folder.toml")]), "folder.toml")
    one_line_error(capsys, main(["hands", "show", str(tmp_path / "latin1.toml")]), "not UTF-8")
    one_line_error(capsys, main(["hands", "show", str(tmp_path / "folder.toml")]), "folder.toml")


@pytest.mark.parametrize("keep", [0, 0.5], ids=["empty", "truncated"])
def test_a_broken_checkpoint_is_one_line(tmp_path, keep):
    import torch

    from g2g.train.trainer import load_checkpoint

    path = tmp_path / "last.pt"
    torch.save({"format": "g2g-train-checkpoint", "model": {"w": torch.zeros(1000)}}, path)
    data = path.read_bytes()
    path.write_bytes(data[: int(keep * len(data))])
    with pytest.raises(ValueError, match="cannot read checkpoint .*last.pt: .+"):  # an empty file's error is ''
        load_checkpoint(path)


def test_stage_json_that_is_not_json_is_one_line(tmp_path, capsys):
    stage = tmp_path / "bridge"
    stage.mkdir()
    (stage / "stage.json").write_text("{not json")
    (stage / "config.toml").write_text("")
    (stage / "summary.json").write_text("{}")
    from g2g.method.runs import RunError, load_latent_stage

    with pytest.raises(RunError, match="stage.json: not readable JSON"):
        load_latent_stage(stage)


@pytest.mark.skipif(__import__("torch").cuda.is_available(), reason="this machine has a GPU")
def test_cuda_without_a_gpu_is_one_line(translated, tmp_path, capsys):
    one_line_error(capsys, main(["translate", "--pretrained", "--target", "allegro", "--obs", str(translated / "obs.npz"),
                                 "--out", str(tmp_path / "t.npz"), "--device", "cuda"]), "no CUDA device")


@pytest.mark.parametrize("override, key", [("train.vae.lr=nan", "lr"), ("bridge.sigma=inf", "sigma"),
                                           ("data.device=tpu", "tpu"), ("train.bridge.device=tpu", "tpu")])
def test_bad_numbers_and_devices_in_the_config(override, key, capsys):
    one_line_error(capsys, main(["config", "--set", override]), key)


def _observation(path: Path, **change) -> Path:
    from g2g.method.pretrained import pretrained_config

    cfg = pretrained_config("human", "allegro")
    n_h, n_o = cfg.loader.observation.hand_points, cfg.loader.observation.object_points
    data = {"hand_points": np.zeros((2, n_h, 3), np.float32), "object_points": np.zeros((n_o, 3), np.float32),
            "source_hand": np.array("human")}
    data.update(change)
    np.savez(path, **data)
    return path


@pytest.mark.parametrize("change, want", [
    ({"hand_points": np.zeros((0, 1, 3), np.float32)}, None),
    ({"hand_points": np.array(["a", "b"])}, "numeric"),
])
def test_bad_observations_are_one_line(tmp_path, capsys, change, want):
    if want is None:  # zero grasps of the right point count
        from g2g.method.pretrained import pretrained_config

        n_h = pretrained_config("human", "allegro").loader.observation.hand_points
        change, want = {"hand_points": np.zeros((0, n_h, 3), np.float32)}, "no grasps"
    obs = _observation(tmp_path / "obs.npz", **change)
    one_line_error(capsys, main(["translate", "--pretrained", "--target", "allegro", "--obs", str(obs),
                                 "--out", str(tmp_path / "t.npz")]), want)
    assert not (tmp_path / "t.npz").exists()


def test_too_many_samples_is_one_line(tmp_path, capsys):
    obs = _observation(tmp_path / "obs.npz")
    one_line_error(capsys, main(["translate", "--pretrained", "--target", "allegro", "--obs", str(obs),
                                 "--out", str(tmp_path / "t.npz"), "--samples", "100000000000"]), "--samples")


def test_observe_nan_grasp_and_unknown_object_are_one_line(tmp_path, capsys):
    from g2g.data.storage import GraspRecordSet, save_grasps

    g = np.zeros((4, 29), np.float32)
    g[:, 3] = g[:, 7] = 1.0  # identity rotation (rot6d)
    g[2, 0] = np.nan
    for oid, row, want in (("box_000", "2", "NaN"), ("no_such_object", "0", "no_such_object")):
        path = tmp_path / f"{oid}.npz"
        save_grasps(path, GraspRecordSet(hand="human", object_id=oid, g=g, success=np.ones(4, bool)))
        one_line_error(capsys, main(["data", "observe", "--hand", "human", "--grasps", str(path), "--rows", row,
                                     "--out", str(tmp_path / "o.npz"), *OBJ]), want)
    assert not (tmp_path / "o.npz").exists()


def test_eval_target_hand_must_be_the_files_hand(translated, capsys, tmp_path):
    one_line_error(capsys, main(["eval", "--grasps", str(translated / "tr.npz"), "--target-hand", "shadow",
                                 "--out", str(tmp_path / "e"), *OBJ]), "'shadow'")


def test_a_full_stdout_is_one_line():
    if not Path("/dev/full").exists():
        pytest.skip("no /dev/full")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    with open("/dev/full", "w") as full:
        proc = subprocess.run([sys.executable, "-m", "g2g", "list"], stdout=full, stderr=subprocess.PIPE, text=True,
                              env=env, timeout=120)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "No space left" in proc.stderr


# ----------------------------------------------------------------------------- 6. no longer accepted silently


def test_nan_offset_in_a_hand_spec_is_refused(tmp_path, capsys):
    from test_bad_input import copy_spec

    spec = copy_spec(tmp_path, "allegro_nan")
    text = spec.read_text()
    i = text.index("offset = [") + len("offset = [")
    spec.write_text(text[:i] + "nan, " + text[text.index(",", i) + 1:])
    one_line_error(capsys, main(["hands", "check", str(spec)]), "finite")


def test_data_show_refuses_a_wrong_hand_or_column_count(tmp_path, capsys):
    from g2g.data.storage import GraspRecordSet, save_grasps

    g = np.zeros((3, 25), np.float32)
    wrong_cols = tmp_path / "grasps" / "human" / "box_000.npz"  # human needs 29 columns
    save_grasps(wrong_cols, GraspRecordSet(hand="human", object_id="box_000", g=g, success=np.ones(3, bool)))
    one_line_error(capsys, main(["data", "show", str(wrong_cols)]), "needs (N, 29)")
    misplaced = tmp_path / "grasps" / "shadow" / "box_000.npz"
    save_grasps(misplaced, GraspRecordSet(hand="allegro", object_id="box_000", g=g, success=np.ones(3, bool)))
    one_line_error(capsys, main(["data", "show", str(misplaced)]), "grasps/shadow/")
    one_line_error(capsys, main(["data", "show", str(misplaced), "--hand", "shadow"]), "--hand 'shadow'")


def test_physics_test_refuses_another_hands_file(tmp_path, capsys):
    path = tmp_path / "g.npz"
    np.savez(path, g=np.zeros((2, 25), np.float32), object_id=np.array("box_000"), hand=np.array("shadow"))
    one_line_error(capsys, main(["physics", "test", "--hand", "allegro", "--grasps", str(path)]),
                   "grasps of hand 'shadow'")


@pytest.mark.parametrize("rows, want", [("10:100", "has 12 rows"), ("", "expected START:END"), ("3,40", "has 12 rows")])
def test_observe_rows_outside_the_file(translated, tmp_path, capsys, rows, want):
    grasps = translated / "data" / "grasps" / "human" / "box_000.npz"
    one_line_error(capsys, main(["data", "observe", "--hand", "human", "--grasps", str(grasps), "--rows", rows,
                                 "--out", str(tmp_path / "o.npz"), *OBJ]), want)
    assert not (tmp_path / "o.npz").exists()


def test_rejudge_unknown_hand(translated, capsys):
    before = snapshot(translated / "data")
    one_line_error(capsys, main(["physics", "rejudge", str(translated / "data"), "--hands", "robo"]), "'robo'")
    assert snapshot(translated / "data") == before


def test_eval_oracle_without_data(translated, tmp_path, capsys):
    one_line_error(capsys, main(["eval", "--grasps", str(translated / "tr.npz"), "--oracle", "--out", str(tmp_path / "e"),
                                 "--set", f"data.root={json.dumps(str(tmp_path / 'none'))}", *OBJ]), "--oracle")
    assert not (tmp_path / "e").exists()


def test_view_refuses_a_file_that_is_no_recording(tmp_path, capsys):
    bad = tmp_path / "bad.rrd"
    bad.write_bytes(b"garbage")
    one_line_error(capsys, main(["view", str(bad), "--log-only"]), "not a Rerun recording")


# ----------------------------------------------------------------------------- 7. what is printed and written


def test_translate_physics_prints_paper_and_strict_success(translated, tmp_path, capsys, monkeypatch):
    from g2g.physics.record import PhysicsRecord

    def judged(hand, obj, g, cfg, workers=None):  # six pushes passed, but 33 mm deep in the object
        return [PhysicsRecord(success=True, reason="ok", strict_success=False, penetration=0.033) for _ in range(len(g))]

    monkeypatch.setattr("g2g.physics.judging.judge", judged)
    assert main(["translate", "--pretrained", "--target", "allegro", "--obs", str(translated / "obs.npz"),
                 "--out", str(tmp_path / "t.npz"), "--physics", "--device", "cpu"]) == 0
    out = capsys.readouterr().out
    assert "3/3 passed the six-push test" in out and "0/3 strictly" in out and "33.0 mm" in out


def test_physics_test_and_eval_write_nothing_into_the_data_root(translated, tmp_path, capsys, monkeypatch):
    from g2g.physics.record import PhysicsRecord

    monkeypatch.setattr("g2g.physics.runner.run_physics_tests",
                        lambda hand, jobs, cfg, *workers: [[PhysicsRecord(success=True, reason="ok") for _ in g] for _, g in jobs])
    monkeypatch.chdir(tmp_path)
    root = translated / "data"
    before = snapshot(root)
    assert main(["physics", "test", "--hand", "human", "--grasps", str(root / "grasps/human/box_000.npz"), *OBJ]) == 0
    assert snapshot(root) == before
    assert (tmp_path / "box_000.physics.jsonl").exists() and (tmp_path / "box_000.physics.config.toml").exists()
    assert main(["eval", "--grasps", str(root / "grasps/allegro/box_000.npz"), "--source-grasps",
                 str(root / "grasps/human/box_000.npz"), "--no-oracle", *OBJ]) == 0
    assert snapshot(root) == before and (tmp_path / "box_000.eval" / "metrics.json").exists()


def test_g2g_run_out_keeps_its_dataset_inside_and_the_stage_ids(tmp_path):
    from g2g.experiments.runner import plan_sweep, run_sweep
    from g2g.experiments.sweep import parse_sweep

    sweep = parse_sweep(ROOT / "conf" / "quickstart.toml", smoke=True)
    runs = sweep.only(["naive"])
    seen: dict[str, str] = {}

    def fake(kind):
        def stage(cfg, stage_dir, inputs):
            seen.setdefault(kind, cfg.data.root)
            return {"root": cfg.data.root, "translations": str(stage_dir), "metrics": {}}
        return stage

    stages = {k: fake(k) for k in ("data", "fit_baseline", "translate", "eval", "oracle")}
    out = tmp_path / "X"
    outcome = run_sweep(sweep, runs, out, stages=stages, log=lambda s: None, data_base=out)
    assert outcome.ok
    assert Path(seen["data"]) == out / "data" / "g2g-smoke"
    ids_in_x = {n.id for p in plan_sweep(sweep, runs, out) for n in p.nodes}
    ids_elsewhere = {n.id for p in plan_sweep(sweep, runs, tmp_path / "Y") for n in p.nodes}
    assert ids_in_x == ids_elsewhere == {p.name for p in (out / "stages").iterdir()}


def test_g2g_run_passes_its_out_folder_as_the_data_base(tmp_path, monkeypatch):
    import g2g.experiments.runner as runner

    got = {}

    def fake_run_sweep(sweep, runs, root, workers=1, data_base=None, **kw):
        got.update(root=root, data_base=data_base)
        return runner.SweepOutcome()

    monkeypatch.setattr(runner, "run_sweep", fake_run_sweep)
    assert main(["run", str(ROOT / "conf" / "quickstart.toml"), "--smoke", "--out", str(tmp_path / "X")]) == 1
    assert got == {"root": tmp_path / "X", "data_base": tmp_path / "X"}


def test_resumed_training_logs_the_uninterrupted_metrics(tmp_path, terminal_sigint):
    """Stopped between two log lines (log_every 4, SIGINT in step 6): the window summed before the stop is in the
    checkpoint, so the step-8 line averages steps 5-8 as the uninterrupted run's does."""
    import signal

    from g2g.train.config import TrainerConfig
    from g2g.train.trainer import Trainer, TrainingInterrupted
    from test_train_resume import CFG, _module

    cfg = dict(CFG, log_every=4)
    Trainer(TrainerConfig(**cfg), tmp_path / "ref").fit(_module())
    with pytest.raises(TrainingInterrupted):
        Trainer(TrainerConfig(**cfg), tmp_path / "run").fit(_module({6: [signal.SIGINT]}))
    Trainer(TrainerConfig(**cfg), tmp_path / "run").fit(_module())

    def lines(run):
        return [{k: v for k, v in json.loads(line).items() if k not in ("time", "steps_per_s")}
                for line in (tmp_path / run / "metrics.jsonl").read_text().splitlines()]

    assert lines("run") == lines("ref")


# ----------------------------------------------------------------------------- config: spec paths


def test_relative_spec_path_resolves_from_the_config_folder(tmp_path, monkeypatch, capsys):
    from test_bad_input import copy_spec

    conf = tmp_path / "conf"
    copy_spec(conf, "allegro_rel")
    (conf / "exp.toml").write_text('[target_hand]\nname = "allegro_rel"\nspec_path = "allegro_rel.toml"\n')
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    assert main(["config", "-c", "../conf/exp.toml"]) == 0
    out = capsys.readouterr().out
    assert f'spec_path = "{conf / "allegro_rel.toml"}"' in out


def test_spec_path_of_another_hand_than_the_name_is_an_error(tmp_path, capsys):
    spec = ROOT / "g2g" / "hands" / "specs" / "shadow.toml"
    conf = tmp_path / "exp.toml"
    conf.write_text(f'[target_hand]\nname = "allegro"\nspec_path = "{spec}"\n')
    err = one_line_error(capsys, main(["config", "-c", str(conf)]), "'shadow'")
    assert "'allegro'" in err


def test_data_synth_and_hands_init_check_their_output_first(tmp_path, capsys, monkeypatch):
    """`data synth --out FILE` and `hands init --out FOLDER` stop in one line before any work (issue 33, item 4)."""
    import g2g.data.cli as data_cli
    import g2g.hands.init as hands_init

    def no_work(*args, **kwargs):
        raise AssertionError("the work ran before the output path was checked")

    monkeypatch.setattr(data_cli, "synth_command", no_work)
    monkeypatch.setattr(hands_init, "write_draft", no_work)
    existing_file, existing_dir = tmp_path / "exists.txt", tmp_path / "exists"
    existing_file.write_text("keep me")
    existing_dir.mkdir()
    one_line_error(capsys, main(["data", "synth", "--out", str(existing_file)]), "is a file; expected a folder")
    urdf = Path(__file__).resolve().parent / "fixtures" / "hands" / "mimic_hand.urdf"
    one_line_error(capsys, main(["hands", "init", str(urdf), "--out", str(existing_dir)]), "is a folder")
    assert existing_file.read_text() == "keep me" and not any(existing_dir.iterdir())


def test_bench_checks_its_output_first(tmp_path, capsys, monkeypatch):
    def no_work(*args, **kwargs):
        raise AssertionError("the benchmark ran before the output path was checked")

    monkeypatch.setattr("g2g.bench.run_benchmark", no_work)
    (tmp_path / "d").mkdir()
    one_line_error(capsys, main(["bench", "iou6", "--out", str(tmp_path / "d")]), "is a folder")
