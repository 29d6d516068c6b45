"""Pretrained packages (g2g.method.pretrained): export a tiny trained run, load it through the `--pretrained`
machinery from a temporary folder, and compare with the run's own translator; an observation of a user's own
mesh (mesh_dir); weights shared between pairs; one-line errors; the build command over a sweep's run folders.
The last test checks the checkpoints committed in g2g/pretrained/ (skipped while there are none)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

import g2g
from g2g.cli import main
from g2g.config import load_config
from g2g.data.storage import GraspRecordSet, save_grasps
from g2g.method import pretrained as pt
from test_method_pipeline import fake_dataset, tiny_overrides  # tests/ is on sys.path under pytest

SMALL_BRIDGE = ["bridge.backbone.hidden=64", "bridge.backbone.blocks=2", "bridge.backbone.time_dim=32"]

# Physics success (fraction of translated held-out probe grasps passing the six-push test) that each committed
# pair must reach. Measured on the committed checkpoints (trained on the tables' dataset; 8 test objects x 8
# grasps, one sample each; docs/METHOD.md): human -> allegro 36 / 64 = 56.2 %, human -> shadow 33 / 64 = 51.6 %,
# shadow -> allegro 40 / 64 = 62.5 %; the bounds leave room for floating-point differences between machines.
MIN_SUCCESS: dict[tuple[str, str], float] = {("human", "allegro"): 0.45, ("human", "shadow"): 0.40,
                                             ("shadow", "allegro"): 0.50}
REQUIRED_PAIRS = set(MIN_SUCCESS)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A tiny human -> allegro run (6 steps a stage) and a human -> human bridge on the same VAE and encoder."""
    from g2g.experiment import ExperimentConfig
    from g2g.method import runs

    tmp = tmp_path_factory.mktemp("pretrained")
    root, out = tmp / "data", tmp / "runs"
    fake_dataset(root)
    cfg = load_config(ExperimentConfig, None, tiny_overrides(root, out) + SMALL_BRIDGE)
    runs.train_vae(cfg, "source")
    runs.train_vae(cfg, "target")
    runs.train_objects(cfg)
    runs.train_latent_stage(cfg, "bridge")
    cfg_hh = load_config(ExperimentConfig, None, tiny_overrides(root, out) + SMALL_BRIDGE + ["target_hand.name=human"])
    runs.train_latent_stage(cfg_hh, "bridge", run_dir=out / "bridge-hh")
    return cfg, root, out


@pytest.fixture(scope="module")
def package(trained, tmp_path_factory):
    _, _, out = trained
    folder = tmp_path_factory.mktemp("pkg")
    logs: list[str] = []
    entry = pt.export_run(out, folder, log=logs.append)
    return folder, entry, logs


def _observation(cfg, root, oid, n=3, seed=1):
    from g2g.data.observe import observe
    from g2g.hands import load_hand
    from g2g.objects import load_object_set

    obj = load_object_set(cfg.objects).get(oid)
    g = torch.as_tensor(np.load(root / "grasps" / "human" / f"{oid}.npz")["g"][:n])
    return obj, g, observe(load_hand("human"), obj, g, cfg.loader.observation, seed=seed)


def test_export_keeps_only_inference_weights(trained, package):
    from g2g.method.runs import load_latent_stage

    cfg, root, out = trained
    folder, entry, logs = package
    names = sorted(p.name for p in folder.iterdir())
    assert names == sorted(["index.json", "bridge-human-allegro.pt", "bridge-human-allegro.toml", "probe-human-allegro.npz",
                            f"{entry['source_vae']}.pt", f"{entry['source_vae']}.toml", f"{entry['target_vae']}.pt",
                            f"{entry['target_vae']}.toml", f"{entry['encoder']}.pt"])
    bridge = torch.load(folder / "bridge-human-allegro.pt", weights_only=True)
    assert set(bridge) == {"format", "kind", "nets", "src_std", "tgt_std", "meta"}  # no optimiser, EMA or copies
    nets = load_latent_stage(out / "bridge").nets.state_dict()
    assert set(bridge["nets"]) == set(nets)
    for k, v in bridge["nets"].items():
        want = torch.float16 if v.numel() >= pt.FP16_MIN_NUMEL and nets[k].is_floating_point() else nets[k].dtype
        assert v.dtype == want, k
    run_bytes = sum((out / d / "checkpoints" / "last.pt").stat().st_size for d in ("bridge", "vae-human", "vae-allegro", "objects"))
    assert pt.package_bytes(folder) < 0.3 * run_bytes  # EMA only, float16, one copy of each part
    assert any("total" in line and "MB" in line for line in logs)
    assert 0 < entry["max_abs_diff"] <= pt.FP16_TOLERANCE and entry["fp16"]
    probe = np.load(folder / "probe-human-allegro.npz")
    from g2g.objects import load_object_set

    objects = load_object_set(cfg.objects)
    from g2g.hands import load_hand

    assert {objects.split(o) for o in probe["object_id"]} == {"test"} and probe["g"].shape[1] == 9 + load_hand("human").dof


