"""The method end to end at tiny size: VAEs -> object encoder -> bridge -> `g2g translate`, on a small fake
dataset (plausible palm-facing grasps marked successful; no physics: this tests the learning pipeline's
plumbing, resume and errors, not grasp quality — that is issue 8's measured check in docs/METHOD.md)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from g2g.config import load_config
from g2g.data.storage import GraspRecordSet, save_grasps, write_manifest

HANDS = ("human", "allegro")


def tiny_overrides(root: Path, out: Path) -> list[str]:
    return [
        f"data.root={json.dumps(str(root))}", f"output_dir={json.dumps(str(out))}",
        "objects.count=16", "loader.batch_size=8", "loader.object_points=128",
        "loader.observation.hand_points=128", "loader.observation.object_points=128",
        "vae.encoder.name=pointnet", "vae.latent_dim=16", "vae.encoder_hidden=[64]", "vae.decoder_hidden=[64]",
        "object_encoder.num_tokens=8", "object_encoder.neighbours=8",
        "bridge.backbone.name=mlp", "bridge.sampler.steps=5", "diffusion.backbone.name=mlp", "diffusion.steps=5",
        "train.vae_batch_size=16", "train.objects_batch_size=4", "train.objects_per_step=2",
        *[f"train.{s}.{k}" for s in ("vae", "objects", "bridge", "diffusion")
          for k in ("steps=6", "ckpt_every=3", "log_every=2", "progress=false", "ema_start=0", "device=\"cpu\"")],
    ]


def fake_dataset(root: Path) -> None:
    """Four objects (3 train, 1 test) x 2 hands x 12 grasps: palm 6-9 cm from the centre facing it, mid joints."""
    from g2g.geometry import matrix_to_rot6d
    from g2g.hands import load_hand
    from g2g.objects import load_object_set

    objects = load_object_set("procedural", count=16)
    ids = objects.train_ids()[:3] + objects.test_ids()[:1]
    rng = np.random.default_rng(0)
    for hname in HANDS:
        hand = load_hand(hname)
        lo, hi = hand.joint_limits[:, 0].numpy(), hand.joint_limits[:, 1].numpy()
        for oid in ids:
            n = 12
            d = rng.normal(size=(n, 3))
            d /= np.linalg.norm(d, axis=1, keepdims=True)
            t = d * rng.uniform(0.06, 0.09, size=(n, 1))
            z = -d  # palm normal toward the object
            a = np.cross(z, rng.normal(size=(n, 3)))
            y = a / np.linalg.norm(a, axis=1, keepdims=True)
            x = np.cross(y, z)
            R = torch.as_tensor(np.stack([x, y, z], -1))
            q = lo + (hi - lo) * rng.uniform(0.2, 0.6, size=(n, len(lo)))
            g = np.concatenate([t, matrix_to_rot6d(R).numpy(), q], 1).astype(np.float32)
            rs = GraspRecordSet(hand=hname, object_id=oid, g=g, success=np.ones(n, bool), object_set="procedural",
                                split=objects.split(oid))
            save_grasps(root / "grasps" / hname / f"{oid}.npz", rs)
    write_manifest(root)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    from g2g.experiment import ExperimentConfig
    from g2g.method import runs

    tmp = tmp_path_factory.mktemp("method")
    root, out = tmp / "data", tmp / "runs"
    fake_dataset(root)
    cfg = load_config(ExperimentConfig, None, tiny_overrides(root, out))
    summaries = {"vae-source": runs.train_vae(cfg, "source"), "vae-target": runs.train_vae(cfg, "target"),
                 "objects": runs.train_objects(cfg), "bridge": runs.train_latent_stage(cfg, "bridge"),
                 "diffusion": runs.train_latent_stage(cfg, "diffusion")}
    return cfg, root, out, summaries


def test_stages_write_their_folders_and_summaries(trained):
    cfg, root, out, summaries = trained
    for name in ("vae-human", "vae-allegro", "objects", "bridge", "diffusion"):
        folder = out / name
        assert (folder / "config.toml").exists() and (folder / "summary.json").exists(), name
        assert (folder / "checkpoints" / "last.pt").exists()
    assert summaries["vae-source"]["hand"] == "human" and summaries["vae-target"]["hand"] == "allegro"
    assert np.isfinite(summaries["vae-source"]["val"]["param_l2"])
    assert summaries["bridge"]["trainer"]["step"] == 6


def test_vae_validation_reports_its_grasp_count_and_standard_error(trained):
    """The held-out fit carries n and the standard error of the parameter L2 (Table 6's rows need a spread), and
    vae_eval passes them on as the metric's stderr; the reconstruction check reports them over all its grasps."""
    from g2g.method.compare import vae_reconstruction_check
    from g2g.method.stages import vae_eval_stage

    cfg, _, out, summaries = trained
    val = summaries["vae-target"]["val"]
    assert val["n"] == 12 and 0 < val["param_l2_se"] < val["param_l2"]  # the one test object's 12 grasps
    metrics = vae_eval_stage(cfg, out / "vae-eval", {"vae": {"vae_dir": str(out / "vae-allegro")}})["metrics"]
    assert metrics["vae_param_l2"]["stderr"] == val["param_l2_se"] and metrics["vae_param_l2"]["n"] == 12
    assert "vae_n" not in metrics and "vae_param_l2_se" not in metrics
    check = vae_reconstruction_check(out / "vae-allegro", per_object=3)
    assert check["grasps"] == 3 and "n" not in check and np.isfinite(check["param_l2_se"])


def test_compiled_stages_train_like_eager_ones(trained, tmp_path):
    """`train.vae.compile` / `train.bridge.compile`: the compiled VAE and the compiled bridge (on the fixture's
    eager VAEs and object encoder, so that the OT pairs are the same) log the eager fixture's losses to float
    tolerance."""
    import shutil

    from g2g.experiment import ExperimentConfig
    from g2g.method import runs

    _, root, out, _ = trained
    cfg = load_config(ExperimentConfig, None, tiny_overrides(root, tmp_path) + [
        "train.vae.compile=true", "train.bridge.compile=true"])
    runs.train_vae(cfg, "target", tmp_path / "compiled-vae")
    for name in ("vae-human", "vae-allegro", "objects"):
        shutil.copytree(out / name, tmp_path / name)
    runs.train_latent_stage(cfg, "bridge")

    def losses(folder):
        return [json.loads(line)["loss"] for line in (folder / "metrics.jsonl").read_text().splitlines()]

    assert losses(tmp_path / "compiled-vae") == pytest.approx(losses(out / "vae-allegro"), rel=1e-4)
    assert losses(tmp_path / "bridge") == pytest.approx(losses(out / "bridge"), rel=1e-4)


def test_finished_stage_resumes_without_training(trained):
    from g2g.method import runs

    cfg, _, out, _ = trained
    again = runs.train_vae(cfg, "source")
    assert again["trainer"]["steps_run"] == 0


def test_translator_outputs_valid_target_grasps(trained):
    from g2g.data.observe import observe
    from g2g.hands import load_hand
    from g2g.method.translators import load_translator
    from g2g.objects import load_object_set
    from g2g.translator import TranslationQuery

    cfg, root, out, _ = trained
    tr = load_translator(out / "bridge", steps=3)
    objects = load_object_set(cfg.objects)
    oid = objects.test_ids()[0]
    src = load_hand("human")
    g = torch.as_tensor(np.load(root / "grasps" / "human" / f"{oid}.npz")["g"][:3])
    obs = observe(src, objects.get(oid), g, cfg.loader.observation, seed=1)
    res = tr.translate(TranslationQuery(oid, objects.get(oid), obs, g), num_samples=2,
                       generator=torch.Generator().manual_seed(0), trajectory=True)
    tgt = load_hand("allegro")
    assert res.g.shape == (3, 2, 9 + tgt.dof) and torch.isfinite(res.g).all()
    assert bool(tgt.joints_within_limits(res.g.reshape(-1, res.g.shape[-1]).double()).all())
    assert res.trajectory.shape == (3, 2, 4, 9 + tgt.dof)
    assert torch.allclose(res.trajectory[:, :, -1], res.g, atol=1e-5)
    again = tr.translate(TranslationQuery(oid, objects.get(oid), obs, g), num_samples=2,
                         generator=torch.Generator().manual_seed(0))
    assert torch.equal(again.g, res.g)  # seeded

    diff = load_translator(out / "diffusion", steps=3)
    dres = diff.translate(TranslationQuery(oid, objects.get(oid), obs, g), num_samples=2,
                          generator=torch.Generator().manual_seed(0), trajectory=True)
    assert dres.g.shape == (3, 2, 9 + tgt.dof) and dres.trajectory.shape == (3, 2, 4, 9 + tgt.dof)
    assert bool(tgt.joints_within_limits(dres.g.reshape(-1, dres.g.shape[-1]).double()).all())


def test_a_moved_stage_store_still_loads(trained, tmp_path):
    """A run folder brought back from another machine records its VAE and encoder folders by absolute paths
    that do not exist here; they are found beside it in the moved store, with the same weights."""
    import shutil

    from g2g.method.runs import input_dirs, load_latent_stage

    _, _, out, _ = trained
    moved = tmp_path / "elsewhere"
    shutil.copytree(out, moved)
    meta = json.loads((moved / "bridge" / "stage.json").read_text())
    meta["vae_dirs"] = {r: f"/nonexistent/machine/{Path(d).name}" for r, d in meta["vae_dirs"].items()}
    meta["objects_dir"] = f"/nonexistent/machine/{Path(meta['objects_dir']).name}"
    (moved / "bridge" / "stage.json").write_text(json.dumps(meta))
    dirs = input_dirs(moved / "bridge")
    assert dirs == {"source": moved / "vae-human", "target": moved / "vae-allegro", "objects": moved / "objects"}
    here, there = load_latent_stage(out / "bridge"), load_latent_stage(moved / "bridge")
    for key in ("src_vae", "tgt_vae", "nets", "encoder"):
        a, b = getattr(here, key).state_dict(), getattr(there, key).state_dict()
        assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a), key
    (moved / "vae-human").rename(moved / "gone")  # neither recorded nor sibling: the recorded path is kept
    assert input_dirs(moved / "bridge")["source"] == Path("/nonexistent/machine/vae-human")


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "g2g", *args], capture_output=True, text=True, timeout=300)


