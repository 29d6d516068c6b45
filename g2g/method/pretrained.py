"""Pretrained checkpoints: a compact package of exactly what ``g2g translate --pretrained`` needs.

A trained run keeps optimiser state, EMA shadows and copies of the frozen VAEs and object encoder in
every checkpoint; inference needs one set of weights. ``g2g pretrained export --run RUN`` writes, into
the package folder (``g2g/pretrained/`` by default; ``$G2G_PRETRAINED`` or ``--dir`` elsewhere)::

    index.json                      (source, target) pair -> the files below, sizes, the export's check
    bridge-{src}-{tgt}.pt/.toml     the bridge nets (EMA) and latent standardisers; the run's resolved config
    vae-{hand}-{digest}.pt/.toml    one VAE per hand (EMA), shared by every pair that was trained on it
    objects-{digest}.pt             the object encoder (EMA), shared likewise
    probe-{src}-{tgt}.npz           held-out source grasps (test objects of the run's set) for the physics check

Components are named by a digest of their stored weights, so two pairs trained on the same VAE (one
sweep shares the stage) store it once, and pairs trained on different ones keep both, never a
mismatched copy. Matrices (>= FP16_MIN_NUMEL entries) are stored in float16, everything else in
float32; inference upcasts them to float32. The export translates a probe with the run's own
translator and with the package and records the largest difference; above FP16_TOLERANCE it keeps the
pair in float32 instead. Files no pair refers to are removed.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import shutil
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from g2g import registry
from g2g.atomic import atomic_path, atomic_write_text
from g2g.config import load_config, save_config
from g2g.data.observe import observe
from g2g.data.storage import grasp_path
from g2g.eval.evaluate import evaluation_objects, select_source_grasps
from g2g.experiment import ExperimentConfig
from g2g.geometry import matrix_to_rot6d
from g2g.method.coupling import LatentStandardiser
from g2g.method.runs import (
    TrainedParts, build_hand, input_dirs, load_latent_stage, make_bridge_nets, make_vae, read_run_config,
    read_stage_meta, read_summary,
)
from g2g.method.select import select_candidates
from g2g.method.translators import translator_from_parts
from g2g.models.object_encoder import ObjectEncoder
from g2g.objects import load_object_set, object_set_from_table, object_set_table
from g2g.translator import TranslationQuery


FORMAT = 1
ENV = "G2G_PRETRAINED"
BUDGET_MB = 30.0
"""The package's size limit (issue 14: the VAEs of 3 hands, 3 bridges and the object encoder)."""
FP16_TOLERANCE = 1e-3
"""Largest |g_package - g_run| (m for the wrist position, rad for joints, unitless for rot6d) allowed in float16."""
FP16_MIN_NUMEL = 256
"""Tensors with fewer entries (biases, norms, standardisers, grasp statistics) stay float32."""
REGENERATE = "g2g pretrained build sweeps/pretrained.toml (docs/METHOD.md, 'Pretrained checkpoints')"


class PretrainedError(ValueError):
    """A missing or unusable pretrained package or pair; one line naming it and what exists."""


def package_dir(folder: str | os.PathLike | None = None) -> Path:
    """The package folder: ``folder``, else ``$G2G_PRETRAINED``, else ``g2g/pretrained/`` beside the code."""
    if folder:
        return Path(folder)
    if os.environ.get(ENV):
        return Path(os.environ[ENV])
    return Path(__file__).resolve().parent.parent / "pretrained"


def pair_key(source: str, target: str) -> str:
    return f"{source}->{target}"


def read_index(folder: str | os.PathLike | None = None) -> dict[str, Any]:
    """index.json of the package (an empty index when there is none)."""
    path = package_dir(folder) / "index.json"
    if not path.exists():
        return {"format": FORMAT, "pairs": {}}
    try:
        index = json.loads(path.read_text())
    except ValueError as err:
        raise PretrainedError(f"{path}: not readable JSON ({err}); regenerate it: {REGENERATE}") from None
    if not isinstance(index, dict) or index.get("format") != FORMAT or not isinstance(index.get("pairs"), dict):
        fmt = index.get("format") if isinstance(index, dict) else None
        raise PretrainedError(f"{path}: package format {fmt!r}, this g2g reads {FORMAT}; regenerate: {REGENERATE}")
    for key, entry in index["pairs"].items():
        _check_entry(path, key, entry)
    return index