def test_pretrained_translator_equals_the_run_within_fp16_tolerance(trained, package, tmp_path):
    from g2g.method.translators import load_translator
    from g2g.objects import load_object_set
    from g2g.translator import TranslationQuery

    cfg, root, out = trained
    folder, _, _ = package
    oid = load_object_set(cfg.objects).test_ids()[0]
    obj, g, obs = _observation(cfg, root, oid)

    def run(tr):
        return tr.translate(TranslationQuery(oid, obj, obs, g), num_samples=2, generator=torch.Generator().manual_seed(3)).g

    ref = run(load_translator(out / "bridge"))
    half = run(pt.load_pretrained("human", "allegro", folder))
    diff = float((half - ref).abs().max())
    assert 0 < diff <= pt.FP16_TOLERANCE, diff
    pt.export_run(out, tmp_path / "fp32", fp32=True, log=lambda s: None)  # float32: the very same outputs
    assert torch.equal(run(pt.load_pretrained("human", "allegro", tmp_path / "fp32")), ref)


def _user_mesh_grasps(tmp_path: Path) -> Path:
    """A mesh of the user's own (mesh_dir) and human grasps of it, as a dataset grasps file."""
    from g2g.hands import load_hand

    meshes = tmp_path / "my_meshes"
    meshes.mkdir()
    trimesh.creation.capsule(height=0.06, radius=0.025).export(meshes / "my_bottle.obj")
    g = pt.probe_observations(load_hand("human"), 4, seed=5).numpy()
    path = tmp_path / "my_bottle_human.npz"
    save_grasps(path, GraspRecordSet(hand="human", object_id="my_bottle", g=g, success=np.ones(4, bool), object_set="mesh_dir"))
    return meshes


def test_translate_pretrained_on_a_users_mesh(trained, package, tmp_path, monkeypatch, capsys):
    cfg, root, out = trained
    folder, _, _ = package
    meshes = _user_mesh_grasps(tmp_path)
    obs = tmp_path / "obs.npz"
    assert main(["data", "observe", "--hand", "human", "--grasps", str(tmp_path / "my_bottle_human.npz"), "--out", str(obs),
                 "--set", "objects.name=mesh_dir", "--set", f"objects.path={json.dumps(str(meshes))}",
                 "--pretrained", "--target", "allegro", "--pretrained-dir", str(folder)]) == 0
    data = np.load(obs)
    assert data["hand_points"].shape == (4, 128, 3) and json.loads(str(data["object_set"]))["name"] == "mesh_dir"
    a, b, c = tmp_path / "a.npz", tmp_path / "b.npz", tmp_path / "c.npz"
    assert main(["translate", "--pretrained", "--source", "human", "--target", "allegro", "--obs", str(obs),
                 "--out", str(a), "--pretrained-dir", str(folder), "--samples", "2", "--physics"]) == 0
    printed = capsys.readouterr().out
    assert "8 allegro grasps" in printed and "passed the six-push test" in printed  # the user's mesh reached physics
    assert main(["translate", "--run", str(out), "--obs", str(obs), "--out", str(b), "--samples", "2"]) == 0
    ga, gb = np.load(a)["g"], np.load(b)["g"]
    assert ga.shape == (4, 2, 25) and np.abs(ga - gb).max() <= pt.FP16_TOLERANCE
    monkeypatch.setenv(pt.ENV, str(folder))  # the env var instead of --pretrained-dir; the source from the file
    assert main(["translate", "--pretrained", "--target", "allegro", "--obs", str(obs), "--out", str(c), "--samples", "2"]) == 0
    assert np.array_equal(np.load(c)["g"], ga)