def test_translate_cli_and_its_one_line_errors(trained, tmp_path):
    cfg, root, out, _ = trained
    from g2g.objects import load_object_set

    oid = load_object_set(cfg.objects).test_ids()[0]
    obs = tmp_path / "obs.npz"
    over = sum((["--set", o] for o in tiny_overrides(root, out)), [])
    r = _cli("data", "observe", "--hand", "human", "--grasps", str(root / "grasps" / "human" / f"{oid}.npz"),
             "--rows", "0:4", "--out", str(obs), *over)
    assert r.returncode == 0, r.stderr
    res = tmp_path / "res.npz"
    rrd = tmp_path / "bridge.rrd"
    r = _cli("translate", "--run", str(out), "--obs", str(obs), "--out", str(res), "--samples", "3", "--steps", "4",
             "--rerun", str(rrd))
    assert r.returncode == 0, r.stderr
    assert np.load(res)["g"].shape == (4, 3, 25) and "ms per grasp" in r.stdout
    from g2g.viz.rerun_log import read_rrd_summary

    entities = read_rrd_summary(rrd)
    assert any("object" in e for e in entities) and any("source" in e for e in entities)
    assert max(len(v["steps"]) for v in entities.values()) == 5  # the 4-step trajectory: bridge_t = 0..4
    refined = tmp_path / "refined.npz"  # the same draw, then tightened on the object: other grasps, same shape
    r = _cli("translate", "--run", str(out), "--obs", str(obs), "--out", str(refined), "--samples", "3", "--steps", "4",
             "--refine-steps", "3")
    assert r.returncode == 0, r.stderr
    g0, g1 = np.load(res)["g"], np.load(refined)["g"]
    assert g1.shape == g0.shape and np.isfinite(g1).all() and not np.allclose(g1, g0)
    r = _cli("translate", "--run", str(out), "--obs", str(obs), "--out", str(tmp_path / "x.npz"), "--refine-steps", "-1")
    assert r.returncode == 2 and "--refine-steps must be >= 0" in r.stderr and "Traceback" not in r.stderr

    data = dict(np.load(obs))
    bad_cases = {
        "points": {**data, "hand_points": data["hand_points"][:, :50]},
        "nan": {**data, "hand_points": np.where(np.arange(3) == 0, np.nan, data["hand_points"])},
        "hand": {**data, "source_hand": np.array("shadw")},
        "other": {**data, "source_hand": np.array("allegro")},
        "shape": {**data, "hand_points": data["hand_points"][..., :2]},
    }
    expect = {"points": "hand points per grasp", "nan": "NaN", "hand": "unknown source_hand", "other": "translates from",
              "shape": "hand_points must be"}
    for name, arrays in bad_cases.items():
        path = tmp_path / f"bad_{name}.npz"
        np.savez(path, **arrays)
        r = _cli("translate", "--run", str(out), "--obs", str(path), "--out", str(tmp_path / "x.npz"))
        assert r.returncode == 2, (name, r.stderr)
        assert expect[name] in r.stderr and "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    r = _cli("translate", "--run", str(tmp_path), "--obs", str(obs), "--out", str(tmp_path / "x.npz"))
    assert r.returncode == 2 and "no trained bridge" in r.stderr
    assert not (tmp_path / "x.npz").exists()


