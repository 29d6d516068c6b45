"""Run folders of the method's stages: what each stage trains from, where it writes, and how to load it back.

Layout under ``cfg.output_dir`` (every folder holds the resolved ``config.toml`` of the run that made it,
``checkpoints/`` and ``metrics.jsonl`` from the trainer, and ``summary.json``)::

    {output_dir}/vae-{hand}/      one VAE per hand
    {output_dir}/objects/         the object encoder (autoencoder pretraining)
    {output_dir}/bridge/          v_θ, s_θ and the latent standardisers
    {output_dir}/diffusion/       the diffusion baseline

A stage given explicit input folders (sweeps share stages between rows) uses those instead.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch

from g2g import registry
from g2g.atomic import atomic_write_text
from g2g.bridge.diffusion import GaussianDiffusion
from g2g.bridge.sf2m import entropic_reg_for_sigma
from g2g.config import ConfigError, load_config, save_config, to_dict
from g2g.costs.euclidean import EuclideanCost
from g2g.data.loader import GraspDataset
from g2g.experiment import ExperimentConfig
from g2g.hands import load_hand
from g2g.method.bridge_stage import BridgeModule, BridgeNets
from g2g.method.coupling import LatentStandardiser, encode_mean, target_latent
from g2g.method.diffusion_stage import DiffusionModule, EpsNet
from g2g.method.grasp_pool import HandGraspPool
from g2g.method.objects_stage import ObjectAEModule, ObjectCloudPool
from g2g.method.vae_stage import VAEModule
from g2g.models.object_encoder import ObjectAutoencoder
from g2g.models.vae import HandVAE
from g2g.objects import load_object_set
from g2g.ot import OTPlanner
from g2g.stage_keys import SPECS, config_view
from g2g.train.trainer import Trainer, checkpoint_path, load_weights, mix_seed, seeded_init

if TYPE_CHECKING:
    from g2g.hands.model import HandConfig
    from g2g.train.config import TrainerConfig
    from g2g.hands.model import HandModel
    from g2g.models.object_encoder import ObjectEncoder


class RunError(ValueError):
    """A run folder that cannot be used (missing, unfinished, for other hands); the message names it."""


@dataclasses.dataclass
class TrainedParts:
    """What a translator needs from a trained bridge or diffusion stage (a run folder or a pretrained package)."""

    stage: str
    """Which method trained the nets: ``"bridge"`` or ``"diffusion"``."""
    cfg: ExperimentConfig
    """The resolved config of the run that trained them."""
    nets: torch.nn.Module
    """The learned nets with EMA weights, in eval mode: BridgeNets (v_θ, s_θ) or the diffusion EpsNet."""
    src_vae: HandVAE
    """The frozen source-hand VAE (its encoder gives the source latents)."""
    tgt_vae: HandVAE
    """The frozen target-hand VAE (its decoder turns target latents into grasps)."""
    src_hand: HandModel
    """The source hand."""
    tgt_hand: HandModel
    """The target hand."""
    src_std: LatentStandardiser
    """Per-dimension standardiser of the source latents."""
    tgt_std: LatentStandardiser
    """Per-dimension standardiser of the target latents."""
    encoder: ObjectEncoder
    """The object encoder (pretrained, or trained jointly with the nets), in eval mode."""
    entry: dict[str, Any] | None = None
    """The pretrained package's index entry (its file stems) when loaded from a package, else None."""
    diffusion: GaussianDiffusion | None = None
    """The diffusion schedule, set by :func:`g2g.method.translators.translator_from_parts` for the diffusion stage."""


# ----------------------------------------------------------------------------- small helpers


def build_hand(hand_cfg: HandConfig, device: Any = "cpu") -> Any:
    """HandModel from a [source_hand]/[target_hand] config (a registered name or its spec_path)."""
    return load_hand(getattr(hand_cfg, "spec_path", "") or hand_cfg.name, device=device, config=hand_cfg)


def stage_dir(cfg: ExperimentConfig, stage: str, hand: str | None = None) -> Path:
    """Default folder of a stage under ``cfg.output_dir``."""
    return Path(cfg.output_dir) / (f"vae-{hand}" if stage == "vae" else stage)


