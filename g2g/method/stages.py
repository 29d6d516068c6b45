"""The method's stage functions for sweeps (g2g.experiments): each trains or translates through g2g.method.runs
in the stage folder the sweep runner gives it, resuming from its own checkpoints, and returns what later
stages read. Importing this module registers them in :data:`g2g.experiments.stages.STAGES`."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from g2g import registry
from g2g.atomic import atomic_write_text
from g2g.data.loader import GraspDataset
from g2g.data.observe import observe
from g2g.eval.evaluate import ObjectTranslations, evaluation_objects, select_source_grasps, write_translations
from g2g.method.refine import refine_translation
from g2g.method.runs import build_hand, read_summary, train_latent_stage, train_objects, train_vae
from g2g.method.select import select_candidates
from g2g.objects import load_object_set
from g2g.runtime import resolve_device
from g2g.stage_keys import STAGES
from g2g.translator import TranslationQuery

if TYPE_CHECKING:
    from g2g.experiment import ExperimentConfig


def _with_data_root(cfg: ExperimentConfig, inputs: dict[str, dict[str, Any]], role: str) -> Any:
    root = inputs.get(role, {}).get("root")
    return dataclasses.replace(cfg, data=dataclasses.replace(cfg.data, root=root)) if root else cfg


def vae_stage(cfg: ExperimentConfig, stage_dir: Path, inputs: dict[str, dict[str, Any]]) -> dict[str, Any]:
    role = "source" if inputs["stage"]["role"] == "vae_source" else "target"
    cfg = _with_data_root(cfg, inputs, "data")
    summary = train_vae(cfg, role, Path(stage_dir))
    return {"vae_dir": str(stage_dir), "hand": summary["hand"], "val": summary.get("val", {})}


def vae_eval_stage(cfg: ExperimentConfig, stage_dir: Path, inputs: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Table 6: held-out reconstruction error of the target hand's VAE (from its EMA weights)."""
    val = read_summary(inputs["vae"]["vae_dir"]).get("val", {})
    n = int(val.get("n", 0))
    metrics = {"vae_param_l2": {"value": val.get("param_l2", float("nan")),
                                "stderr": val.get("param_l2_se", float("nan")), "unit": "", "n": n},
               **{f"vae_{k}": {"value": v, "unit": "", "n": n} for k, v in val.items()
                  if k not in ("param_l2", "param_l2_se", "n")}}
    atomic_write_text(Path(stage_dir) / "metrics.json", json.dumps({"metrics": metrics}, indent=1) + "\n")
    return {"metrics": metrics}


def object_encoder_stage(cfg: ExperimentConfig, stage_dir: Path, inputs: dict[str, dict[str, Any]]) -> dict[str, Any]:
    if cfg.object_encoder.pretrain == "joint":
        return {"objects_dir": None}
    train_objects(cfg, Path(stage_dir))
    return {"objects_dir": str(stage_dir)}


def _fit(kind: str, cfg: ExperimentConfig, stage_dir: Path, inputs: dict[str, dict[str, Any]]) -> dict[str, Any]:
    cfg = _with_data_root(cfg, inputs, "data_source")
    vae_dirs = {"source": Path(inputs["vae_source"]["vae_dir"]), "target": Path(inputs["vae_target"]["vae_dir"])}
    objects_dir = inputs["object_encoder"].get("objects_dir")
    train_latent_stage(cfg, kind, Path(stage_dir), vae_dirs, Path(objects_dir) if objects_dir else None)
    return {"model_dir": str(stage_dir)}


def fit_bridge_stage(cfg: ExperimentConfig, stage_dir: Path, inputs: dict[str, dict[str, Any]]) -> dict[str, Any]:
    return _fit("bridge", cfg, stage_dir, inputs)


def fit_diffusion_stage(cfg: ExperimentConfig, stage_dir: Path, inputs: dict[str, dict[str, Any]]) -> dict[str, Any]:
    return _fit("diffusion", cfg, stage_dir, inputs)


