"""What determines a stage (the config paths of each stage kind, a config's view and hash) and the stage table.

Knowledge of the config tree (g2g.experiment), below g2g.method (whose train commands refuse a changed config
on a trained stage folder with the same view) and g2g.experiments (whose sweeps key the stage store on it).
Which fields of those paths matter is declared on each field (g2g.relevance).
"""

from __future__ import annotations

import copy
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from g2g import registry
from g2g.experiment import ExperimentConfig
from g2g.relevance import check_path, stage_tree

__all__ = ["StageSpec", "SPECS", "STAGES", "StageFn", "check_specs", "config_view", "get_path", "relevant_tree",
           "stage_hash"]

StageFn = Callable[[Any, Path, dict[str, dict[str, Any]]], dict[str, Any]]

#: Stage kind -> function: ``fn(cfg: ExperimentConfig, stage_dir, inputs) -> dict`` (g2g.experiments.stages says
#: the contract). The method's stages (g2g.method.stages) and the built-in data / eval / oracle stages
#: (g2g.experiments.builtin) fill it when imported; g2g.experiments.stages.load_stage_modules imports both.
STAGES: dict[str, StageFn] = {}


@dataclass(frozen=True)
class StageSpec:
    """What determines a stage kind: dotted config paths to include, sub-paths to leave out."""

    include: tuple[str, ...]
    """Dotted config paths whose values enter the hash (a missing path enters as null). 'hand' = this node's hand."""
    exclude: tuple[str, ...] = ()
    """Dotted sub-paths of the included ones that do not matter (e.g. bridge.sampler for the fit)."""


#: Stage kind -> what determines it. Keys that do not exist yet in ExperimentConfig hash as null.
SPECS: dict[str, StageSpec] = {
    "data": StageSpec(("data", "objects", "physics", "hand"),
                      exclude=("data.hands", "data.jobs", "data.threads", "data.device", "physics.workers")),
    "vae": StageSpec(("vae", "train.vae", "seed", "hand", "data", "objects", "loader")),
    "vae_eval": StageSpec(("vae", "eval.split", "hand")),
    "object_encoder": StageSpec(("object_encoder", "train.objects", "seed", "objects")),
    "fit_bridge": StageSpec(("method", "bridge", "train.bridge", "seed", "loader", "source_hand", "target_hand"),
                            exclude=("bridge.sampler",)),
    "fit_diffusion": StageSpec(("method", "diffusion", "train.diffusion", "seed", "loader", "source_hand",
                                "target_hand"), exclude=("diffusion.sampler", "diffusion.steps")),
    "fit_baseline": StageSpec(("method", "baseline", "seed", "source_hand", "target_hand")),
    "translate": StageSpec(("method", "bridge.sampler", "diffusion.sampler", "diffusion.steps", "eval.split",
                            "eval.source_grasps", "eval.source_success_only", "eval.samples_per_grasp",
                            "eval.max_objects", "eval.seed", "seed", "objects", "refine", "guidance")),
    "eval": StageSpec(("eval", "physics", "target_hand", "source_hand", "objects"),
                      exclude=("eval.oracle", "eval.physics_workers", "physics.workers")),
    "oracle": StageSpec(("eval", "physics", "target_hand", "source_hand", "objects"),
                        exclude=("eval.oracle", "eval.physics_workers", "physics.workers")),
}

# Which fields of those paths matter (speed fields, values neutral to stages stored before a field existed,
# fields irrelevant while others have given values) is declared on each field: g2g.relevance.


def check_specs(specs: dict[str, StageSpec] | None = None) -> None:
    """Raise ValueError on a SPECS path that names no field of ExperimentConfig (a misspelt path would
    otherwise hash as null, silently)."""
    for kind, spec in (specs or SPECS).items():
        for path in (*spec.include, *spec.exclude):
            if path == "hand":
                continue
            try:
                check_path(ExperimentConfig, path)
            except ValueError as err:
                raise ValueError(f"stage spec {kind!r}: {err}") from None


def get_path(tree: dict[str, Any], dotted: str) -> Any:
    """Value at a dotted path of a nested dict, None where missing."""
    node: Any = tree
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node


def _drop(tree: dict[str, Any], dotted: str) -> None:
    parts = dotted.split(".")
    node: Any = tree
    for part in parts[:-1]:
        if not isinstance(node, dict) or part not in node:
            return
        node = node[part]
    if isinstance(node, dict):
        node.pop(parts[-1], None)


def relevant_tree(cfg_tree: dict[str, Any]) -> dict[str, Any]:
    """The config tree without the fields declared not to matter to any stage (g2g.relevance): computed once per
    run and shared by its stages' views."""
    return stage_tree(ExperimentConfig, cfg_tree)


def config_view(cfg_tree: dict[str, Any], spec: StageSpec, hand: Any = None,
                relevant: dict[str, Any] | None = None) -> dict[str, Any]:
    """The part of a config tree that determines a stage (the ``hand`` path is this node's hand config).

    Fields declared not to matter (g2g.relevance) are left out as if they did not exist, a whole included
    section too; a spec's excluded sub-paths stay as null (what the stage does not read). ``relevant``: the
    tree's :func:`relevant_tree`, when the caller already has it."""
    tree = relevant if relevant is not None else relevant_tree(cfg_tree)
    hand_tree = stage_tree(_hand_config_class(hand), hand)
    view: dict[str, Any] = {}
    for path in spec.include:
        if path == "hand":
            view[path] = hand_tree
        elif get_path(tree, path) is not None or get_path(cfg_tree, path) is None:
            view[path] = copy.deepcopy(get_path(tree, path))  # present, or absent from the config: null (a copy:
            # the exclusions below edit the view, and ``relevant`` is shared by a run's stages)
    for path in spec.exclude:
        _leave_out(view, path, keep_key=True)
    return view


def _hand_config_class(hand: Any) -> type | None:
    if not isinstance(hand, dict) or "name" not in hand:
        return None

    try:
        return registry.get("hand", hand["name"]).config_cls
    except Exception:  # noqa: BLE001 - an unknown hand hashes its table as given
        return None


def _leave_out(view: dict[str, Any], path: str, keep_key: bool) -> None:
    """Take ``path`` out of a view: an included key itself (kept as null, or gone), or a sub-path of one."""
    for key in list(view):
        if path == key:
            if keep_key:
                view[key] = None
            else:
                del view[key]
        elif path.startswith(key + ".") and isinstance(view[key], dict):
            _drop(view[key], path[len(key) + 1:])


def stage_hash(kind: str, view: dict[str, Any], input_hashes: dict[str, str]) -> str:
    """Content hash of a stage: its kind, its config view and its inputs' hashes."""
    blob = json.dumps({"kind": kind, "view": view, "inputs": input_hashes}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


check_specs()  # at import: a misspelt SPECS path fails here, not as a silent null in every hash