_FILE_KEYS = ("bridge", "encoder", "source_vae", "target_vae", "probe")


def _check_entry(path: Path, key: str, entry: Any) -> None:
    """Every file an index entry names is a plain file name inside the package: a crafted index.json must not
    reach outside it (``../``, an absolute path) when the files are read, or pruned."""
    if not isinstance(entry, dict):
        raise PretrainedError(f"{path}: pair {key!r} is not a table; regenerate: {REGENERATE}")
    for field in _FILE_KEYS:
        name = entry.get(field)
        if not name and field == "probe":  # a pair without a probe
            continue
        if not isinstance(name, str) or not name or name in (".", "..") or "/" in name or "\\" in name \
                or Path(name).name != name or Path(name).is_absolute():
            raise PretrainedError(f"{path}: pair {key!r}: {field} {name!r} is not a file name inside the package "
                                  f"(no folders, no '..'); regenerate: {REGENERATE}")


def available_pairs(folder: str | os.PathLike | None = None) -> list[tuple[str, str]]:
    return [tuple(k.split("->", 1)) for k in sorted(read_index(folder)["pairs"])]  # type: ignore[misc]


def resolve(source: str, target: str, folder: str | os.PathLike | None = None) -> dict[str, Any]:
    """The index entry of the (source, target) pair; PretrainedError listing the pairs there are."""
    root = package_dir(folder)
    pairs = read_index(root)["pairs"]
    entry = pairs.get(pair_key(source, target))
    if entry is None:
        have = ", ".join(k.replace("->", " -> ") for k in sorted(pairs)) or "none"
        raise PretrainedError(f"no pretrained model for {source} -> {target} in {root}; available: {have} "
                              f"(make one: {REGENERATE})")
    missing = [f for f in _files_of(entry) if not (root / f).exists()]
    if missing:
        raise PretrainedError(f"pretrained {source} -> {target} in {root}: missing {', '.join(missing)}; regenerate: {REGENERATE}")
    return entry


def _files_of(entry: dict[str, Any]) -> list[str]:
    files = [entry["bridge"] + ".pt", entry["bridge"] + ".toml", entry["encoder"] + ".pt"]
    for role in ("source_vae", "target_vae"):
        files += [entry[role] + ".pt", entry[role] + ".toml"]
    return files + ([entry["probe"]] if entry.get("probe") else [])


# ----------------------------------------------------------------------------- tensors


def _pack(state: dict[str, torch.Tensor], fp16: bool) -> dict[str, torch.Tensor]:
    out = {}
    for k, v in state.items():
        v = v.detach().cpu()
        if fp16 and v.is_floating_point() and v.numel() >= FP16_MIN_NUMEL:
            v = v.to(torch.float16)
        elif v.is_floating_point():
            v = v.to(torch.float32)
        out[k] = v.contiguous().clone()
    return out


def _digest(state: dict[str, torch.Tensor]) -> str:
    h = hashlib.sha256()
    for k in sorted(state):
        v = state[k]
        h.update(f"{k}|{v.dtype}|{tuple(v.shape)}|".encode())
        h.update(v.numpy().tobytes())
    return h.hexdigest()[:10]


def _unpack(state: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    return {k: v.float() if v.is_floating_point() else v for k, v in state.items()}


def _save(path: Path, payload: dict[str, Any]) -> None:
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)


def _load(path: Path, kind: str) -> dict[str, Any]:
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # noqa: BLE001 - a damaged file is one line
        raise PretrainedError(f"{path}: not a readable g2g {kind} file ({type(err).__name__}); regenerate: {REGENERATE}") from None
    if not isinstance(payload, dict) or payload.get("kind") != kind or payload.get("format") != FORMAT:
        raise PretrainedError(f"{path}: not a g2g {kind} file of format {FORMAT}; regenerate: {REGENERATE}")
    return payload


# ----------------------------------------------------------------------------- loading