def fit_baseline_stage(cfg: ExperimentConfig, stage_dir: Path, inputs: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Baselines that learn (crossdex) fit here; the others have nothing to fit."""
    return {"baseline": cfg.baseline.name, "fit_dir": str(stage_dir)}


def make_translator(cfg: ExperimentConfig, inputs: dict[str, dict[str, Any]]) -> Any:
    """The run's translator: the trained bridge/diffusion of the fit stage, or the configured baseline."""
    from g2g.method.translators import load_translator  # late: tests patch g2g.method.translators.load_translator

    if cfg.method in ("bridge", "diffusion"):
        steps = cfg.bridge.sampler.steps if cfg.method == "bridge" else cfg.diffusion.steps
        device = resolve_device(getattr(cfg.train, cfg.method).device)  # where it trained: the GPU when there is one
        return load_translator(inputs["fit"]["model_dir"], device, steps=steps, sampler_cfg=cfg.bridge.sampler
                               if cfg.method == "bridge" else None)
    tr = registry.build("baseline", cfg.baseline, source_hand=build_hand(cfg.source_hand),
                        target_hand=build_hand(cfg.target_hand))
    if getattr(tr, "learns", False):
        root = inputs["data_source"]["root"]
        tr.fit(GraspDataset(root, tr.source_hand.name, tr.target_hand.name, "train", cfg.loader), inputs["fit"]["fit_dir"])
    return tr


def translate_stage(cfg: ExperimentConfig, stage_dir: Path, inputs: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Translate the evaluation split's selected source grasps; one translations file per object."""
    tr = make_translator(cfg, inputs)
    if cfg.guidance.steps > 0:  # beyond the paper: physics-guided sampling (g2g.method.guidance)
        if cfg.method != "bridge":
            raise ValueError(f"guidance.steps = {cfg.guidance.steps} guides the bridge's sampler; method is {cfg.method!r}")
        tr.configure_guidance(cfg.guidance, cfg.data)
    objects = load_object_set(cfg.objects)
    root = inputs["data_source"]["root"]
    folder = Path(stage_dir) / "translations"
    ecfg = cfg.eval
    for oid in evaluation_objects(objects, ecfg):
        if (folder / f"{oid}.npz").exists():
            continue  # resumed: this object is done
        g_src, rows = select_source_grasps(ecfg, root, tr.source_hand.name, oid)
        if len(g_src) == 0:
            continue
        g, obj, device = torch.as_tensor(g_src), objects.get(oid), getattr(tr, "device", "cpu")
        obs = observe(tr.source_hand, obj, g, cfg.loader.observation, seed=ecfg.seed)
        gen = torch.Generator().manual_seed(ecfg.seed)
        k = cfg.guidance.candidates  # beyond the paper: best of k draws by contact energy (g2g.method.select)
        res = tr.translate(TranslationQuery(oid, obj, obs, g), num_samples=ecfg.samples_per_grasp * k,
                           generator=gen, trajectory=cfg.method in ("bridge", "diffusion"))
        if k > 1:
            res = select_candidates(res, k, tr.target_hand, obj, cfg.guidance, cfg.data, device)
        if cfg.refine.steps > 0:  # beyond the paper: the grasps tightened on the object (its time counts too)
            res = refine_translation(res, tr.target_hand, obj, cfg.refine, cfg.data, device)
        traj = res.trajectory.numpy() if res.trajectory is not None else None
        times = np.linspace(0.0, 1.0, traj.shape[2]) if traj is not None else None
        write_translations(folder, ObjectTranslations(oid, np.asarray(g_src), res.g.numpy(), res.seconds, rows,
                                                      trajectory=traj, bridge_t=times),
                           tr.source_hand.name, tr.target_hand.name)
    return {"translations": str(folder)}


for _kind, _fn in {"vae": vae_stage, "vae_eval": vae_eval_stage, "object_encoder": object_encoder_stage,
                   "fit_bridge": fit_bridge_stage, "fit_diffusion": fit_diffusion_stage,
                   "fit_baseline": fit_baseline_stage, "translate": translate_stage}.items():
    STAGES.setdefault(_kind, _fn)
