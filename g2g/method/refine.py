"""Test-time refinement of translated grasps against the object (beyond the paper; off by default).

The paper's translations are the target decoder's output as it is. A decoded grasp is close but not precise
(docs/results/LOG.md: the CPU-scale VAEs reconstruct dataset grasps within 1.4-1.6 cm, and a third of those
reconstructions fail the physics test), so a few gradient steps on the dataset synthesis' own grasp energy
(:func:`g2g.data.energy.grasp_energy`: contact distance, force closure, penetration, self-penetration, joint
limits, with the weights of ``[data]``) pull the fingers onto the surface and out of the object. The contacts
are the grasp's own: for each grasp the ``num_contacts`` contact candidates nearest the object's surface,
fixed for the whole refinement, so it tightens the grasp the translator chose instead of searching for a new
one. Each grasp keeps its lowest-energy iterate, so refinement never raises a grasp's energy.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch
from g2g.config import save_config
from g2g.data.energy import grasp_energy, make_context
from g2g.data.grasp_step import hand_on_device, rms_normalised_step
from g2g.eval.evaluate import EvalError, read_translations, write_translations
from g2g.experiment import RefineConfig  # noqa: F401  (the config lives in the config tree)
from g2g.hands import load_hand
from g2g.objects import load_object_set
from g2g.objects.sdfgrid import cached_grid_object

if TYPE_CHECKING:
    from g2g.data.config import SynthConfig
    from g2g.experiment import ExperimentConfig


def nearest_contacts(hand: Any, obj: Any, g: torch.Tensor, k: int) -> torch.Tensor:
    """(B, k) indices of each grasp's contact candidates nearest the object's surface (by |SDF|)."""
    with torch.no_grad():
        cand = hand.contact_candidates(g)
        dist = obj.sdf(cand).abs()
    return dist.topk(min(k, dist.shape[1]), dim=1, largest=False).indices


def refine_grasps(hand: Any, obj: Any, g: torch.Tensor, cfg: RefineConfig, synth_cfg: SynthConfig,
                  device: Any = "cpu") -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """(refined grasps (B, 9+dof) on the CPU, {'before', 'after'}: (B,) total energies).

    Everything runs on ``device``: the grasps, the energy context and the hand (its copy there, when the caller's
    hand is elsewhere: the translator's hand stays on the CPU while refinement runs on a GPU)."""
    device = torch.device(device)
    g = g.detach().to(device=device, dtype=torch.float32)
    if cfg.steps == 0 or len(g) == 0:
        return g.cpu(), {}
    hand = hand_on_device(hand, device)
    obj = cached_grid_object(obj, cfg.sdf_grid)  # the exact SDF itself at sdf_grid = 0
    ctx = make_context(hand, obj, synth_cfg, device)
    idx = nearest_contacts(hand, obj, g, cfg.num_contacts)
    scale = torch.ones(g.shape[1], device=device)
    scale[9:] = cfg.joint_step_scale
    rms = torch.zeros(g.shape[1], device=device)
    best_g, best_e, first_e = g.clone(), None, None
    for _ in range(cfg.steps + 1):
        x = g.clone().requires_grad_(True)
        total = grasp_energy(hand, obj, x, idx, ctx, synth_cfg)["total"]
        grad = torch.autograd.grad(total.sum(), x)[0]
        with torch.no_grad():
            e = torch.where(torch.isfinite(total), total, torch.full_like(total, float("inf")))
            if best_e is None:
                first_e, best_e = e.clone(), e.clone()
            better = e < best_e
            best_g = torch.where(better[:, None], g, best_g)
            best_e = torch.where(better, e, best_e)
            g, rms = rms_normalised_step(g, torch.nan_to_num(grad), rms, cfg.step_size, scale, synth_cfg.mu)
            g[:, 9:] = torch.minimum(torch.maximum(g[:, 9:], ctx.lower), ctx.upper)
    return best_g.cpu(), {"before": first_e.cpu(), "after": best_e.cpu()}


def refine_timed(hand: Any, obj: Any, g: torch.Tensor, cfg: RefineConfig, synth_cfg: SynthConfig,
                 device: Any = "cpu") -> tuple[torch.Tensor, float]:
    """(grasps of any leading shape (..., P) refined, as one batch, in that shape; the wall-clock seconds)."""
    start = time.perf_counter()
    flat, _ = refine_grasps(hand, obj, g.reshape(-1, g.shape[-1]), cfg, synth_cfg, device)
    return flat.reshape(g.shape), time.perf_counter() - start


def refine_translation(result: Any, hand: Any, obj: Any, cfg: RefineConfig, synth_cfg: SynthConfig,
                       device: Any = "cpu") -> Any:
    """A :class:`g2g.translator.TranslationResult` with its (B, K, P) grasps refined; the refinement's
    wall-clock time is added to its seconds (what a user waits for is translation and refinement)."""
    g, seconds = refine_timed(hand, obj, result.g, cfg, synth_cfg, device)
    return dataclasses.replace(result, g=g, seconds=result.seconds + seconds)


class RefineError(ValueError):
    """Bad input to `g2g refine` (the message names the file, key or argument)."""


def refine_command(cfg: ExperimentConfig, source: Any, out: Any, steps: int | None = None, device: str = "cpu") -> int:
    """`g2g refine`: refine stored translations (a run folder's translations/ or a translations folder) into
    OUT/translations/, one file per object, atomically and resumably, and write OUT/config.toml so that
    `g2g eval --run OUT` judges them as the run was judged. Any translator's output, including the baselines'
    and runs whose weights are gone (e.g. left on the GPU machine), refined as the translate stage would."""
    source, out = Path(source), Path(out)
    folder = source / "translations" if (source / "translations").is_dir() else source
    steps = cfg.refine.steps if steps is None else int(steps)
    if steps <= 0:
        raise RefineError(f"g2g refine: --steps must be >= 1 (refine.steps of the config is {cfg.refine.steps})")
    if out.resolve() == source.resolve() or (out / "translations").resolve() == folder.resolve():
        raise RefineError(f"g2g refine: --out {out} would overwrite the translations it reads")
    try:
        items, src, tgt = read_translations(folder)
    except EvalError as err:
        raise RefineError(str(err)) from None
    objects = load_object_set(cfg.objects)
    unknown = [it.object_id for it in items if it.object_id not in objects]
    if unknown:
        raise RefineError(f"{folder / (unknown[0] + '.npz')}: object id {unknown[0]!r} (key 'object_id') is not in "
                          f"object set {objects.name!r}; give the run's config with --config")
    rcfg = dataclasses.replace(cfg.refine, steps=steps)
    hand = load_hand(tgt)
    target = out / "translations"
    for it in items:
        if (target / f"{it.object_id}.npz").exists():
            continue  # resumed: this object is done
        refined, seconds = refine_timed(hand, objects.get(it.object_id), torch.as_tensor(it.target_g), rcfg, cfg.data,
                                        device)
        write_translations(target, dataclasses.replace(it, target_g=refined.numpy(), seconds=it.seconds + seconds),
                           src, tgt)
        print(f"{it.object_id}: {it.num_sources * it.k} grasps refined ({steps} steps) in {seconds:.1f} s",
              file=sys.stderr)
    save_config(dataclasses.replace(cfg, refine=rcfg), out / "config.toml")
    print(f"{len(items)} objects -> {target} (judge them: g2g eval --run {out})")
    return 0