def read_run_config(run_dir: str | Path) -> Any:
    """The ExperimentConfig a stage folder was made with."""
    path = Path(run_dir) / "config.toml"
    if not path.exists():
        raise RunError(f"{run_dir}: not a g2g run folder (no config.toml); train it with `g2g train ...`")
    return load_config(ExperimentConfig, path)


def read_stage_meta(run_dir: str | Path) -> dict[str, Any]:
    """A stage folder's stage.json (what it is, what it was trained from); RunError when missing or damaged."""
    path = Path(run_dir) / "stage.json"
    try:
        meta = json.loads(path.read_text())
    except FileNotFoundError:
        raise RunError(f"{run_dir}: not a trained stage folder (no stage.json); train it with `g2g train ...`") from None
    except (OSError, ValueError) as err:
        raise RunError(f"{path}: not readable JSON ({type(err).__name__}); retrain the stage, or restore the file") from None
    if not isinstance(meta, dict) or "stage" not in meta:
        raise RunError(f"{path}: not a g2g stage.json (expected a table with 'stage')")
    return meta


def write_summary(run_dir: Path, summary: dict[str, Any]) -> None:
    atomic_write_text(Path(run_dir) / "summary.json", json.dumps(summary, indent=1, default=float) + "\n")


def read_summary(run_dir: str | Path) -> dict[str, Any]:
    path = Path(run_dir) / "summary.json"
    if not path.exists():
        raise RunError(f"{run_dir}: training has not finished (no summary.json); rerun the same `g2g train` to resume")
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise RunError(f"{path}: not readable JSON ({type(err).__name__}); rerun the same `g2g train` to rewrite it") from None


def _trainer(train_cfg: TrainerConfig, run_dir: Path) -> Any:
    return Trainer(train_cfg, run_dir)


def _objects(cfg: ExperimentConfig) -> Any:
    return load_object_set(cfg.objects)


# ----------------------------------------------------------------------------- one config per stage folder

#: Trainer fields that change how a training runs, not what it trains: a resume may change them (more steps too).
_RUNTIME_KEYS = ("steps", "device", "precision", "compile", "log_every", "val_every", "ckpt_every",
                 "keep_checkpoints", "progress")
_SPEC_OF = {"vae": "vae", "objects": "object_encoder", "bridge": "fit_bridge", "diffusion": "fit_diffusion"}


def _stage_view(cfg: ExperimentConfig, stage: str, role: str | None) -> dict[str, Any]:
    """What determines a stage folder's weights, flattened to dotted keys (the sweep's stage view, without the
    data root and the run-time trainer fields)."""
    tree = to_dict(cfg)
    spec = SPECS[_SPEC_OF[stage]]
    view = config_view(tree, spec, tree.get(f"{role}_hand") if role else None)
    train_key = next((k for k in view if k.startswith("train.")), None)
    flat: dict[str, Any] = {}

    def walk(prefix: str, node: Any) -> None:
        if isinstance(node, dict) and node:
            for k, v in node.items():
                walk(f"{prefix}.{k}", v)
        else:
            flat[prefix] = node

    for key, value in view.items():
        walk(key, value)
    skip = {"data.root", *SPECS["data"].exclude, *(f"{train_key}.{k}" for k in _RUNTIME_KEYS)}
    return {k: v for k, v in flat.items() if k not in skip}


def claim_stage_dir(cfg: ExperimentConfig, stage: str, run_dir: Path, role: str | None = None) -> None:
    """Write ``cfg`` as the folder's config.toml, unless the folder already holds weights trained with a config
    that differs where it matters: then RunError ("made with a different config: ...") and nothing is touched."""
    run_dir = Path(run_dir)
    if (run_dir / "config.toml").exists() and checkpoint_path(run_dir).exists():
        try:
            old = read_run_config(run_dir)
            old_role = read_stage_meta(run_dir).get("role", role) if role else None
        except (ConfigError, OSError, ValueError) as err:
            raise RunError(f"{run_dir}: holds weights, but its config.toml or stage.json cannot be read ({err}); "
                           f"use another output_dir, or delete {run_dir} to retrain") from None
        before, now = _stage_view(old, stage, old_role), _stage_view(cfg, stage, role)
        diffs = [f"{k} {before.get(k)!r} -> {now.get(k)!r}" for k in sorted(set(before) | set(now))
                 if before.get(k) != now.get(k)]
        if diffs:
            more = f" and {len(diffs) - 3} more" if len(diffs) > 3 else ""
            raise RunError(f"{run_dir}: made with a different config: {', '.join(diffs[:3])}{more}; "
                           f"train into another output_dir, or delete {run_dir} to retrain")
    save_config(cfg, run_dir / "config.toml")


