"""Command functions of ``g2g train`` and ``g2g translate`` (g2g/cli.py parses and calls these).

Observation files (what ``g2g translate --obs`` reads; ``g2g data observe`` writes them from a dataset), npz:

    hand_points    (B, Nh, 3) or (Nh, 3) float   source-hand points, object frame (metres)
    object_points  (No, 3) or (B, No, 3) float   object points, same frame
    source_hand    str                           the observed hand's registered name
    object_id      str, optional                 the object's id (needed for --physics and --rerun)
    object_set     str, optional                 JSON table of the object set holding object_id (``g2g data
                                                 observe`` writes it; without it the run's own set is used)
    source_g       (B, 9 + dof), optional        the source grasps, when known (for viewers and baselines)

Nh and No must be the model's ``loader.observation.hand_points`` / ``object_points`` (``g2g data observe
--pretrained --target T`` uses those of a pretrained pair).

What ``g2g translate --out`` writes, npz: ``g`` (B, K, 9 + dof) target grasps, ``hand`` (the target hand),
``source_hand``, ``object_id``, ``seconds`` and, when the observation has them, ``source_g``: ``g2g eval
--grasps``, ``physics test``, ``refine`` and ``view`` read it as it is.
"""

from __future__ import annotations

import dataclasses
import json
import os
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from g2g import registry
from g2g.atomic import atomic_path, atomic_write_text
from g2g.config import ConfigError
from g2g.data.observe import Observation, contact_anchors, observe
from g2g.data.storage import load_grasps
from g2g.eval.evaluate import ObjectTranslations, write_translations
from g2g.hands import load_hand
from g2g.method import runs
from g2g.method.pretrained import load_pretrained, pretrained_config
from g2g.method.refine import refine_translation
from g2g.method.select import select_candidates
from g2g.method.runs import read_run_config
from g2g.method.translators import BridgeTranslator
from g2g.objects import ObjectSetError, load_object_set, object_set_from_table, object_set_table
from g2g.runtime import resolve_device
from g2g.translator import TranslationQuery
from g2g.viz.rerun_log import log_translations

if TYPE_CHECKING:
    from g2g.experiment import ExperimentConfig

STAGES = ("vae", "objects", "bridge", "diffusion")
MAX_GRASPS = 1_000_000
SMALL_CPU_BATCH = 64
"""At most this many target grasps on the CPU are translated on one torch thread (unless OMP_NUM_THREADS is set):
the nets are then too small for intra-op threads to pay, and on a loaded machine the threads spin against other
processes (issue 33: 260-2800 ms a grasp at load 7-11 with two threads, 41-48 ms with one)."""
"""Most target grasps one ``g2g translate`` makes (B x --samples): beyond it the sampler's arrays outgrow memory."""


class TranslateError(ValueError):
    """Bad input to ``g2g translate``; one line naming the file, key or argument."""


def train_command(cfg: ExperimentConfig, stage: str, role: str = "both") -> int:
    """Train one stage (resuming a finished or interrupted one); print its summary."""
    if stage == "vae":
        roles = ["source", "target"] if role == "both" else [role]
        for r in roles:
            s = runs.train_vae(cfg, r)
            val = s.get("val", {})
            print(f"vae {s['hand']}: {s['train_grasps']} train grasps, {s['seconds']:.0f} s; held-out "
                  + ", ".join(f"{k} {v:.4g}" for k, v in val.items()))
        return 0
    if stage == "objects":
        s = runs.train_objects(cfg)
        print(f"objects: {s['train_objects']} objects, {s['seconds']:.0f} s; held-out "
              + ", ".join(f"{k} {v:.4g}" for k, v in s.get("val", {}).items()))
        return 0
    s = runs.train_latent_stage(cfg, stage)
    print(f"{stage}: {s['train_objects']} train objects, {s['seconds']:.0f} s -> {runs.stage_dir(cfg, stage)}")
    return 0


def find_stage_dir(run: str | Path) -> Path:
    """A bridge/diffusion folder from RUN (that folder itself, or an output_dir holding bridge/)."""
    run = Path(run)
    if (run / "stage.json").exists():
        return run
    for name in ("bridge", "diffusion"):
        if (run / name / "stage.json").exists():
            return run / name
    raise TranslateError(f"--run {run}: no trained bridge or diffusion model there (expected {run}/bridge/stage.json)")