def test_missing_pairs_and_bad_arguments_are_one_line_exit_2(trained, package, tmp_path, capsys):
    cfg, root, out = trained
    folder, _, _ = package
    obs = tmp_path / "obs.npz"
    oid = "box_001"
    assert main(["data", "observe", "--hand", "human", "--grasps", str(root / "grasps" / "human" / f"{oid}.npz"),
                 "--rows", "0:2", "--out", str(obs), *sum((["--set", o] for o in tiny_overrides(root, out)), [])]) == 0
    capsys.readouterr()
    cases = {
        "pair": (["--pretrained", "--source", "human", "--target", "shadow", "--pretrained-dir", str(folder)],
                 "no pretrained model for human -> shadow", "available: human -> allegro"),
        "empty": (["--pretrained", "--target", "allegro", "--pretrained-dir", str(tmp_path / "none")],
                  "no pretrained model for human -> allegro", "available: none"),
        "both": (["--pretrained", "--target", "allegro", "--run", str(out)], "not both", ""),
        "neither": ([], "give --run RUN", ""),
        "target": (["--pretrained"], "--target HAND is required", ""),
        "source": (["--pretrained", "--source", "allegro", "--target", "human", "--pretrained-dir", str(folder)],
                   "allegro -> human", "available: human -> allegro"),
    }
    for name, (args, want, also) in cases.items():
        assert main(["translate", "--obs", str(obs), "--out", str(tmp_path / "x.npz"), *args]) == 2, name
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and want in err[0] and also in err[0], (name, err)
    assert not (tmp_path / "x.npz").exists()
    assert main(["pretrained", "export", "--run", str(tmp_path), "--dir", str(tmp_path / "p")]) == 2
    assert "no trained bridge there" in capsys.readouterr().err
    assert main(["pretrained", "list", "--dir", str(folder)]) == 0
    listed = capsys.readouterr().out
    assert "human -> allegro" in listed and "total" in listed and "budget" in listed


def test_pairs_share_one_vae_per_hand_and_stale_files_go(trained, tmp_path):
    _, _, out = trained
    folder = tmp_path / "pkg"
    logs: list[str] = []
    ha = pt.export_run(out, folder, log=logs.append)
    hh = pt.export_run(out / "bridge-hh", folder, log=logs.append)
    assert hh["source_vae"] == hh["target_vae"] == ha["source_vae"] and hh["encoder"] == ha["encoder"]
    assert len(list(folder.glob("vae-human-*.pt"))) == 1 and len(list(folder.glob("objects-*.pt"))) == 1
    assert "shares weights with human->allegro" in logs[-len(pt.size_report(folder)) - 1]
    assert pt.available_pairs(folder) == [("human", "allegro"), ("human", "human")]
    pt.export_run(out, folder, fp32=True, log=logs.append)  # float32 weights: a new human VAE file beside hh's
    assert len(list(folder.glob("vae-human-*.pt"))) == 2
    pt.export_run(out / "bridge-hh", folder, fp32=True, log=logs.append)  # now both use it: the float16 one goes
    assert len(list(folder.glob("vae-human-*.pt"))) == 1 and len(list(folder.glob("objects-*.pt"))) == 1
    used = {f for e in pt.read_index(folder)["pairs"].values() for f in pt._files_of(e)}
    assert {p.name for p in folder.iterdir()} == used | {"index.json"}