def test_rotated_grasps_are_the_rotated_scene():
    """rotate_grasps agrees with rotating the posed hand's points (FK of the turned grasp = turned FK)."""
    from g2g.hands import load_hand
    from g2g.method.grasp_pool import random_rotations, rotate_grasps

    hand = load_hand("allegro")
    g = hand.canonical_g(hand.open_joints())[None].float().repeat(3, 1)
    g[:, :3] = torch.tensor([[0.05, 0.0, 0.02], [0.0, -0.07, 0.0], [0.01, 0.02, 0.08]])
    R = random_rotations(3, np.random.default_rng(0))
    turned = hand.surface_points(rotate_grasps(g, R))
    expected = hand.surface_points(g) @ R.transpose(1, 2)
    assert torch.allclose(turned, expected, atol=1e-5)
    assert torch.allclose(R @ R.transpose(1, 2), torch.eye(3).expand(3, 3, 3), atol=1e-5)


def test_every_stage_trains_under_bf16_autocast(tmp_path):
    """A GPU run trains under bf16 autocast (precision 'auto' on CUDA); the same path on the CPU: the VAE's FK mesh
    loss (pytorch-kinematics writes float tensors), the object encoder, the bridge and diffusion all train, and
    the hand's FK inside autocast gives the full-precision vertices (it failed on the GPU machine before)."""
    from g2g.experiment import ExperimentConfig
    from g2g.hands import load_hand
    from g2g.method import runs

    root, out = tmp_path / "data", tmp_path / "runs"
    fake_dataset(root)
    bf16 = [f"train.{s}.precision=\"bf16\"" for s in ("vae", "objects", "bridge", "diffusion")]
    cfg = load_config(ExperimentConfig, None, tiny_overrides(root, out) + bf16)
    for summary in (runs.train_vae(cfg, "source"), runs.train_vae(cfg, "target"), runs.train_objects(cfg),
                    runs.train_latent_stage(cfg, "bridge"), runs.train_latent_stage(cfg, "diffusion")):
        t = summary["trainer"]
        assert t["step"] == 6 and t["precision"] == "bf16" and np.isfinite(t["metrics"]["loss"])
    hand = load_hand("allegro")
    g = torch.zeros(3, 9 + hand.dof)
    g[:, 2], g[:, 3], g[:, 7] = 0.1, 1.0, 1.0
    with torch.autocast("cpu", dtype=torch.bfloat16):
        inside = hand.mesh_vertices(g.bfloat16())
    assert inside.dtype == torch.float32
    assert torch.equal(inside, hand.mesh_vertices(g.bfloat16().float()))