def read_observation(path: str | Path, cfg: ExperimentConfig, source_hand: str) -> dict[str, Any]:
    """Load and check an observation file against the run's expectations."""
    path = Path(path)
    if not path.exists():
        raise TranslateError(f"--obs {path}: file not found")
    try:
        data = dict(np.load(path, allow_pickle=False))
    except Exception as err:  # not an npz, or pickled content
        raise TranslateError(f"--obs {path}: not a readable .npz observation file ({type(err).__name__})") from None
    for key in ("hand_points", "object_points", "source_hand"):
        if key not in data:
            hint = " (a grasp file: make an observation of it with `g2g data observe`)" if "g" in data else ""
            raise TranslateError(f"--obs {path}: missing key {key!r}; an observation holds hand_points, object_points, "
                                 f"source_hand, object_id, this file {', '.join(sorted(data))}{hint}")
    for key in ("hand_points", "object_points"):
        if not np.issubdtype(data[key].dtype, np.number):
            raise TranslateError(f"--obs {path}: key {key!r} must be a numeric array, got {data[key].dtype}")
    hp = np.asarray(data["hand_points"], np.float32)
    op = np.asarray(data["object_points"], np.float32)
    hp = hp[None] if hp.ndim == 2 else hp
    op = op[None] if op.ndim == 2 else op
    want_h, want_o = cfg.loader.observation.hand_points, cfg.loader.observation.object_points
    if hp.ndim != 3 or hp.shape[-1] != 3:
        raise TranslateError(f"--obs {path}: hand_points must be (B, {want_h}, 3) or ({want_h}, 3), got {tuple(data['hand_points'].shape)}")
    if op.ndim != 3 or op.shape[-1] != 3 or op.shape[0] not in (1, hp.shape[0]):
        raise TranslateError(f"--obs {path}: object_points must be ({want_o}, 3) or (B, {want_o}, 3), got {tuple(data['object_points'].shape)}")
    if hp.shape[0] == 0:
        raise TranslateError(f"--obs {path}: hand_points holds no grasps (shape {tuple(hp.shape)}); expected at least one")
    if hp.shape[1] != want_h:
        raise TranslateError(f"--obs {path}: {hp.shape[1]} hand points per grasp, the run was trained on {want_h}")
    if op.shape[1] != want_o:
        raise TranslateError(f"--obs {path}: {op.shape[1]} object points, the run was trained on {want_o}")
    if not (np.isfinite(hp).all() and np.isfinite(op).all()):
        raise TranslateError(f"--obs {path}: hand_points or object_points contain NaN or infinite values")
    hand = str(data["source_hand"])

    if hand not in registry.names("hand"):
        raise TranslateError(f"--obs {path}: unknown source_hand {hand!r}{registry.suggest(hand, registry.names('hand'))}")
    if hand != source_hand:
        raise TranslateError(f"--obs {path}: observes hand {hand!r}, but the run translates from {source_hand!r}")
    out = {"hand_points": torch.as_tensor(hp), "object_points": torch.as_tensor(op), "source_hand": hand,
           "object_id": str(data["object_id"]) if "object_id" in data else "", "object_set": None}
    if "object_set" in data:
        try:
            out["object_set"] = object_set_from_table(json.loads(str(data["object_set"])), f"--obs {path} object_set")
        except (ValueError, ConfigError) as err:
            raise TranslateError(f"--obs {path}: unusable object_set ({err})") from None
    if "source_g" in data:
        sg = data["source_g"]
        if not np.issubdtype(sg.dtype, np.number) or sg.ndim != 2 or sg.shape[0] != hp.shape[0]:
            raise TranslateError(f"--obs {path}: key 'source_g' must be ({hp.shape[0]}, param_dim) numbers, got {sg.dtype} {sg.shape}")
        out["source_g"] = torch.as_tensor(np.asarray(sg, np.float32))
    return out