# ----------------------------------------------------------------------------- VAE


def make_vae(cfg: ExperimentConfig, hand: Any) -> torch.nn.Module:
    return HandVAE(cfg.vae, hand)


def train_vae(cfg: ExperimentConfig, role: str, run_dir: str | Path | None = None) -> dict[str, Any]:
    """Train the VAE of ``cfg.source_hand`` (role 'source') or ``cfg.target_hand`` ('target'); resumable."""
    hand_cfg = cfg.source_hand if role == "source" else cfg.target_hand
    hand = build_hand(hand_cfg)
    run_dir = Path(run_dir or stage_dir(cfg, "vae", hand.name))
    claim_stage_dir(cfg, "vae", run_dir, role)
    atomic_write_text(run_dir / "stage.json", json.dumps({"stage": "vae", "role": role, "hand": hand.name}) + "\n")
    objects = _objects(cfg)
    train = HandGraspPool(cfg.data.root, hand, objects, "train")
    try:
        val = HandGraspPool(cfg.data.root, hand, objects, "test")
    except Exception:
        val = None
    g_all = torch.as_tensor(train.all_g())

    with seeded_init(cfg.train.vae.seed):
        vae = HandVAE(cfg.vae, hand, g_mean=g_all.mean(0), g_std=g_all.std(0))
    module = VAEModule(vae, train, val, cfg.loader.observation, cfg.train.vae_batch_size, seed=cfg.seed,
                       rotate=cfg.train.vae_rotate, synth_cfg=cfg.data)
    start = time.time()
    result = _trainer(cfg.train.vae, run_dir).fit(module)
    summary = {"stage": "vae", "hand": hand.name, "train_grasps": len(train), "val_grasps": len(val) if val else 0,
               "seconds": time.time() - start, "trainer": result}
    summary["val"] = _final_val(module, run_dir)
    write_summary(run_dir, summary)
    return summary


def _final_val(module: Any, run_dir: Path) -> dict[str, float]:
    """Validation metrics of the EMA weights (what inference uses)."""
    from g2g.train.trainer import load_weights  # late: tests replace g2g.train.trainer.load_weights

    model_state = copy.deepcopy(module.state_dict())
    module.load_state_dict(load_weights(run_dir, ema=True))
    module.eval()
    device = next(module.parameters()).device  # where the trainer left it (a GPU)
    out: dict[str, list[float]] = {}
    for b in module.val_batches():
        for k, v in module.validation_step(module.transfer_batch(b, device), -1).items():
            out.setdefault(k, []).append(float(v))
    module.load_state_dict(model_state)
    return {k: sum(v) / len(v) for k, v in out.items()}


def load_vae(run_dir: str | Path, device: Any = "cpu") -> tuple[torch.nn.Module, Any]:
    """(HandVAE with EMA weights in eval mode, its hand) from a VAE folder."""
    cfg = read_run_config(run_dir)
    meta = read_stage_meta(run_dir)
    read_summary(run_dir)
    hand_cfg = cfg.source_hand if meta["role"] == "source" else cfg.target_hand
    hand = build_hand(hand_cfg)
    vae = make_vae(cfg, hand)
    state = load_weights(run_dir, ema=True)
    vae.load_state_dict({k.removeprefix("vae."): v for k, v in state.items() if k.startswith("vae.")})
    return vae.to(device).eval(), hand


# ----------------------------------------------------------------------------- object encoder


