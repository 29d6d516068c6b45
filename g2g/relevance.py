"""How each config field enters cache keys, declared on the field itself.

Three caches key on configs: a data root's dataset digest (does this root hold what the config asks?),
each grasp file's synth digest, and the stage hashes of the sweep runner (``g2g.experiments.stages``).
Which fields matter is a fact about the field, so it is written where the field is declared::

    workers: int = relevant(0, speed=True, legacy=True)
    ensemble: int = relevant(1, neutral=1)
    ensemble_jitter: float = relevant(0.0005, irrelevant_when={"ensemble": 1})

and :func:`content_tree` / :func:`stage_tree` derive every digest from that metadata. A field without a
declaration is a *result* field: any change to it changes what is computed, so it enters every digest.

* ``speed``: changes how fast or where work runs, never its result (workers, devices, batch sizes of the
  judge, torch.compile). Left out of every digest. ``legacy=True``: stage ids made before this module
  existed carried its value; it now enters stage views as its *default*, so those ids stand while a
  changed value no longer orphans a stage.
* ``scope``: which items are made and where (a data root's path, its hands and objects), not what each
  item holds: left out of the content digests of a data root, kept in stage hashes (a stage's output
  is that scope).
* ``neutral=V``: a field added after stores existed; at ``V`` (the behaviour before it existed) it is
  left out as if absent, so adding it orphans nothing. A neutral value never changes: a new behaviour
  gets a new value.
* ``irrelevant_when={path: value}``: cannot matter while those fields (paths relative to the dataclass
  that declares this field) have those values; then it is left out. ``only_when={path: values}``: the
  converse, it matters only while each field has one of the values (an engine's table, for that engine).
* ``flatten``: a nested table (an engine's own settings) whose fields enter digests as if they were
  fields of the parent (they were, before the table existed).
"""

from __future__ import annotations

import copy
import dataclasses
import typing
from dataclasses import MISSING, dataclass
from functools import lru_cache
from typing import Any, Literal

from g2g import registry
from g2g.config import _plain

__all__ = ["Relevance", "relevant", "relevance_of", "content_tree", "stage_tree", "check_path",
           "field_paths", "RELEVANCE_KEY"]

RELEVANCE_KEY = "hash"
_UNSET: Any = object()


@dataclass(frozen=True)
class Relevance:
    """How one field enters digests (see the module docstring)."""

    kind: Literal["result", "speed", "scope"] = "result"
    legacy: bool = False
    neutral: Any = _UNSET
    irrelevant_when: tuple[tuple[str, Any], ...] = ()
    only_when: tuple[tuple[str, tuple[Any, ...]], ...] = ()
    flatten: bool = False

    @property
    def has_neutral(self) -> bool:
        return self.neutral is not _UNSET


RESULT = Relevance()


def relevance_metadata(*, speed: bool = False, scope: bool = False, legacy: bool = False, neutral: Any = _UNSET,
                       irrelevant_when: dict[str, Any] | None = None, only_when: dict[str, Any] | None = None,
                       flatten: bool = False) -> dict[str, Relevance]:
    """The field metadata entry of a relevance declaration (for ``dataclasses.field(metadata=...)``)."""
    if speed and scope:
        raise ValueError("a field is either speed or scope, not both")
    if legacy and not speed:
        raise ValueError("legacy applies to speed fields only")
    kind: Literal["result", "speed", "scope"] = "speed" if speed else "scope" if scope else "result"
    when = tuple(sorted((irrelevant_when or {}).items()))
    only = tuple(sorted((k, tuple(v) if isinstance(v, (tuple, list)) else (v,)) for k, v in (only_when or {}).items()))
    return {RELEVANCE_KEY: Relevance(kind, legacy, neutral, when, only, flatten)}


def relevant(default: Any = MISSING, *, default_factory: Any = MISSING, metadata: dict[str, Any] | None = None,
             **declaration: Any) -> Any:
    """A dataclass field with its relevance declared (keywords of :func:`relevance_metadata`)."""
    meta = {**(metadata or {}), **relevance_metadata(**declaration)}
    return dataclasses.field(default=default, default_factory=default_factory, metadata=meta)


def relevance_of(fld: dataclasses.Field) -> Relevance:
    """A field's declared relevance; undeclared fields are result fields."""
    return fld.metadata.get(RELEVANCE_KEY, RESULT)


def is_declared(fld: dataclasses.Field) -> bool:
    """Whether the field says how it hashes (new fields must: tests/test_relevance.py)."""
    return RELEVANCE_KEY in fld.metadata


# ----------------------------------------------------------------------------- class lookup


@lru_cache(maxsize=None)
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _dataclass_of(tp: Any) -> type | None:
    """The dataclass a field's annotation names (X, X | None, Optional[X]), if any."""
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        return tp
    for arg in typing.get_args(tp):
        if dataclasses.is_dataclass(arg) and isinstance(arg, type):
            return arg
    return None


def _component_class(kind: str, table: Any) -> type | None:
    """The registered Config class a component table (``name = ...``) is an instance of."""
    if not isinstance(table, dict) or not isinstance(table.get("name"), str):
        return None

    try:
        return registry.get(kind, table["name"]).config_cls
    except Exception:  # noqa: BLE001 - an unknown name hashes its table as given
        return None