_KEPT: dict[tuple, Any] | None = None
"""Loaded pairs and configs kept in memory, or None (the default: a command loads what it uses once)."""


def keep_loaded(on: bool = True) -> None:
    """Keep loaded pairs in memory across calls, for a long-lived process (``g2g serve``) whose calls repeat.

    Entries are keyed by their files' (mtime, size), so a package rewritten on disk is loaded again."""
    global _KEPT
    _KEPT = {} if on else None


def _stamp(*paths: Path) -> tuple:
    return tuple((str(p), st.st_mtime_ns, st.st_size) for p, st in ((p, p.stat()) for p in paths))


def _kept(key: tuple, make: Callable[[], Any]) -> Any:
    if _KEPT is None:
        return make()
    if key not in _KEPT:
        if len(_KEPT) >= 8:  # a few pairs and devices; beyond that, start again
            _KEPT.clear()
        _KEPT[key] = make()
    return _KEPT[key]


def load_parts(source: str, target: str, folder: str | os.PathLike | None = None,
               device: Any = "cpu") -> TrainedParts:
    """What :func:`g2g.method.translators.translator_from_parts` needs, from the package (float32, eval mode)."""
    root = package_dir(folder)
    entry = resolve(source, target, root)
    return _kept(("parts", source, target, str(device), _stamp(*(root / f for f in _files_of(entry)))),
                 lambda: _load_parts(root, entry, device))


def _load_parts(root: Path, entry: dict[str, Any], device: Any) -> TrainedParts:
    cfg = load_config(ExperimentConfig, root / (entry["bridge"] + ".toml"))
    bridge = _load(root / (entry["bridge"] + ".pt"), "bridge")
    vaes = {}
    for role in ("source", "target"):
        stem = entry[f"{role}_vae"]
        payload = _load(root / (stem + ".pt"), "vae")
        vcfg = load_config(ExperimentConfig, root / (stem + ".toml"))
        hand = build_hand(vcfg.source_hand if payload["role"] == "source" else vcfg.target_hand)
        vae = make_vae(vcfg, hand)
        vae.load_state_dict(_unpack(payload["state"]))
        vaes[role] = (vae.to(device).eval(), hand)
    enc_payload = _load(root / (entry["encoder"] + ".pt"), "objects")
    encoder = ObjectEncoder(cfg.object_encoder)
    encoder.load_state_dict(_unpack(enc_payload["state"]))
    meta = bridge["meta"]
    nets = make_bridge_nets(cfg, meta["object_global_dim"], meta["object_local_dim"])
    nets.load_state_dict(_unpack(bridge["nets"]))
    stds = {}
    for r in ("src_std", "tgt_std"):
        std = LatentStandardiser(cfg.vae.latent_dim)
        std.load_state_dict(_unpack(bridge[r]))
        stds[r] = std.to(device)
    return TrainedParts(stage="bridge", cfg=cfg, nets=nets.to(device).eval(), src_vae=vaes["source"][0],
                        tgt_vae=vaes["target"][0], src_hand=vaes["source"][1], tgt_hand=vaes["target"][1],
                        src_std=stds["src_std"], tgt_std=stds["tgt_std"], encoder=encoder.to(device).eval(), entry=entry)


def load_pretrained(source: str, target: str, folder: str | os.PathLike | None = None, device: Any = "cpu",
                    steps: int | None = None) -> Any:
    """The pretrained (source, target) bridge as a :class:`g2g.translator.Translator`."""
    return translator_from_parts(load_parts(source, target, folder, device), device, steps=steps)


def pretrained_config(source: str, target: str, folder: str | os.PathLike | None = None) -> Any:
    """The resolved ExperimentConfig the pair was trained with (observation settings, sampler, physics)."""
    root = package_dir(folder)
    path = root / (resolve(source, target, root)["bridge"] + ".toml")
    return _kept(("config", _stamp(path)), lambda: load_config(ExperimentConfig, path))


# ----------------------------------------------------------------------------- export


