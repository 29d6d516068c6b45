"""bench/device_sweep.sh --pack and bench/device_pack.py: the data roots a device sweep reads travel slimmed
(the successful grasps exactly, no descriptor caches), a folder that is not a data root is refused with one
line, and a return trip leaves out only the weights nothing left in the sweep reads."""

from __future__ import annotations

import os
import subprocess
import sys
import tarfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def _grasp_file(path: Path) -> None:
    from g2g.data.storage import GraspRecordSet, save_grasps

    rng = np.random.default_rng(0)
    g = rng.normal(size=(10, 25)).astype(np.float32)
    ok = np.arange(10) % 3 != 0
    save_grasps(path, GraspRecordSet(hand="allegro", object_id="box_000", g=g, success=ok, object_set="procedural",
                                     split="test", records={"strict_success": ok & (np.arange(10) > 4),
                                                            "reason": np.array(["ok"] * 10)},
                                     energy={"total": rng.normal(size=10).astype(np.float32)}))


def _pack(tmp_path: Path, *roots: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PACK_DIR": str(tmp_path / "pack")}
    return subprocess.run(["bash", str(REPO / "bench/device_sweep.sh"), "--pack", *roots], cwd=tmp_path, env=env,
                          capture_output=True, text=True)


def test_pack_keeps_grasps_and_manifest_and_drops_caches(tmp_path: Path) -> None:
    root = tmp_path / "data" / "root-a"
    (root / "grasps" / "allegro").mkdir(parents=True)
    (root / "cache" / "allegro").mkdir(parents=True)
    (root / "manifest.json").write_text("{}")
    _grasp_file(root / "grasps" / "allegro" / "box_000.npz")
    (root / "cache" / "allegro" / "box_000-gwh.pt").write_bytes(b"descriptors")
    run = _pack(tmp_path, "data/root-a")
    assert run.returncode == 0, run.stderr
    with tarfile.open(tmp_path / "pack" / "roots.tar.xz") as tar:
        names = set(tar.getnames())
    assert "data/root-a/manifest.json" in names and "data/root-a/grasps/allegro/box_000.npz" in names
    assert not any("cache" in n for n in names)


def test_pack_refuses_a_folder_without_manifest(tmp_path: Path) -> None:
    (tmp_path / "not-a-root").mkdir()
    run = _pack(tmp_path, "not-a-root")
    assert run.returncode == 2
    assert run.stderr.strip() == "device_sweep.sh --pack: not-a-root: no manifest.json (not a data root)"
    assert not (tmp_path / "pack" / "roots.tar.xz").exists()


def test_slimmed_grasp_file_keeps_what_sweeps_read(tmp_path: Path) -> None:
    sys.path.insert(0, str(REPO / "bench"))
    from device_pack import slim_grasp_file

    from g2g.data.storage import load_grasps

    path = tmp_path / "grasps" / "allegro" / "box_000.npz"
    _grasp_file(path)
    (tmp_path / "slim.npz").write_bytes(slim_grasp_file(path))
    full, slim = load_grasps(path), load_grasps(tmp_path / "slim.npz")
    assert np.array_equal(slim.success, full.success) and slim.split == full.split == "test"
    assert np.array_equal(slim.g[full.success], full.g[full.success])  # every row a sweep reads, bit for bit
    assert not slim.g[~full.success].any()
    assert set(slim.records) == {"strict_success"} and not slim.energy
    assert np.array_equal(slim.records["strict_success"], full.records["strict_success"])


def test_prunable_leaves_out_only_weights_nothing_left_reads(tmp_path: Path) -> None:
    sys.path.insert(0, str(REPO / "bench"))
    from device_pack import prunable, slimmable

    from g2g.experiments.runner import DONE, plan_sweep
    from g2g.experiments.sweep import parse_sweep

    args = [str(REPO / "sweeps/table1.toml"), "--only", "ours-pose.HA"]
    sweep = parse_sweep(args[0])
    nodes = {n.id: n for p in plan_sweep(sweep, sweep.only(["ours-pose.HA"]), tmp_path) for n in p.nodes}
    by_kind = {n.kind: i for i, n in nodes.items()}
    fit, translate = by_kind["fit_bridge"], by_kind["translate"]
    for i in nodes:
        (tmp_path / "stages" / i / "checkpoints").mkdir(parents=True)
    for i, n in nodes.items():  # everything up to the bridge done; its translation not yet
        if n.kind not in ("translate", "eval", "oracle"):
            (tmp_path / "stages" / i / DONE).write_text("{}")
    first = {p.parent.name for p in prunable(tmp_path, args)}
    assert fit not in first  # its translate stage still reads its weights
    done = {i for i in nodes if (tmp_path / "stages" / i / DONE).exists()}
    for i in first:  # brute force: every dependent of a pruned stage is done
        assert i in done and all(d in done for d in nodes if i in {c.id for c in nodes[d].inputs.values()})
    assert by_kind["vae"] not in first  # the translate stage loads the VAEs too
    for i in nodes:
        (tmp_path / "stages" / i / "checkpoints" / "last.pt").write_bytes(b"")
    slim = {p.parent.parent.name for p in slimmable(tmp_path, args)}
    assert slim == done - first and fit in slim  # done and still read: these travel inference-only
    (tmp_path / "stages" / translate / DONE).write_text("{}")
    second = {p.parent.name for p in prunable(tmp_path, args)}
    assert {fit, by_kind["vae"], by_kind["object_encoder"]} <= second and translate not in second


def test_inference_only_checkpoint_loads_the_same_weights_and_refuses_to_resume(tmp_path: Path) -> None:
    """A done stage's checkpoint slimmed for the trip back gives its readers the very tensors they loaded before
    (EMA weights), is smaller, and says so when a trainer tries to resume from it."""
    import pytest
    import torch

    sys.path.insert(0, str(REPO / "bench"))
    sys.path.insert(0, str(REPO / "tests"))
    import _train_toy
    from device_pack import inference_only

    from g2g.train.trainer import Trainer, load_weights

    run = tmp_path / "run"
    Trainer(_train_toy.script_config(10), run).fit(_train_toy.script_module())
    ckpt = run / "checkpoints" / "last.pt"
    before, size = load_weights(run, ema=True), ckpt.stat().st_size
    raw = torch.load(ckpt, weights_only=False)
    assert any(not torch.equal(raw["model"][k], raw["ema"]["shadow"][k]) for k in raw["ema"]["shadow"])  # EMA differs
    inference_only(ckpt)
    after = load_weights(run, ema=True)
    assert before.keys() == after.keys() and all(torch.equal(before[k], after[k]) for k in before)
    assert ckpt.stat().st_size < size
    with pytest.raises(ValueError, match="inference-only"):
        Trainer(_train_toy.script_config(20), run).fit(_train_toy.script_module())


def test_return_excludes_brings_small_finished_weights_back_and_leaves_big_or_partial_ones(tmp_path: Path) -> None:
    """What a return trip leaves on the GPU machine: the weights of finished stages nothing left reads only when
    they are big (a small VAE comes back, inference-only, to be checked here), numbered copies, weights over the
    per-file limit, and with NO_PARTIAL the weights of unfinished stages; each such folder carries a note."""
    import torch

    sys.path.insert(0, str(REPO / "bench"))
    sys.path.insert(0, str(REPO / "tests"))
    import _train_toy
    from device_pack import return_excludes

    from g2g.experiments.runner import DONE, plan_sweep
    from g2g.experiments.sweep import parse_sweep
    from g2g.train.trainer import Trainer

    args = [str(REPO / "sweeps/table1.toml"), "--only", "ours-pose.HA"]
    sweep = parse_sweep(args[0])
    nodes = {n.id: n for p in plan_sweep(sweep, sweep.only(["ours-pose.HA"]), tmp_path) for n in p.nodes}
    by_kind: dict[str, list[str]] = {}
    for i, n in nodes.items():
        by_kind.setdefault(n.kind, []).append(i)
    toy = tmp_path / "toy"
    Trainer(_train_toy.script_config(10), toy).fit(_train_toy.script_module())
    for i, n in nodes.items():
        if n.kind in ("vae", "object_encoder", "fit_bridge"):
            ck = tmp_path / "stages" / i / "checkpoints"
            ck.mkdir(parents=True)
            (ck / "last.pt").write_bytes((toy / "checkpoints" / "last.pt").read_bytes())
            (ck / "step_00000010.pt").write_bytes(b"copy")
        if n.kind != "eval":
            (tmp_path / "stages" / i).mkdir(parents=True, exist_ok=True)
            (tmp_path / "stages" / i / DONE).write_text("{}")  # translate done: nothing left reads the weights
    vae, bridge = by_kind["vae"][0], "fit_bridge-unfinished"  # another sweep's run, still training
    (tmp_path / "stages" / bridge / "checkpoints").mkdir(parents=True)
    (tmp_path / "stages" / bridge / "checkpoints" / "last.pt").write_bytes((toy / "checkpoints" / "last.pt").read_bytes())
    full = (tmp_path / "stages" / vae / "checkpoints" / "last.pt").stat().st_size

    kept = return_excludes(tmp_path, args, keep_pruned_mib=1.0, max_pt_mib=30.0, no_partial=False)
    assert f"stages/{vae}/checkpoints/step_*.pt" in kept and f"stages/{vae}/checkpoints/*.pt" not in kept
    slim = torch.load(tmp_path / "stages" / vae / "checkpoints" / "last.pt", weights_only=True)
    assert slim["inference_only"] and slim["optimizer"] is None  # small and finished: back, inference-only
    assert (tmp_path / "stages" / vae / "checkpoints" / "last.pt").stat().st_size < full
    assert not any(e.startswith(f"stages/{bridge}/") for e in kept)  # unfinished, NO_PARTIAL off: resumable here
    assert not torch.load(tmp_path / "stages" / bridge / "checkpoints" / "last.pt", weights_only=True).get("inference_only")
    assert not list((tmp_path / "stages").glob("*/checkpoints/LEFT_ON_DEVICE.txt"))

    left = return_excludes(tmp_path, args, keep_pruned_mib=0.0, max_pt_mib=30.0, no_partial=True)
    assert f"stages/{vae}/checkpoints/*.pt" in left and f"stages/{bridge}/checkpoints/*.pt" in left
    assert (tmp_path / "stages" / vae / "checkpoints" / "LEFT_ON_DEVICE.txt").is_file()
    assert "NO_PARTIAL" in (tmp_path / "stages" / bridge / "checkpoints" / "LEFT_ON_DEVICE.txt").read_text()

    for note in (tmp_path / "stages").glob("*/checkpoints/LEFT_ON_DEVICE.txt"):
        note.unlink()
    over = return_excludes(tmp_path, args, keep_pruned_mib=1.0, max_pt_mib=0.0, no_partial=False)
    assert f"stages/{bridge}/checkpoints/last.pt" in over  # over the per-file limit, though unfinished
    assert "MAX_PT_MIB" in (tmp_path / "stages" / bridge / "checkpoints" / "LEFT_ON_DEVICE.txt").read_text()