def translate_command(run: str | Path | None, obs_path: str | Path, out: str | Path, samples: int = 1,
                      steps: int | None = None, physics: bool = False, device: str = "auto", seed: int = 0,
                      rerun: str | Path | None = None, pretrained: tuple[str | None, str] | None = None,
                      pretrained_dir: str | Path | None = None, refine_steps: int = 0,
                      guidance_steps: int | None = None, candidates: int | None = None,
                      select_contacts: int | None = None, sdf_grid: int | None = None) -> int:
    """Translate the grasps of an observation file; write (B, K, 9 + dof) target grasps and, optionally, physics.

    The model is a trained run folder (``run``) or a pretrained pair ``(source or None, target)`` (source
    None: the observation's hand) from the package in ``pretrained_dir`` (default: g2g/pretrained/).
    ``guidance_steps`` / ``candidates`` None: a pretrained pair's own sampling design (its [guidance] table);
    for a run folder, off (0 / 1): its stage's config is shared by every sampling variant of a sweep.
    """
    if samples < 1:
        raise TranslateError(f"--samples must be >= 1, got {samples}")
    if steps is not None and steps < 1:
        raise TranslateError(f"--steps must be >= 1, got {steps}")
    if refine_steps < 0:
        raise TranslateError(f"--refine-steps must be >= 0, got {refine_steps}")
    if guidance_steps is not None and guidance_steps < 0:
        raise TranslateError(f"--guidance-steps must be >= 0, got {guidance_steps}")
    if candidates is not None and candidates < 1:
        raise TranslateError(f"--candidates must be >= 1, got {candidates}")
    if select_contacts is not None and select_contacts < 1:
        raise TranslateError(f"--select-contacts must be >= 1, got {select_contacts}")
    if sdf_grid is not None and (sdf_grid < 0 or sdf_grid == 1):
        raise TranslateError(f"--sdf-grid must be 0 (the exact SDF) or >= 2, got {sdf_grid}")
    if (run is None) == (pretrained is None):
        raise TranslateError("give either --run RUN or --pretrained --target HAND")
    dev = resolve_device(device)
    if pretrained is not None:
        source = pretrained[0] or _observed_hand(obs_path)
        cfg = pretrained_config(source, pretrained[1], pretrained_dir)
        obs = read_observation(obs_path, cfg, source)
        translator = load_pretrained(source, pretrained[1], pretrained_dir, dev, steps=steps)
    else:
        from g2g.method.translators import load_translator  # late: tests patch g2g.method.translators.load_translator

        stage = find_stage_dir(run)
        cfg = read_run_config(stage)
        src_name = Path(cfg.source_hand.spec_path).stem if getattr(cfg.source_hand, "spec_path", "") else cfg.source_hand.name
        obs = read_observation(obs_path, cfg, src_name)
        translator = load_translator(stage, dev, steps=steps)
    if select_contacts is not None:
        cfg = dataclasses.replace(cfg, guidance=dataclasses.replace(cfg.guidance, select_contacts=select_contacts))
    if sdf_grid is not None:  # every object-energy query of the call: guided steps, best of K, refinement
        cfg = dataclasses.replace(cfg, guidance=dataclasses.replace(cfg.guidance, sdf_grid=sdf_grid),
                                  refine=dataclasses.replace(cfg.refine, sdf_grid=sdf_grid))
    asked = bool(guidance_steps) or (candidates or 1) > 1  # asked for on the command line: needs the object
    if guidance_steps is None:
        guidance_steps = cfg.guidance.steps if pretrained is not None else 0
    if candidates is None:
        candidates = cfg.guidance.candidates if pretrained is not None else 1
    B = obs["hand_points"].shape[0]
    if B * samples * candidates > MAX_GRASPS:
        raise TranslateError(f"--samples {samples} --candidates {candidates}: {B} observed grasps x {samples * candidates} "
                             f"= {B * samples * candidates} drawn grasps, more than {MAX_GRASPS} in one call; split the "
                             "observation or ask for fewer")
    objp = obs["object_points"].expand(B, -1, -1) if obs["object_points"].shape[0] == 1 else obs["object_points"]
    ocfg = cfg.loader.observation
    anchors, counts = contact_anchors(objp, obs["hand_points"], ocfg.anchor_threshold, ocfg.num_anchors)
    observation = Observation(obs["hand_points"], obs["object_points"], anchors, counts)
    objects, obj = _observed_object(obs, cfg, obs_path, needed=physics or bool(rerun) or bool(refine_steps) or asked)
    if not asked and obj is None and (guidance_steps or candidates > 1):  # the pair's design, nothing to guide by
        print(f"{obs_path}: no object of the pair's object set (object_id {obs['object_id']!r}), so the pair's guided "
              "sampling and best of K are off (plain sampler)")
        guidance_steps, candidates = 0, 1
    if guidance_steps:  # beyond the paper: physics-guided sampling (g2g.method.guidance)
        if obj is None:
            raise TranslateError(f"--guidance-steps needs an object_id of the run's object set (or of the file's "
                                 f"object_set) in {obs_path}")

        if not isinstance(translator, BridgeTranslator):
            raise TranslateError("--guidance-steps guides a bridge's sampler; this run is not a bridge")
        translator.configure_guidance(dataclasses.replace(cfg.guidance, steps=guidance_steps), cfg.data)
    if candidates > 1 and obj is None:
        raise TranslateError(f"--candidates needs an object_id of the run's object set (or of the file's object_set) in {obs_path}")
    if refine_steps and obj is None:
        raise TranslateError(f"--refine-steps needs an object_id of the run's object set (or of the file's object_set) in {obs_path}")
    if physics and obj is None:
        raise TranslateError(f"--physics needs an object_id of the run's object set (or of the file's object_set) in {obs_path}")
    if rerun and (obj is None or "source_g" not in obs):
        raise TranslateError(f"--rerun needs object_id (of the run's object set or the file's object_set) and source_g "
                             f"in {obs_path} (`g2g data observe` writes both)")
    query = TranslationQuery(obs["object_id"], obj, observation, obs.get("source_g"))
    if dev.type == "cpu" and B * samples <= SMALL_CPU_BATCH and "OMP_NUM_THREADS" not in os.environ:
        torch.set_num_threads(1)
    gen = torch.Generator(device=dev).manual_seed(seed)
    result = translator.translate(query, num_samples=samples * candidates, generator=gen, trajectory=bool(rerun))
    if candidates > 1:  # beyond the paper: best of K by contact energy (g2g.method.select); its time counts
        result = select_candidates(result, candidates, translator.target_hand, obj, cfg.guidance, cfg.data, dev)
    if refine_steps:  # beyond the paper: tighten each grasp on the object (g2g.method.refine); its time counts
        result = refine_translation(result, translator.target_hand, obj,
                                    dataclasses.replace(cfg.refine, steps=refine_steps), cfg.data, dev)
    arrays = {"g": result.g.numpy().astype(np.float32), "hand": np.array(translator.target_hand.name),
              "source_hand": np.array(obs["source_hand"]), "object_id": np.array(obs["object_id"]),
              "seconds": np.array(result.seconds)}
    if "source_g" in obs:  # g2g eval, view and refine read the file as translations of these source grasps
        arrays["source_g"] = obs["source_g"].numpy().astype(np.float32)
    out = Path(out)
    with atomic_path(out) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)
    print(f"{B * samples} {translator.target_hand.name} grasps -> {out} ({result.seconds_per_grasp * 1e3:.2f} ms per grasp on {dev})")
    if rerun:
        _write_rerun(Path(rerun), out, obs, result, translator, objects)
    if physics:
        from g2g.physics.judging import judge  # late: tests patch g2g.physics.judging.judge

        records = judge(translator.target_hand, obj, result.g.reshape(-1, result.g.shape[-1]), cfg.physics)
        rec_path = out.with_suffix(".physics.jsonl")

        atomic_write_text(rec_path, "".join(json.dumps(r.to_dict()) + "\n" for r in records))
        ok = sum(bool(r.success) for r in records)
        strict = sum(bool(r.strict_success) for r in records)
        depth = max((r.penetration for r in records if r.penetration == r.penetration), default=float("nan"))
        print(f"physics: {ok}/{len(records)} passed the six-push test (the paper's success), {strict}/{len(records)} "
              f"strictly (no deep penetration or drift; deepest penetration {1e3 * depth:.1f} mm) -> {rec_path}")
    return 0


