"""The stage functions g2g ships: data (synthesis), eval and oracle (g2g.eval.evaluate).

They fill :data:`g2g.experiments.stages.STAGES` on import (``g2g.experiments.runner`` imports this).
The method's stages (vae, vae_eval, object_encoder, fit_bridge, fit_diffusion, fit_baseline, translate)
are registered by the method's own modules with ``STAGES[kind] = fn``. Contract of what they return,
as far as these stages read it: data -> {"root": data root}; translate -> {"translations": folder of
``<object_id>.npz`` files in the format of g2g.eval.evaluate}.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from g2g.data.synth import synthesize
from g2g.eval.config import EvalConfig
from g2g.objects import load_object_set
from g2g.stage_keys import STAGES

if TYPE_CHECKING:
    from g2g.experiment import ExperimentConfig


def _hand_name(hand: Any) -> str:
    if isinstance(hand, dict):
        return str(hand.get("name"))
    return str(getattr(hand, "name", hand))


def data_stage(cfg: ExperimentConfig, stage_dir: Path, inputs: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Synthesise (or finish: synthesis resumes per pair) this hand's grasps in cfg.data.root."""
    hand = _hand_name(inputs["stage"]["hand"])
    root = Path(getattr(cfg.data, "root", "") or Path(stage_dir) / "data")
    summary = synthesize(cfg.data, root, [hand], resume=True, objects=cfg.objects, physics_config=cfg.physics)
    if summary.get("errors"):
        raise RuntimeError(f"{len(summary['errors'])} (hand, object) pair(s) failed; re-run the sweep to retry them")
    return {"root": str(root), "hand": hand, "pairs": summary.get("pairs")}


def _eval_cfg(cfg: ExperimentConfig) -> Any:
    return getattr(cfg, "eval", None) or EvalConfig()


def eval_stage(cfg: ExperimentConfig, stage_dir: Path, inputs: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Score the translate stage's translations; metrics.json + records.jsonl in the stage folder."""
    from g2g.eval.evaluate import evaluate, read_translations, write_outputs  # late: tests patch g2g.eval.evaluate.evaluate

    ecfg = _eval_cfg(cfg)
    items, src, tgt = read_translations(inputs["translations"]["translations"])
    result = evaluate(ecfg, cfg.physics, src, tgt, load_object_set(cfg.objects), items, progress=print)
    return write_outputs(result, stage_dir, records=ecfg.records)


def oracle_stage(cfg: ExperimentConfig, stage_dir: Path, inputs: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Score the target hand's own dataset grasps on the evaluation objects, the same way."""
    from g2g.eval.evaluate import evaluate, evaluation_objects, oracle_translations, write_outputs  # late: tests patch g2g.eval.evaluate.evaluate

    ecfg = _eval_cfg(cfg)
    objects = load_object_set(cfg.objects)
    src, tgt = _hand_name(cfg.source_hand), _hand_name(cfg.target_hand)
    ids = evaluation_objects(objects, ecfg)
    items = oracle_translations(ecfg, inputs["data_source"]["root"], inputs["data_target"]["root"], src, tgt, ids)
    result = evaluate(ecfg, cfg.physics, src, tgt, objects, items, progress=print)
    return write_outputs(result, stage_dir, records=ecfg.records, name="oracle")


STAGES.setdefault("data", data_stage)
STAGES.setdefault("eval", eval_stage)
STAGES.setdefault("oracle", oracle_stage)