def find_bridge_run(run: str | os.PathLike) -> tuple[Path, Path]:
    """(bridge stage folder, folder whose config.toml is the run's) from a stage folder, an output_dir
    holding bridge/, or a sweep run folder (stages.json -> fit)."""
    run = Path(run)
    stages = run / "stages.json"
    if stages.exists() and not (run / "stage.json").exists():
        fit = json.loads(stages.read_text()).get("fit")
        if not fit or not (Path(fit["dir"]) / "stage.json").exists():
            raise PretrainedError(f"--run {run}: its fit stage has not run (stages.json 'fit'); finish the sweep first")
        return Path(fit["dir"]), run
    for folder in (run, run / "bridge"):
        if (folder / "stage.json").exists():
            return folder, folder
    raise PretrainedError(f"--run {run}: no trained bridge there (expected {run}/stage.json, {run}/bridge/stage.json "
                          "or a sweep run's stages.json)")


def _registered_hand(hand_cfg: Any, where: str) -> str:
    name = hand_cfg.name
    if getattr(hand_cfg, "spec_path", "") or name not in registry.names("hand"):
        raise PretrainedError(f"{where}: hand {getattr(hand_cfg, 'spec_path', '') or name!r} is not a registered hand; "
                              "pretrained packages hold registered hands only")
    return name


def probe_observations(hand: Any, n: int = 4, seed: int = 0) -> torch.Tensor:
    """``n`` grasps of ``hand``: the palm 6-9 cm from the object centre facing it, joints mid-range (a fixed probe)."""
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    t = d * rng.uniform(0.06, 0.09, size=(n, 1))
    z = -d
    a = np.cross(z, rng.normal(size=(n, 3)))
    y = a / np.linalg.norm(a, axis=1, keepdims=True)
    R = torch.as_tensor(np.stack([np.cross(y, z), y, z], -1))
    lo, hi = hand.joint_limits[:, 0].numpy(), hand.joint_limits[:, 1].numpy()
    q = lo + (hi - lo) * rng.uniform(0.3, 0.6, size=(n, len(lo)))
    return torch.as_tensor(np.concatenate([t, matrix_to_rot6d(R).numpy(), q], 1), dtype=torch.float32)


def compare_translators(a: Any, b: Any, cfg: ExperimentConfig, seed: int = 0, samples: int = 2) -> float:
    """max |g_a - g_b| over probe grasps of the source hand on two procedural objects, both sampled with ``seed``."""
    objects = load_object_set("procedural", count=12)
    worst = 0.0
    for k, oid in enumerate(("box_000", "mug_000")):
        obj = objects.get(oid)
        g = probe_observations(a.source_hand, 4, seed=k)
        obs = observe(a.source_hand, obj, g, cfg.loader.observation, seed=k)
        outs = [tr.translate(TranslationQuery(oid, obj, obs, g), num_samples=samples,
                             generator=torch.Generator().manual_seed(seed)).g for tr in (a, b)]
        worst = max(worst, float((outs[0] - outs[1]).abs().max()))
    return worst


def _write_probe(path: Path, cfg: ExperimentConfig, data_root: Path, objects: int, grasps: int) -> dict[str, Any] | None:
    """Held-out source grasps for the package's physics check: the eval selection on the test split."""
    if not (data_root / "manifest.json").exists():
        return None
    ecfg = dataclasses.replace(cfg.eval, split="test", max_objects=int(objects), source_grasps=int(grasps),
                               source_success_only=True)
    objset = load_object_set(cfg.objects)
    g_all, ids = [], []
    for oid in evaluation_objects(objset, dataclasses.replace(ecfg, max_objects=0)):
        if len(set(ids)) >= int(objects):
            break
        if not grasp_path(data_root, cfg.source_hand.name, oid).exists():
            continue  # this hand has no grasps of that object in the data
        g, _ = select_source_grasps(ecfg, data_root, cfg.source_hand.name, oid)
        if len(g) == 0:
            continue
        g_all.append(np.asarray(g, np.float32))
        ids += [oid] * len(g)
    if not ids:
        return None
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, g=np.concatenate(g_all), object_id=np.array(ids), source_hand=np.array(cfg.source_hand.name),
                     object_set=np.array(json.dumps(object_set_table(cfg.objects))))
    return {"objects": len(set(ids)), "grasps": len(ids)}


