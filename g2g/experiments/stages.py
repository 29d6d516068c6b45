"""The stage graph of a run: which config sub-trees determine each stage, content hashes, and the stage table.

A run is a chain of stages (data per hand -> VAE per hand, object encoder -> fit -> translate -> eval).
Each stage instance is a :class:`StageNode` whose hash covers its kind, the config sub-trees its
:class:`StageSpec` names (minus the excluded ones) and the hashes of its inputs. Two runs whose nodes have
equal hashes share that stage: it runs once. A row that changes only ``bridge.sampler`` therefore reuses
the trained bridge, and only its translate and eval stages run again.

The lead plugs the method in through :data:`STAGES`::

    STAGES["fit_bridge"] = my_fit   # (cfg: ExperimentConfig, stage_dir: Path, inputs: dict[str, dict]) -> dict

``inputs`` maps each input's role (``"data_source"``, ``"vae_target"``, ``"fit"``, ...; see
:func:`run_graph`) to the dict that stage returned, plus ``"dir"`` (its stage folder); ``inputs["stage"]``
describes the stage itself: ``{"kind", "role", "hash", "hand"}`` (``hand``: the hand config dict of a
per-hand stage — data, vae, vae_eval — else None). The returned dict
must be JSON-able (paths as strings); it is stored in the stage's ``done.json``. A stage function is
called again after a crash or kill (no ``done.json``): it should resume from its own checkpoints in
``stage_dir``.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from g2g.config import to_dict

__all__ = ["StageSpec", "StageNode", "SPECS", "STAGES", "STAGE_MODULES", "load_stage_modules", "StageFn", "run_graph", "config_view", "stage_hash",
           "get_path", "method_of"]

StageFn = Callable[[Any, Path, dict[str, dict[str, Any]]], dict[str, Any]]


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
    from g2g.experiment import ExperimentConfig
    from g2g.relevance import check_path

    for kind, spec in (specs or SPECS).items():
        for path in (*spec.include, *spec.exclude):
            if path == "hand":
                continue
            try:
                check_path(ExperimentConfig, path)
            except ValueError as err:
                raise ValueError(f"stage spec {kind!r}: {err}") from None


#: Stage kind -> function. Real ones: data (g2g.data synthesis), eval and oracle (g2g.eval.evaluate).
#: The method stages (vae, vae_eval, object_encoder, fit_*, translate) are filled in by the method.
STAGES: dict[str, StageFn] = {}

#: Modules imported before a sweep runs, so their ``STAGES[kind] = fn`` lines take effect: the built-in
#: stages (data, eval, oracle) and the method's (g2g.method.stages).
STAGE_MODULES: list[str] = ["g2g.experiments.builtin", "g2g.method.stages"]


def load_stage_modules() -> None:
    """Import every module of STAGE_MODULES (each registers its stage functions)."""
    import importlib

    for name in STAGE_MODULES:
        try:
            importlib.import_module(name)
        except ModuleNotFoundError as err:
            if err.name != name:
                raise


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


def config_view(cfg_tree: dict[str, Any], spec: StageSpec, hand: Any = None) -> dict[str, Any]:
    """The part of a config tree that determines a stage (the ``hand`` path is this node's hand config).

    Fields declared not to matter (g2g.relevance) are left out as if they did not exist, a whole included
    section too; a spec's excluded sub-paths stay as null (what the stage does not read)."""
    from g2g.experiment import ExperimentConfig
    from g2g.relevance import stage_tree

    tree = stage_tree(ExperimentConfig, cfg_tree)
    hand_tree = stage_tree(_hand_config_class(hand), hand)
    view: dict[str, Any] = {}
    for path in spec.include:
        if path == "hand":
            view[path] = hand_tree
        elif get_path(tree, path) is not None or get_path(cfg_tree, path) is None:
            view[path] = get_path(tree, path)  # present, or absent from the config itself: null
    for path in spec.exclude:
        _leave_out(view, path, keep_key=True)
    return view


def _hand_config_class(hand: Any) -> type | None:
    if not isinstance(hand, dict) or "name" not in hand:
        return None
    from g2g import registry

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


@dataclass
class StageNode:
    """One stage instance of one run."""

    kind: str
    """Stage kind (a key of SPECS and STAGES)."""
    hash: str
    """Content hash (equal hashes = the same stage, run once)."""
    inputs: dict[str, "StageNode"] = field(default_factory=dict)
    """Role -> input node."""
    view: dict[str, Any] = field(default_factory=dict)
    """The config values that determine it."""
    label: str = ""
    """Readable role in its run, e.g. 'data_source' or 'vae_target'."""

    @property
    def id(self) -> str:
        """Folder name under the stage store: kind-hash."""
        return f"{self.kind}-{self.hash}"


def method_of(cfg_tree: dict[str, Any]) -> str:
    """The run's method: cfg.method ('bridge' until that key exists)."""
    return str(cfg_tree.get("method") or "bridge")


def _node(kind: str, tree: dict[str, Any], inputs: dict[str, StageNode], label: str, hand: Any = None) -> StageNode:
    view = config_view(tree, SPECS[kind], hand)
    return StageNode(kind, stage_hash(kind, view, {k: v.hash for k, v in inputs.items()}), inputs, view, label)


def run_graph(cfg: Any, target: str = "eval") -> list[StageNode]:
    """The stage nodes of one run in execution order (inputs first), ending with ``target``.

    Roles given to the stage functions' ``inputs``: data_source, data_target, vae_source, vae_target,
    object_encoder, fit, translations (translate's output), and for oracle/eval the data nodes too.
    ``target``: 'eval' (translate + score, with an 'oracle' node when eval.oracle is true), 'translate',
    or 'vae_eval' (the VAE ablation: data and VAE of the target hand only).
    """
    tree = cfg if isinstance(cfg, dict) else to_dict(cfg)
    src, tgt = tree.get("source_hand"), tree.get("target_hand")
    d_tgt = _node("data", tree, {}, "data_target", tgt)
    if target == "vae_eval":
        v_tgt = _node("vae", tree, {"data": d_tgt}, "vae_target", tgt)
        return _order([_node("vae_eval", tree, {"data": d_tgt, "vae": v_tgt}, "vae_eval", tgt)])
    d_src = _node("data", tree, {}, "data_source", src)
    data = {"data_source": d_src, "data_target": d_tgt}
    method = method_of(tree)
    if method == "baseline":
        fit = _node("fit_baseline", tree, dict(data), "fit")
    else:
        v_src = _node("vae", tree, {"data": d_src}, "vae_source", src)
        v_tgt = _node("vae", tree, {"data": d_tgt}, "vae_target", tgt)
        enc = _node("object_encoder", tree, {}, "object_encoder")
        kind = "fit_diffusion" if method == "diffusion" else "fit_bridge"
        fit = _node(kind, tree, {**data, "vae_source": v_src, "vae_target": v_tgt, "object_encoder": enc}, "fit")
    trans_inputs = {**data, "fit": fit, **{k: v for k, v in fit.inputs.items() if k.startswith(("vae", "object"))}}
    trans = _node("translate", tree, trans_inputs, "translate")
    if target == "translate":
        return _order([trans])
    terminals = [_node("eval", tree, {**data, "translations": trans}, "eval")]
    if bool(get_path(tree, "eval.oracle")):
        terminals.append(_node("oracle", tree, dict(data), "oracle"))
    return _order(terminals)


def _order(terminals: list[StageNode]) -> list[StageNode]:
    """Depth-first post-order: every node after its inputs, each hash once."""
    out: list[StageNode] = []
    seen: set[str] = set()

    def visit(n: StageNode) -> None:
        if n.id in seen:
            return
        for child in n.inputs.values():
            visit(child)
        seen.add(n.id)
        out.append(n)

    for t in terminals:
        visit(t)
    return out


check_specs()  # at import: a misspelt SPECS path fails here, not as a silent null in every hash