def test_build_exports_every_run_of_the_sweep(trained, tmp_path, monkeypatch):
    """`g2g pretrained build` runs the sweep, then exports each run folder (stages.json -> fit); the sweep is faked."""
    from g2g.experiments import runner

    _, _, out = trained

    def fake_run_sweep(sweep, runs, root, workers=1):
        for r in runs:
            folder = runner.sweep_dir(sweep, Path(root)) / r.name
            folder.mkdir(parents=True)
            shutil.copyfile(out / "bridge" / "config.toml", folder / "config.toml")
            (folder / "stages.json").write_text(json.dumps({"fit": {"id": "fit_bridge-x", "dir": str(out / "bridge"), "done": True}}))
        return runner.SweepOutcome(runs_done=[r.name for r in runs])

    monkeypatch.setattr(runner, "run_sweep", fake_run_sweep)
    sweep = Path(g2g.__file__).resolve().parent.parent / "sweeps" / "pretrained.toml"
    assert main(["pretrained", "build", str(sweep), "--smoke", "--out", str(tmp_path / "runs"),
                 "--dir", str(tmp_path / "pkg")]) == 0
    index = pt.read_index(tmp_path / "pkg")
    assert list(index["pairs"]) == ["human->allegro"] and index["pairs"]["human->allegro"]["note"] == "pretrained.toml:ours.HA"


COMMITTED = Path(g2g.__file__).resolve().parent / "pretrained"


@pytest.mark.skipif(not (COMMITTED / "index.json").exists(),
                    reason=f"no committed checkpoints in {COMMITTED} (regenerate: {pt.REGENERATE})")
def test_committed_checkpoints_translate_held_out_objects_that_pass_physics():
    from g2g.data.observe import observe
    from g2g.objects import load_object_set, object_set_from_table
    from g2g.physics import run_physics_test
    from g2g.translator import TranslationQuery

    assert pt.package_bytes(COMMITTED) <= pt.BUDGET_MB * 1e6, pt.size_report(COMMITTED)
    pairs = set(pt.available_pairs(COMMITTED))
    assert REQUIRED_PAIRS <= pairs, pairs
    assert pairs <= set(MIN_SUCCESS), f"set MIN_SUCCESS for {pairs - set(MIN_SUCCESS)} to its measured success rate"
    for source, target in sorted(pairs):
        entry = pt.resolve(source, target, COMMITTED)
        assert entry["probe"], f"{source} -> {target}: exported without held-out probe grasps"
        cfg = pt.pretrained_config(source, target, COMMITTED)
        tr = pt.load_pretrained(source, target, COMMITTED)
        probe = np.load(COMMITTED / entry["probe"])
        objects = load_object_set(object_set_from_table(json.loads(str(probe["object_set"]))))
        passed = total = 0
        for oid in sorted(set(probe["object_id"].tolist())):
            assert objects.split(oid) == "test", oid  # never seen in training
            obj = objects.get(oid)
            g = torch.as_tensor(probe["g"][probe["object_id"] == oid])
            obs = observe(tr.source_hand, obj, g, cfg.loader.observation, seed=cfg.eval.seed)
            res = tr.translate(TranslationQuery(oid, obj, obs, g), num_samples=1, generator=torch.Generator().manual_seed(0))
            out = res.g.reshape(-1, res.g.shape[-1])
            assert torch.isfinite(out).all() and bool(tr.target_hand.joints_within_limits(out.double()).all())
            records = run_physics_test(tr.target_hand, obj, out, cfg.physics)
            passed += sum(bool(r.success) for r in records)
            total += len(records)
        want = MIN_SUCCESS[(source, target)]
        assert passed / total >= want, f"{source} -> {target}: {passed}/{total} passed, want >= {want:.0%}"


def _probe_counts(folder, entry, num_samples, pick):
    """The H->A package's probe translated here (``num_samples`` draws a grasp, sampling seed 0, the probe observed
    with the pair's eval.seed), ``pick(tr, cfg, obj, draws (B, num_samples, P)) -> (N, P)`` grasps judged with the
    pair's physics test: (the counts `g2g pretrained check` reports, the probe file)."""
    from g2g.data.observe import observe
    from g2g.objects import load_object_set, object_set_from_table
    from g2g.physics import run_physics_test
    from g2g.translator import TranslationQuery

    cfg = pt.pretrained_config("human", "allegro", folder)
    tr = pt.load_pretrained("human", "allegro", folder)
    probe = np.load(folder / entry["probe"])
    objects = load_object_set(object_set_from_table(json.loads(str(probe["object_set"]))))
    counts = {"source": "human", "target": "allegro", "grasps": 0, "success": 0, "strict_success": 0}
    for oid in sorted(set(probe["object_id"].tolist())):
        obj = objects.get(oid)
        g = torch.as_tensor(probe["g"][probe["object_id"] == oid])
        obs = observe(tr.source_hand, obj, g, cfg.loader.observation, seed=cfg.eval.seed)
        res = tr.translate(TranslationQuery(oid, obj, obs, g), num_samples=num_samples,
                           generator=torch.Generator().manual_seed(0))
        recs = run_physics_test(tr.target_hand, obj, pick(tr, cfg, obj, res.g), cfg.physics, 1)
        counts["grasps"] += len(recs)
        counts["success"] += sum(r.success for r in recs)
        counts["strict_success"] += sum(r.strict_success for r in recs)
    return counts, probe