def _child_class(cls: type, fld: dataclasses.Field, value: Any) -> type | None:
    kind = fld.metadata.get("registry")
    if kind:
        return _component_class(kind, value)
    return _dataclass_of(_hints(cls).get(fld.name))


# ----------------------------------------------------------------------------- views


def _get(tree: Any, dotted: str) -> Any:
    node = tree
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            return _UNSET
        node = node[part]
    return node


def _apply(cls: type | None, tree: Any, purpose: Literal["content", "stage"]) -> Any:
    """A copy of ``tree`` (a to_dict of an instance of ``cls``) without the fields that do not matter."""
    if cls is None or not isinstance(tree, dict) or not dataclasses.is_dataclass(cls):
        return copy.deepcopy(tree)
    out: dict[str, Any] = {}
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key, value in tree.items():
        fld = fields.get(key)
        if fld is None:
            out[key] = copy.deepcopy(value)
            continue
        rel = relevance_of(fld)
        if rel.has_neutral and value == rel.neutral:
            continue
        if rel.irrelevant_when and all(_get(tree, p) == v for p, v in rel.irrelevant_when):
            continue
        if rel.only_when and not all(_get(tree, p) in vs or (_get(tree, p) is _UNSET and _field_default(fields, p) in vs)
                                     for p, vs in rel.only_when):
            continue
        if rel.kind == "speed":
            if purpose == "stage" and rel.legacy:
                out[key] = _default_value(fld)
            continue
        if rel.kind == "scope" and purpose == "content":
            continue
        child = _apply(_child_class(cls, fld, value), value, purpose)
        if rel.flatten and isinstance(child, dict):
            out.update(child)
        else:
            out[key] = child
    return out


def _field_default(fields: dict[str, dataclasses.Field], dotted: str) -> Any:
    """The default of a sibling field (a condition on a field absent from the tree holds at its default)."""
    fld = fields.get(dotted)
    return _default_value(fld) if fld is not None else _UNSET


def _default_value(fld: dataclasses.Field) -> Any:
    value = fld.default if fld.default is not MISSING else fld.default_factory()  # type: ignore[misc]
    return _plain(value)


def content_tree(cls: type, tree: dict[str, Any]) -> dict[str, Any]:
    """What decides the content of a data root or file: speed and scope fields, neutral and irrelevant ones out."""
    return _apply(cls, tree, "content")


def stage_tree(cls: type | None, tree: Any) -> Any:
    """What decides a stage: speed fields out (legacy ones at their default), neutral and irrelevant ones out."""
    return _apply(cls, tree, "stage")


# ----------------------------------------------------------------------------- paths


def check_path(cls: type, dotted: str) -> None:
    """Raise ValueError unless ``dotted`` names a field path of ``cls`` (a component's sub-path is accepted
    when the component field exists: its fields depend on the registered name)."""
    node: type | None = cls
    parts = dotted.split(".")
    for i, part in enumerate(parts):
        fields = {f.name: f for f in dataclasses.fields(node)} if node is not None else {}
        if part not in fields:
            raise ValueError(f"config path {dotted!r}: {'.'.join(parts[:i]) or cls.__name__} has no field {part!r}")
        fld = fields[part]
        if fld.metadata.get("registry"):
            return
        node = _dataclass_of(_hints(node).get(part))  # type: ignore[arg-type]
        if node is None and i < len(parts) - 1:
            raise ValueError(f"config path {dotted!r}: {'.'.join(parts[:i + 1])} is not a table")


def field_paths(cls: type, prefix: str = "", _open: tuple[type, ...] = ()) -> dict[str, dataclasses.Field]:
    """Every leaf and table field of a config class by dotted path, through registered components
    (``bridge.cost[GWHCostConfig].num_samples``: the component's Config class in brackets, g2g's own
    classes only; a component that contains its own kind, such as an object-set union, is walked once)."""
    out: dict[str, dataclasses.Field] = {}
    if cls in _open:
        return out
    _open = (*_open, cls)
    for fld in dataclasses.fields(cls):
        path = f"{prefix}{fld.name}"
        out[path] = fld
        kind = fld.metadata.get("registry")
        if kind:
            subs = {e.config_cls for e in registry.entries(kind) if e.config_cls is not None}
            for sub in sorted((c for c in subs if dataclasses.is_dataclass(c) and c.__module__.startswith("g2g.")),
                              key=lambda c: c.__name__):
                out.update(field_paths(sub, f"{path}[{sub.__name__}].", _open))
            continue
        sub = _dataclass_of(_hints(cls).get(fld.name))
        if sub is not None:
            out.update(field_paths(sub, f"{path}.", _open))
    return out


def undeclared(cls: type, known: set[str]) -> list[str]:
    """Field paths of ``cls`` that neither existed in ``known`` (the fields of record, which hash as result
    fields) nor declare their relevance: a new field must say how it hashes. The fields of a new table that is
    declared as a whole (``guidance: GuidanceConfig = relevant(..., irrelevant_when=...)``) hash as result fields
    within it unless they declare otherwise."""
    paths = field_paths(cls)
    declared = {p for p, f in paths.items() if is_declared(f)}

    def covered(path: str) -> bool:  # the fields of a new table declared as a whole hash as result fields
        parts = path.replace("[", ".[").split(".")
        return any(".".join(parts[:i]).replace(".[", "[") in declared for i in range(1, len(parts)))

    return sorted(p for p in paths if p not in known and p not in declared and not covered(p))