def test_final_validation_runs_on_the_module_device():
    """The EMA validation after training moves each batch to where the module is (a GPU), as training does."""
    from g2g.method.runs import _final_val

    class Probe(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.w = torch.nn.Parameter(torch.ones(1))
            self.moved = 0

        def val_batches(self):
            return [torch.zeros(2)]

        def transfer_batch(self, batch, device):
            self.moved += 1
            assert device == self.w.device
            return batch + 1

        def validation_step(self, batch, step):
            return {"seen": float(batch.sum())}

    probe = Probe()
    import g2g.train.trainer as trainer

    original = trainer.load_weights
    trainer.load_weights = lambda run_dir, ema=True: dict(probe.state_dict())
    try:
        assert _final_val(probe, Path(".")) == {"seen": 2.0} and probe.moved == 1
    finally:
        trainer.load_weights = original


def test_a_vae_batch_observed_on_the_training_device_is_the_cpu_draw(tmp_path):
    """The VAE's training batch leaves the FK to the training step (on a GPU there): the same grasps and the very
    points the CPU draw gives, from the same random stream, with and without the random rotations."""
    from g2g.data.config import ObservationConfig
    from g2g.hands import load_hand
    from g2g.method.grasp_pool import HandGraspPool, SurfaceDraw
    from g2g.objects import load_object_set

    root = tmp_path / "data"
    fake_dataset(root)
    hand = load_hand("allegro")
    pool = HandGraspPool(root, hand, load_object_set("procedural", count=16), "train")
    obs = ObservationConfig(hand_points=64)
    for rotate in (False, True):
        points, g = pool.draw(20, np.random.default_rng(3), obs, rotate=rotate)
        draw = pool.draw_unobserved(20, np.random.default_rng(3), obs, rotate=rotate)
        assert isinstance(draw, SurfaceDraw) and torch.equal(draw.g, g)
        assert torch.equal(draw.observe(hand.cpu_copy(torch.float32)), points)
    with pytest.raises(ValueError, match="kind = 'surface'"):
        pool.draw_unobserved(4, np.random.default_rng(0), ObservationConfig(kind="depth"))


def test_the_object_heads_draw_leaves_the_fk_to_the_training_device(tmp_path):
    """The object-aware head's grasps of one object come unobserved for surface observations (their FK then runs
    where the head trains): each observed point is one of that grasp's posed surface points, no two alike."""
    from g2g.data.config import ObservationConfig
    from g2g.hands import load_hand
    from g2g.method.grasp_pool import HandGraspPool, SurfaceDraw
    from g2g.objects import load_object_set

    root = tmp_path / "data"
    fake_dataset(root)
    hand = load_hand("allegro")
    pool = HandGraspPool(root, hand, load_object_set("procedural", count=16), "train")
    oid, draw, g = pool.draw_object(6, np.random.default_rng(2), ObservationConfig(hand_points=64))
    assert isinstance(draw, SurfaceDraw) and torch.equal(draw.g, g)
    assert any(torch.equal(g[0], torch.as_tensor(r).float()) for r in pool.g[oid])  # grasps of that object
    points = draw.observe(hand)
    surf = hand.surface_points(g).float()
    for b in range(len(g)):
        d = torch.cdist(points[b], surf[b])
        assert float(d.min(1).values.max()) < 2e-4 and len(torch.unique(d.argmin(1))) == 64
    oid, pts, g = pool.draw_object(3, np.random.default_rng(2), ObservationConfig(kind="depth"))
    assert isinstance(pts, torch.Tensor) and pts.shape[0] == 3  # a depth view needs the object: observed here


def test_the_translate_stage_samples_on_the_fit_stages_training_device(trained, monkeypatch):
    """The sweep's translate stage loads the model where it trained (``train.<method>.device``), not always on
    the CPU: on the GPU machine a mid-size U-ViT sampled on contended CPU threads did not finish in a call."""
    import dataclasses

    from g2g.method import stages, translators

    cfg, _, out, _ = trained
    seen = []
    real = translators.load_translator
    monkeypatch.setattr(translators, "load_translator", lambda d, device, **kw: seen.append(device) or real(d, device, **kw))
    for method in ("bridge", "diffusion"):
        run_cfg = dataclasses.replace(cfg, method=method)
        tr = stages.make_translator(run_cfg, {"fit": {"model_dir": str(out / method)}})
        assert tr.device == torch.device("cpu") and seen[-1] == torch.device("cpu")
    if not torch.cuda.is_available():  # asked for a GPU it does not have: the device error, not a silent CPU run
        gpu = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, bridge=dataclasses.replace(cfg.train.bridge, device="cuda")))
        with pytest.raises(ValueError, match="no CUDA device"):
            stages.make_translator(dataclasses.replace(gpu, method="bridge"), {"fit": {"model_dir": str(out / "bridge")}})