def test_pretrained_check_translates_and_judges_each_probe(trained, package):
    """`g2g pretrained check --json`: one object per pair with the probe's counts, equal to translating the probe
    here (one sample per grasp, seed 0, unrefined) and judging it with the pair's physics test; bad filters are one
    line, exit 2."""
    import subprocess
    import sys

    from g2g.method.guidance import GuidanceConfig

    folder, entry, _ = package
    r = subprocess.run([sys.executable, "-m", "g2g", "pretrained", "check", "--dir", str(folder), "--json",
                        "--source", "human", "--physics-workers", "1"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    (line,) = r.stdout.strip().splitlines()
    got = json.loads(line)
    assert set(got) == {"source", "target", "grasps", "success", "strict_success"}
    want, probe = _probe_counts(folder, entry, 1, lambda tr, cfg, obj, g: g.reshape(-1, g.shape[-1]))
    assert got == want and got["grasps"] == len(probe["g"])
    bad = subprocess.run([sys.executable, "-m", "g2g", "pretrained", "check", "--dir", str(folder), "--target", "robo"],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and "human -> allegro" in bad.stderr and "Traceback" not in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1
    # physics-guided sampling (beyond the paper) on the same probe: the same grasps judged; a bad scale is one line
    counts = pt.check_pair("human", "allegro", folder, 1, GuidanceConfig(steps=2))
    assert counts["grasps"] == got["grasps"] and set(counts) == set(got)
    bad = subprocess.run([sys.executable, "-m", "g2g", "pretrained", "check", "--dir", str(folder), "--guidance-steps",
                          "2", "--guidance-scale", "-1"], capture_output=True, text=True)
    assert bad.returncode == 2 and "scale" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1
    bad = subprocess.run([sys.executable, "-m", "g2g", "pretrained", "check", "--dir", str(folder), "--sdf-grid", "1"],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and "sdf_grid" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1


def test_pretrained_check_best_of_k_judges_the_lowest_energy_draw(trained, package):
    """`g2g pretrained check --candidates K`: per probe grasp, K draws (seed 0) and the one of lowest contact energy
    judged, energies computed here one grasp at a time; still one judged grasp a probe grasp. --candidates 0 is one
    line, exit 2."""
    import subprocess
    import sys

    from g2g.method.guidance import GuidanceConfig
    from g2g.method.object_energy import ContactEnergy

    folder, entry, _ = package
    k = 3
    got = pt.check_pair("human", "allegro", folder, 1, GuidanceConfig(candidates=k))
    not_first = 0

    def lowest(tr, cfg, obj, draws):  # (B, k, P) -> (B, P): each probe grasp's draw of lowest energy
        nonlocal not_first
        energy = ContactEnergy(tr.target_hand, cfg.data, cfg.data.w_pen, cfg.data.w_dis, cfg.guidance.num_contacts)
        picked = []
        for row in draws:  # (k, P): the k draws of one probe grasp
            e = [float(energy.terms(obj, c[None].float())["total"]) for c in row]
            picked.append(row[int(np.argmin(e))])
            not_first += int(np.argmin(e)) != 0
        return torch.stack(picked)

    want, probe = _probe_counts(folder, entry, k, lowest)
    assert got == want and got["grasps"] == len(probe["g"])
    assert not_first > 0  # the draws differ, and selection is not the first draw
    bad = subprocess.run([sys.executable, "-m", "g2g", "pretrained", "check", "--dir", str(folder), "--candidates", "0"],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and "--candidates" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1