def _observed_hand(obs_path: str | Path) -> str:
    """The source_hand an observation file names (for --pretrained without --source)."""
    path = Path(obs_path)
    if not path.exists():
        raise TranslateError(f"--obs {path}: file not found")
    try:
        with np.load(path, allow_pickle=False) as data:
            return str(data["source_hand"])
    except KeyError:
        raise TranslateError(f"--obs {path}: missing key 'source_hand' (give --source HAND or write it)") from None
    except Exception as err:  # not an npz, or pickled content
        raise TranslateError(f"--obs {path}: not a readable .npz observation file ({type(err).__name__})") from None


def _observed_object(obs: dict[str, Any], cfg: ExperimentConfig, obs_path: str | Path, needed: bool) -> tuple[Any, Any]:
    """(object set, GraspObject) of the observation's object_id: the file's object_set, else the model's set."""
    if not obs["object_id"]:
        return None, None

    try:
        objects = load_object_set(obs["object_set"] if obs["object_set"] is not None else cfg.objects)
    except ObjectSetError as err:
        if needed:
            raise TranslateError(f"--obs {obs_path}: cannot build the object set of object {obs['object_id']!r} ({err})") from None
        return None, None
    return (objects, objects.get(obs["object_id"])) if obs["object_id"] in objects.ids() else (objects, None)


