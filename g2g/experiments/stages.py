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

from dataclasses import dataclass, field
from typing import Any

from g2g.config import to_dict
from g2g.stage_keys import (SPECS, STAGES, StageFn, StageSpec, check_specs, config_view, get_path,  # noqa: F401
                            relevant_tree, stage_hash)  # (re-exported: the stage table and what determines a stage live below g2g.method)

__all__ = ["StageSpec", "StageNode", "SPECS", "STAGES", "STAGE_MODULES", "load_stage_modules", "StageFn", "run_graph", "config_view", "stage_hash",
           "get_path", "method_of"]


#: Modules of plugins imported before a sweep runs, so their ``STAGES[kind] = fn`` lines take effect (append yours);
#: the built-in stages are imported by :func:`load_stage_modules` itself.
STAGE_MODULES: list[str] = []


def load_stage_modules() -> None:
    """Fill STAGES: the built-in data / eval / oracle stages, the method's stages, then every STAGE_MODULES entry."""
    import importlib

    import g2g.experiments.builtin  # noqa: F401  (registers data, eval, oracle)
    import g2g.method.stages  # noqa: F401  (registers vae, vae_eval, object_encoder, fit_*, translate)

    for name in STAGE_MODULES:
        importlib.import_module(name)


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


def _node(kind: str, tree: dict[str, Any], inputs: dict[str, StageNode], label: str, hand: Any = None,
          relevant: dict[str, Any] | None = None) -> StageNode:
    view = config_view(tree, SPECS[kind], hand, relevant)
    return StageNode(kind, stage_hash(kind, view, {k: v.hash for k, v in inputs.items()}), inputs, view, label)


def run_graph(cfg: Any, target: str = "eval") -> list[StageNode]:
    """The stage nodes of one run in execution order (inputs first), ending with ``target``.

    Roles given to the stage functions' ``inputs``: data_source, data_target, vae_source, vae_target,
    object_encoder, fit, translations (translate's output), and for oracle/eval the data nodes too.
    ``target``: 'eval' (translate + score, with an 'oracle' node when eval.oracle is true), 'translate',
    or 'vae_eval' (the VAE ablation: data and VAE of the target hand only).
    """
    tree = cfg if isinstance(cfg, dict) else to_dict(cfg)
    relevant = relevant_tree(tree)  # once for every node of the run
    src, tgt = tree.get("source_hand"), tree.get("target_hand")
    d_tgt = _node("data", tree, {}, "data_target", tgt, relevant=relevant)
    if target == "vae_eval":
        v_tgt = _node("vae", tree, {"data": d_tgt}, "vae_target", tgt, relevant=relevant)
        return _order([_node("vae_eval", tree, {"data": d_tgt, "vae": v_tgt}, "vae_eval", tgt, relevant=relevant)])
    d_src = _node("data", tree, {}, "data_source", src, relevant=relevant)
    data = {"data_source": d_src, "data_target": d_tgt}
    method = method_of(tree)
    if method == "baseline":
        fit = _node("fit_baseline", tree, dict(data), "fit", relevant=relevant)
    else:
        v_src = _node("vae", tree, {"data": d_src}, "vae_source", src, relevant=relevant)
        v_tgt = _node("vae", tree, {"data": d_tgt}, "vae_target", tgt, relevant=relevant)
        enc = _node("object_encoder", tree, {}, "object_encoder", relevant=relevant)
        kind = "fit_diffusion" if method == "diffusion" else "fit_bridge"
        fit = _node(kind, tree, {**data, "vae_source": v_src, "vae_target": v_tgt, "object_encoder": enc}, "fit",
                    relevant=relevant)
    trans_inputs = {**data, "fit": fit, **{k: v for k, v in fit.inputs.items() if k.startswith(("vae", "object"))}}
    trans = _node("translate", tree, trans_inputs, "translate", relevant=relevant)
    if target == "translate":
        return _order([trans])
    terminals = [_node("eval", tree, {**data, "translations": trans}, "eval", relevant=relevant)]
    if bool(get_path(tree, "eval.oracle")):
        terminals.append(_node("oracle", tree, dict(data), "oracle", relevant=relevant))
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