def train_objects(cfg: ExperimentConfig, run_dir: str | Path | None = None) -> dict[str, Any]:
    """Pretrain the object encoder by autoencoding the training objects; resumable."""
    run_dir = Path(run_dir or stage_dir(cfg, "objects"))
    claim_stage_dir(cfg, "objects", run_dir)
    objects = _objects(cfg)
    n = cfg.loader.object_points
    train = ObjectCloudPool(objects, objects.train_ids(), n)
    val = ObjectCloudPool(objects, objects.test_ids(), n, variants=1) if objects.test_ids() else None
    with seeded_init(cfg.train.objects.seed):
        module = ObjectAEModule(ObjectAutoencoder(cfg.object_encoder), train, val, cfg.train.objects_batch_size, cfg.seed)
    start = time.time()
    result = _trainer(cfg.train.objects, run_dir).fit(module)
    summary = {"stage": "objects", "train_objects": len(train.ids), "seconds": time.time() - start, "trainer": result}
    summary["val"] = _final_val(module, run_dir)
    write_summary(run_dir, summary)
    return summary


def load_object_encoder(run_dir: str | Path | None, cfg: ExperimentConfig, device: Any = "cpu") -> torch.nn.Module:
    """The pretrained encoder from an objects folder (EMA weights), or a fresh one when ``run_dir`` is None."""
    ae = ObjectAutoencoder(cfg.object_encoder)
    if run_dir is not None:
        read_summary(run_dir)
        state = load_weights(run_dir, ema=True)
        ae.load_state_dict({k.removeprefix("autoencoder."): v for k, v in state.items() if k.startswith("autoencoder.")})
    return ae.encoder.to(device)


# ----------------------------------------------------------------------------- bridge / diffusion


def _stage_inputs(cfg: ExperimentConfig, vae_dirs: dict[str, Path] | None, objects_dir: Path | None) -> tuple[dict[str, Path], Path | None]:
    src, tgt = cfg.source_hand.name, cfg.target_hand.name
    vae_dirs = dict(vae_dirs or {})
    vae_dirs.setdefault("source", stage_dir(cfg, "vae", Path(src).stem))
    vae_dirs.setdefault("target", stage_dir(cfg, "vae", Path(tgt).stem))
    if objects_dir is None and cfg.object_encoder.pretrain == "autoencode":
        objects_dir = stage_dir(cfg, "objects")
    return vae_dirs, objects_dir


@dataclasses.dataclass
class LatentStageInputs:
    """What the bridge and the diffusion baseline both train from (built by :func:`_latent_module_parts`)."""

    src_vae: HandVAE
    """The frozen source-hand VAE."""
    tgt_vae: HandVAE
    """The frozen target-hand VAE."""
    src_std: LatentStandardiser
    """Source-latent standardiser, fitted on the training grasps (identity without ``standardise_latents``)."""
    tgt_std: LatentStandardiser
    """Target-latent standardiser, fitted on the training grasps (identity without ``standardise_latents``)."""
    encoder: ObjectEncoder
    """The object encoder (pretrained, or fresh for joint training)."""
    dataset: GraspDataset
    """The training (source, target) grasp pairs."""
    val_dataset: GraspDataset | None
    """The test-split pairs for validation, or None where the split cannot be loaded."""
    planner: OTPlanner
    """The minibatch OT planner that couples source and target grasps."""
    cost_label: str
    """The registered name of the OT cost (``[bridge.cost]``)."""
    latent_cost: bool
    """Whether the cost is Euclidean on latents (then the loader computes no grasp descriptors)."""
    object_global_dim: int
    """Width of the encoder's global object feature."""
    object_local_dim: int
    """Width of one local object token (centre + local feature)."""
    hands: tuple[HandModel, HandModel]
    """(source hand, target hand)."""