def _write_rerun(rrd: Path, out: Path, obs: dict[str, Any], result: Any, translator: Any, objects: Any) -> None:
    """The object, the source hand and every sample's decoded bridge trajectory (timeline bridge_t) in an .rrd."""
    traj = result.trajectory.numpy() if result.trajectory is not None else None
    steps = traj.shape[2] - 1 if traj is not None else 0
    with tempfile.TemporaryDirectory() as tmp:
        tr = ObjectTranslations(obs["object_id"], obs["source_g"].numpy(), result.g.numpy(), result.seconds,
                                trajectory=traj, bridge_t=np.linspace(0.0, 1.0, steps + 1) if traj is not None else None)
        write_translations(tmp, tr, obs["source_hand"], translator.target_hand.name)
        log_translations(tmp, rrd, objects=objects, records=None,
                         max_sources=len(result.g), max_samples=result.g.shape[1])
    print(f"rerun recording -> {rrd} (open it with `rerun {rrd}` or `g2g view {rrd}`)")


def observe_command(hand_name: str, grasps: str | Path, out: str | Path, rows: str | None = None, cfg: ExperimentConfig | None = None,
                    pretrained_target: str | None = None, pretrained_dir: str | Path | None = None) -> int:
    """Write an observation file of some stored grasps (``g2g data observe``).

    The object comes from ``cfg.objects`` (any set: a ``mesh_dir`` of your own meshes too); the
    observation settings from ``cfg.loader.observation``, or, with ``pretrained_target``, from the
    pretrained (hand -> target) pair, so that ``g2g translate --pretrained`` accepts the file.
    """
    rs = load_grasps(grasps)
    hand = load_hand(hand_name)
    if rs.hand and rs.hand != hand.name:
        raise TranslateError(f"--grasps {grasps}: grasps of hand {rs.hand!r}, not {hand.name!r}")
    if rs.g.ndim != 2 or rs.g.shape[1] != hand.param_dim:
        raise TranslateError(f"--grasps {grasps}: key 'g' has shape {tuple(rs.g.shape)}; hand {hand.name!r} needs "
                             f"(N, {hand.param_dim})")
    idx = select_rows(rows, len(rs), grasps)
    bad = [int(i) for i in idx if not np.isfinite(rs.g[i]).all()]
    if bad:
        raise TranslateError(f"--grasps {grasps}: row {bad[0]} holds NaN or infinite values ({len(bad)} such rows "
                             "among those selected); pick other --rows")
    objects = load_object_set(cfg.objects)
    if rs.object_id not in objects.ids():
        raise TranslateError(f"--grasps {grasps}: object {rs.object_id!r} is not in object set {objects.name!r}"
                             f"{registry.suggest(rs.object_id, objects.ids())}; give the set the grasps were made on "
                             "(--config or --set objects...)")
    obj = objects.get(rs.object_id)
    obs_cfg, seed = cfg.loader.observation, cfg.seed
    if pretrained_target is not None:
        pcfg = pretrained_config(hand.name, pretrained_target, pretrained_dir)
        obs_cfg, seed = pcfg.loader.observation, pcfg.seed
    obs = observe(hand, obj, torch.as_tensor(rs.g[idx]), obs_cfg, seed=seed)
    with atomic_path(out) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, hand_points=obs.hand_points.numpy(), object_points=obs.object_points[0].numpy(),
                     source_hand=np.array(hand.name), object_id=np.array(rs.object_id),
                     object_set=np.array(json.dumps(object_set_table(cfg.objects))),
                     source_g=np.asarray(rs.g[idx], np.float32))
    print(f"{len(idx)} observed {hand.name} grasps of {rs.object_id} -> {out}")
    return 0


def select_rows(rows: str | None, n: int, grasps: str | Path) -> np.ndarray:
    """Row numbers of ``--rows`` (START:END or a comma list) among ``n``; None: the first 8 (fewer if there are
    fewer). Rows outside the file, or none at all, are an error rather than a shorter observation."""
    if rows is None:
        return np.arange(min(8, n))
    try:
        if ":" in rows:
            start_s, end_s = rows.split(":", 1)
            start, end = int(start_s or 0), int(end_s) if end_s.strip() else n
            picked = list(range(start, end))
            out_of_range = start < 0 or end > n
        else:
            picked = [int(r) for r in rows.split(",")]
            out_of_range = any(not 0 <= r < n for r in picked)
    except ValueError:
        raise TranslateError(f"--rows {rows!r}: expected START:END or a comma list of row numbers") from None
    if out_of_range:
        raise TranslateError(f"--rows {rows!r}: {grasps} has {n} rows (0 to {n - 1})")
    if not picked:
        raise TranslateError(f"--rows {rows!r}: selects no grasp of {grasps} ({n} rows)")
    return np.asarray(picked, np.int64)