def _portable(path: str | os.PathLike) -> str:
    """A run's path for the index: relative to the working directory when inside it (no machine paths in the package)."""
    p = Path(path).resolve()
    try:
        return str(p.relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(p)


def export_run(run: str | os.PathLike, folder: str | os.PathLike | None = None, note: str = "", fp32: bool = False,
               data_root: str | os.PathLike | None = None, probe_objects: int = 8, probe_grasps: int = 8,
               tolerance: float = FP16_TOLERANCE, log: Callable[[str], None] = print) -> dict[str, Any]:
    """Export the bridge of ``run`` into the package folder; returns its index entry (also printed via ``log``)."""
    stage, run_folder = find_bridge_run(run)
    summary = read_summary(stage)  # also: a finished stage
    meta = read_stage_meta(stage)
    if meta.get("stage") != "bridge":
        raise PretrainedError(f"--run {run}: a {meta.get('stage')} run; pretrained packages hold bridges")
    stage_cfg = read_run_config(stage)
    cfg = load_config(ExperimentConfig, run_folder / "config.toml")  # the run's sampler (a sweep row's)
    cfg = dataclasses.replace(cfg, data=dataclasses.replace(cfg.data, root=stage_cfg.data.root))
    src = _registered_hand(cfg.source_hand, f"--run {run} [source_hand]")
    tgt = _registered_hand(cfg.target_hand, f"--run {run} [target_hand]")
    root = package_dir(folder)
    root.mkdir(parents=True, exist_ok=True)
    parts = load_latent_stage(stage, "cpu")
    reference = translator_from_parts(parts, "cpu", sampler_cfg=cfg.bridge.sampler)
    dirs = input_dirs(stage)
    vae_cfgs = {r: dirs[r] / "config.toml" for r in ("source", "target")}
    vae_roles = {r: read_stage_meta(dirs[r])["role"] for r in ("source", "target")}
    bridge_stem = f"bridge-{src}-{tgt}"
    key = pair_key(src, tgt)

    def write(half: bool) -> dict[str, Any]:
        entry: dict[str, Any] = {"source": src, "target": tgt, "bridge": bridge_stem, "fp16": half}
        for role, vae, hand in (("source", parts.src_vae, src), ("target", parts.tgt_vae, tgt)):
            state = _pack(vae.state_dict(), half)
            stem = f"vae-{hand}-{_digest(state)}"
            _save(root / (stem + ".pt"), {"format": FORMAT, "kind": "vae", "hand": hand, "role": vae_roles[role], "state": state})
            shutil.copyfile(vae_cfgs[role], root / (stem + ".toml"))
            entry[f"{role}_vae"] = stem
        state = _pack(parts.encoder.state_dict(), half)
        entry["encoder"] = f"objects-{_digest(state)}"
        _save(root / (entry["encoder"] + ".pt"), {"format": FORMAT, "kind": "objects", "state": state})
        _save(root / (bridge_stem + ".pt"), {
            "format": FORMAT, "kind": "bridge", "nets": _pack(parts.nets.state_dict(), half),
            "src_std": _pack(parts.src_std.state_dict(), False), "tgt_std": _pack(parts.tgt_std.state_dict(), False),
            "meta": {"object_global_dim": int(meta["object_global_dim"]), "object_local_dim": int(meta["object_local_dim"])}})
        save_config(cfg, root / (bridge_stem + ".toml"))
        return entry

    index = read_index(root)
    old = index["pairs"].get(key)
    entry = write(not fp32)
    index["pairs"][key] = entry  # resolve() needs it in the index to load the files just written
    _write_index(root, index)
    diff = compare_translators(reference, load_pretrained(src, tgt, root), cfg)
    if entry["fp16"] and diff > tolerance:
        log(f"{key}: float16 changes outputs by {diff:.3g} > {tolerance:g}; storing float32")
        entry = write(False)
        index["pairs"][key] = entry
        _write_index(root, index)
        diff = compare_translators(reference, load_pretrained(src, tgt, root), cfg)
    probe = _write_probe(root / f"probe-{src}-{tgt}.npz", cfg, Path(data_root or stage_cfg.data.root),
                         probe_objects, probe_grasps)
    entry.update({
        "probe": f"probe-{src}-{tgt}.npz" if probe else None, "probe_size": probe,
        "max_abs_diff": diff, "tolerance": tolerance, "run": _portable(run), "note": note,
        "exported": time.strftime("%Y-%m-%d %H:%M:%S"), "train_steps": summary.get("trainer", {}).get("step"),
        "params": {"bridge": _numel(parts.nets), "source_vae": _numel(parts.src_vae),
                   "target_vae": _numel(parts.tgt_vae), "encoder": _numel(parts.encoder)},
    })
    index["pairs"][key] = entry
    _write_index(root, index)
    removed = prune(root)
    if old is not None and old.get("source_vae") != entry["source_vae"]:
        log(f"{key}: the {src} VAE changed since the last export")
    shared = [k for k, e in index["pairs"].items() if k != key and
              ({e["source_vae"], e["target_vae"]} & {entry["source_vae"], entry["target_vae"]} or e["encoder"] == entry["encoder"])]
    log(f"exported {key} from {stage} -> {root}: max |dg| {diff:.2e} vs the run ({'float16' if entry['fp16'] else 'float32'}; "
        f"tolerance {tolerance:g}); probe: {probe['grasps'] if probe else 0} held-out grasps"
        + (f"; shares weights with {', '.join(shared)}" if shared else "") + (f"; removed {len(removed)} stale files" if removed else ""))
    for line in size_report(root):
        log(line)
    return entry


def _write_index(root: Path, index: dict[str, Any]) -> None:
    atomic_write_text(root / "index.json", json.dumps(index, indent=1, sort_keys=True) + "\n")


def _numel(module: torch.nn.Module) -> int:
    return int(sum(p.numel() for p in module.state_dict().values()))


_OURS = ("bridge-", "vae-", "objects-", "probe-")


def prune(folder: str | os.PathLike | None = None) -> list[str]:
    """Remove package files (bridge-/vae-/objects-/probe-*) that no pair of the index refers to."""
    root = package_dir(folder)
    used = {f for e in read_index(root)["pairs"].values() for f in _files_of(e)}
    removed = []
    for f in sorted(root.iterdir()):
        if f.is_file() and f.name.startswith(_OURS) and f.suffix in (".pt", ".toml", ".npz") and f.name not in used:
            f.unlink()
            removed.append(f.name)
    return removed


def package_bytes(folder: str | os.PathLike | None = None) -> int:
    root = package_dir(folder)
    return sum(f.stat().st_size for f in root.iterdir() if f.is_file()) if root.is_dir() else 0


def size_report(folder: str | os.PathLike | None = None) -> list[str]:
    """One line per file with its size, then the total against BUDGET_MB."""
    root = package_dir(folder)
    files = sorted(f for f in root.iterdir() if f.is_file()) if root.is_dir() else []
    lines = [f"  {f.name:<44} {f.stat().st_size / 1e6:8.3f} MB" for f in files]
    total = package_bytes(root) / 1e6
    verdict = "within" if total <= BUDGET_MB else "OVER"
    lines.append(f"  {'total':<44} {total:8.3f} MB ({verdict} the {BUDGET_MB:g} MB budget)")
    return lines


# ----------------------------------------------------------------------------- commands


def list_command(folder: str | os.PathLike | None = None, json_out: bool = False) -> int:
    """``g2g pretrained list``: the pairs, their files and sizes."""
    root = package_dir(folder)
    index = read_index(root)
    if json_out:
        print(json.dumps(index, indent=1, sort_keys=True))
        return 0
    if not index["pairs"]:
        print(f"no pretrained checkpoints in {root}; make them: {REGENERATE}")
        return 0
    for key, e in sorted(index["pairs"].items()):
        print(f"{key.replace('->', ' -> ')}: {e['bridge']} + {e['source_vae']} + {e['target_vae']} + {e['encoder']} "
              f"({'float16' if e.get('fp16') else 'float32'}, max |dg| {e.get('max_abs_diff', float('nan')):.1e}, "
              f"{e.get('train_steps')} steps){'; ' + e['note'] if e.get('note') else ''}")
    for line in size_report(root):
        print(line)
    return 0


def check_pair(source: str, target: str, folder: str | os.PathLike | None = None,
               workers: int | None = None, guidance: Any = None) -> dict[str, Any]:
    """Translate the pair's held-out probe (one judged grasp per probe grasp, unrefined, seed 0) and judge it with
    the physics test of the pair's config: {'source', 'target', 'grasps', 'success', 'strict_success'} (counts).
    ``guidance``: the GuidanceConfig to sample with (guided steps, best of K; beyond the paper); None: the pair's
    own [guidance] table (off where the package sets none: the paper's sampler)."""
    from g2g.physics import judge  # late: tests patch g2g.physics.judging.judge

    root = package_dir(folder)
    entry = resolve(source, target, root)
    if not entry.get("probe"):
        raise PretrainedError(f"{root / 'index.json'}: pair {pair_key(source, target)} has no held-out probe ('probe')")
    cfg = pretrained_config(source, target, root)
    gcfg = cfg.guidance if guidance is None else guidance
    tr = load_pretrained(source, target, root)
    tr.configure_guidance(gcfg, cfg.data)
    k = gcfg.candidates
    probe = np.load(root / entry["probe"], allow_pickle=False)
    objects = load_object_set(object_set_from_table(json.loads(str(probe["object_set"]))))
    counts = {"source": source, "target": target, "grasps": 0, "success": 0, "strict_success": 0}
    for oid in sorted(set(probe["object_id"].tolist())):
        obj = objects.get(oid)
        g = torch.as_tensor(probe["g"][probe["object_id"] == oid])
        obs = observe(tr.source_hand, obj, g, cfg.loader.observation, seed=cfg.eval.seed)
        res = tr.translate(TranslationQuery(oid, obj, obs, g), num_samples=k, generator=torch.Generator().manual_seed(0))
        if k > 1:
            res = select_candidates(res, k, tr.target_hand, obj, gcfg, cfg.data)
        records = judge(tr.target_hand, obj, res.g.reshape(-1, res.g.shape[-1]), cfg.physics, workers)
        counts["grasps"] += len(records)
        counts["success"] += sum(bool(r.success) for r in records)
        counts["strict_success"] += sum(bool(r.strict_success) for r in records)
    return counts


def check_command(source: str | None = None, target: str | None = None, folder: str | os.PathLike | None = None,
                  json_out: bool = False, workers: int | None = None, guidance_steps: int | None = None,
                  guidance_scale: float | None = None, candidates: int | None = None,
                  sdf_grid: int | None = None) -> int:
    """``g2g pretrained check``: every shipped pair's probe (or those matching --source / --target), judged with the
    pair's own sampling design ([guidance]); ``guidance_steps``, ``guidance_scale``, ``candidates`` and ``sdf_grid``
    override it."""
    overrides = {k: v for k, v in (("steps", guidance_steps), ("scale", guidance_scale), ("candidates", candidates),
                                   ("sdf_grid", sdf_grid)) if v is not None}
    pairs = [(s, t) for s, t in available_pairs(folder) if source in (None, s) and target in (None, t)]
    if not pairs:
        have = ", ".join(f"{s} -> {t}" for s, t in available_pairs(folder)) or "none"
        raise PretrainedError(f"g2g pretrained check: no pair matches --source {source} --target {target} "
                              f"(pairs: {have})")
    try:  # each pair's own design with the flags over it, all checked before any pair is judged
        designs = [dataclasses.replace(pretrained_config(s, t, folder).guidance, **overrides) for s, t in pairs]
    except ValueError as err:
        raise PretrainedError(f"g2g pretrained check: --guidance-steps / --guidance-scale / --candidates / --sdf-grid: "
                              f"{err}") from None
    for (s, t), gcfg in zip(pairs, designs):
        c = check_pair(s, t, folder, workers, gcfg)
        if json_out:
            print(json.dumps(c), flush=True)
        else:
            n = max(1, c["grasps"])
            print(f"{s} -> {t}: success {c['success']}/{c['grasps']} = {100 * c['success'] / n:.1f} %, strict "
                  f"{c['strict_success']}/{c['grasps']} = {100 * c['strict_success'] / n:.1f} %", flush=True)
    return 0