def _latent_module_parts(cfg: ExperimentConfig, vae_dirs: dict[str, Path], objects_dir: Path | None) -> LatentStageInputs:
    """What the bridge and the diffusion baseline both train from (frozen VAEs, encoder, datasets, planner)."""
    src_vae, src_hand = load_vae(vae_dirs["source"])
    tgt_vae, tgt_hand = load_vae(vae_dirs["target"])
    for role, hand, want in (("source", src_hand, cfg.source_hand.name), ("target", tgt_hand, cfg.target_hand.name)):
        if hand.name != Path(want).stem and hand.name != want:
            raise RunError(f"{vae_dirs[role]}: a VAE of hand {hand.name!r}, but [{role}_hand] is {want!r}")
    encoder = load_object_encoder(objects_dir, cfg)
    objects = _objects(cfg)
    ot_cfg = cfg.bridge.ot
    if cfg.bridge.ot_reg_from_sigma and ot_cfg.method == "sinkhorn":
        ot_cfg = dataclasses.replace(ot_cfg, reg=entropic_reg_for_sigma(cfg.bridge.sigma))
    planner = OTPlanner.from_config(cfg.bridge.cost, ot_cfg,
                                    generator=torch.Generator().manual_seed(cfg.seed))
    latent_cost = isinstance(planner.cost, EuclideanCost) and planner.cost.cfg.features in ("auto", "latent")
    label = registry.name_of(cfg.bridge.cost, "cost")
    loader_cfg = dataclasses.replace(cfg.loader, descriptors=not latent_cost)
    costs = {} if latent_cost else {label: planner.cost}
    hands = {src_hand.name: src_hand, tgt_hand.name: tgt_hand}
    data = GraspDataset(cfg.data.root, src_hand.name, tgt_hand.name, "train", loader_cfg, object_set=objects,
                        hands=hands, costs=costs)
    try:
        val = GraspDataset(cfg.data.root, src_hand.name, tgt_hand.name, "test", loader_cfg, object_set=objects,
                           hands=hands, costs=costs)
    except Exception:
        val = None
    # latent statistics over every training grasp of each hand
    stds = []
    for hand, vae in ((src_hand, src_vae), (tgt_hand, tgt_vae)):
        std = LatentStandardiser(cfg.vae.latent_dim)
        if cfg.bridge.standardise_latents:
            pool = HandGraspPool(cfg.data.root, hand, objects, "train")
            pts, g = pool.fixed(min(len(pool), 4096), cfg.seed, cfg.loader.observation)
            std.fit(target_latent(vae, pts, g) if hand is tgt_hand else encode_mean(vae, pts))
        stds.append(std)
    with torch.no_grad():
        probe = encoder(torch.as_tensor(objects.get(data.object_ids[0]).surface_samples(cfg.loader.object_points)[0])[None].float())
    return LatentStageInputs(src_vae=src_vae, tgt_vae=tgt_vae, src_std=stds[0], tgt_std=stds[1], encoder=encoder,
                             dataset=data, val_dataset=val, planner=planner, cost_label=label, latent_cost=latent_cost,
                             object_global_dim=int(probe.global_.shape[-1]),
                             object_local_dim=int(probe.centres.shape[-1] + probe.local.shape[-1]),
                             hands=(src_hand, tgt_hand))


def make_bridge_nets(cfg: ExperimentConfig, object_global_dim: int, object_local_dim: int) -> torch.nn.Module:
    return BridgeNets(cfg.bridge.backbone, cfg.vae.latent_dim, object_global_dim, object_local_dim,
                      cfg.loader.observation.num_anchors, cfg.bridge.shared_trunk)


def make_eps_net(cfg: ExperimentConfig, object_global_dim: int, object_local_dim: int) -> torch.nn.Module:
    return EpsNet(cfg.diffusion.backbone, cfg.vae.latent_dim, object_global_dim, object_local_dim,
                  cfg.loader.observation.num_anchors)


def train_latent_stage(cfg: ExperimentConfig, stage: str, run_dir: str | Path | None = None,
                       vae_dirs: dict[str, Path] | None = None, objects_dir: Path | None = None) -> dict[str, Any]:
    """Train the bridge (``stage='bridge'``) or the diffusion baseline (``'diffusion'``); resumable."""
    if stage not in ("bridge", "diffusion"):
        raise ValueError(f"stage must be 'bridge' or 'diffusion', got {stage!r}")
    vae_dirs, objects_dir = _stage_inputs(cfg, vae_dirs, objects_dir)
    run_dir = Path(run_dir or stage_dir(cfg, stage))
    train_cfg = cfg.train.bridge if stage == "bridge" else cfg.train.diffusion
    if (run_dir / "config.toml").exists():  # refuse a different config before the (slow) inputs are built
        claim_stage_dir(cfg, stage, run_dir)
    with seeded_init(train_cfg.seed):  # a joint object encoder is built here too
        parts = _latent_module_parts(cfg, vae_dirs, objects_dir)
    claim_stage_dir(cfg, stage, run_dir)
    atomic_write_text(run_dir / "stage.json", json.dumps({
        "stage": stage, "vae_dirs": {k: str(Path(v).resolve()) for k, v in vae_dirs.items()},
        "objects_dir": str(Path(objects_dir).resolve()) if objects_dir else None,
        "object_global_dim": parts.object_global_dim, "object_local_dim": parts.object_local_dim}) + "\n")
    common = dict(src_vae=parts.src_vae, tgt_vae=parts.tgt_vae, src_std=parts.src_std, tgt_std=parts.tgt_std,
                  encoder=parts.encoder, dataset=parts.dataset, val_dataset=parts.val_dataset,
                  planner=parts.planner, cost_label=parts.cost_label, latent_cost=parts.latent_cost,
                  sigma=cfg.bridge.sigma, objects_per_step=cfg.train.objects_per_step, seed=cfg.seed,
                  train_encoder=cfg.object_encoder.pretrain == "joint", obs_cfg=cfg.loader.observation)
    with seeded_init(mix_seed(1, train_cfg.seed)):
        if stage == "bridge":
            module = BridgeModule(nets=make_bridge_nets(cfg, parts.object_global_dim, parts.object_local_dim),
                                  **common)
        else:
            module = DiffusionModule(eps_net=make_eps_net(cfg, parts.object_global_dim, parts.object_local_dim),
                                     diffusion=GaussianDiffusion(cfg.diffusion), **common)
    start = time.time()
    result = _trainer(train_cfg, run_dir).fit(module)
    summary = {"stage": stage, "train_objects": len(parts.dataset), "seconds": time.time() - start,
               "trainer": result, "ot": parts.planner.stats.as_dict()}
    write_summary(run_dir, summary)
    return summary


def input_dirs(run_dir: str | Path) -> dict[str, Path | None]:
    """The VAE and object-encoder folders a bridge/diffusion folder was trained on (from its stage.json).

    They are recorded as absolute paths; a stage store moved to another machine or folder (a sweep's
    output root brought back from the GPU machine) keeps them as siblings of the run in the same store,
    so a recorded path that does not exist is looked up there by its name."""
    run_dir = Path(run_dir)
    meta = read_stage_meta(run_dir)

    def portable(recorded: str | None) -> Path | None:
        if recorded is None:
            return None
        path = Path(recorded)
        sibling = run_dir.parent / path.name
        return sibling if not path.exists() and sibling.exists() else path

    return {"source": portable(meta["vae_dirs"]["source"]), "target": portable(meta["vae_dirs"]["target"]),
            "objects": portable(meta.get("objects_dir"))}


def load_latent_stage(run_dir: str | Path, device: Any = "cpu") -> TrainedParts:
    """Everything inference needs from a bridge or diffusion folder: nets (EMA), VAEs, standardisers, encoder, config."""
    run_dir = Path(run_dir)
    cfg = read_run_config(run_dir)
    read_summary(run_dir)
    meta = read_stage_meta(run_dir)
    stage = meta["stage"]
    dirs = input_dirs(run_dir)
    src_vae, src_hand = load_vae(dirs["source"], device)
    tgt_vae, tgt_hand = load_vae(dirs["target"], device)
    encoder = load_object_encoder(dirs["objects"], cfg, device)
    nets = (make_bridge_nets if stage == "bridge" else make_eps_net)(cfg, meta["object_global_dim"], meta["object_local_dim"])
    state = load_weights(run_dir, ema=True)
    stds = {r: LatentStandardiser(cfg.vae.latent_dim) for r in ("src_std", "tgt_std")}
    nets.load_state_dict({k.removeprefix("nets."): v for k, v in state.items() if k.startswith("nets.")})
    for r, std in stds.items():
        std.load_state_dict({k.removeprefix(r + "."): v for k, v in state.items() if k.startswith(r + ".")})
    if cfg.object_encoder.pretrain == "joint":
        encoder.load_state_dict({k.removeprefix("encoder."): v for k, v in state.items() if k.startswith("encoder.")})
    return TrainedParts(stage=stage, cfg=cfg, nets=nets.to(device).eval(), src_vae=src_vae, tgt_vae=tgt_vae,
                        src_hand=src_hand, tgt_hand=tgt_hand, src_std=stds["src_std"].to(device),
                        tgt_std=stds["tgt_std"].to(device), encoder=encoder.to(device).eval())
