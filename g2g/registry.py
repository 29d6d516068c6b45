"""Names -> (class, Config) for every pluggable component kind.

Registering is one decorator in the component's own file::

    @register("cost", "gwh", config=GWHCostConfig)
    class GWHCost(OTCost):
        \"\"\"1 - IoU of 3D grasp-wrench hulls.\"\"\"

Built-ins are listed in :data:`BUILTINS` (kind -> {name: module}): :func:`names` needs no
import, and :func:`get` imports only the module of the name asked for (a new built-in file adds
its row; tests/test_registry.py checks the table against the decorators). External packages
register through the ``g2g.plugins`` entry-point group, whose entries are modules to import on
the first lookup.
"""

from __future__ import annotations

import ast
import difflib
import importlib
import sys
from dataclasses import dataclass
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any, Callable

KINDS: tuple[str, ...] = ("hand", "object_set", "cost", "point_encoder", "bridge_net", "sampler", "baseline", "metric",
                          "physics_engine")

# Kinds that were split or renamed -> what to use instead (a plugin registering the old kind is told).
_RENAMED_KINDS: dict[str, str] = {
    "backbone": "point_encoder (hand point-cloud encoders, [vae.encoder]) or bridge_net (bridge networks, "
                "[bridge.backbone] / [diffusion.backbone])",
}

#: The built-in entries: kind -> {name: the module whose import registers it}.
BUILTINS: dict[str, dict[str, str]] = {
    "hand": {"allegro": "g2g.hands", "human": "g2g.hands", "shadow": "g2g.hands"},  # g2g/hands/specs/*.toml
    "object_set": {"mesh_dir": "g2g.objects.mesh_dir", "procedural": "g2g.objects.procedural",
                   "random_urdfs": "g2g.objects.random_urdfs", "union": "g2g.objects.union"},
    "cost": {"contact": "g2g.costs.contact", "euclidean": "g2g.costs.euclidean", "gwh": "g2g.costs.gwh",
             "jacobian": "g2g.costs.jacobian", "pose": "g2g.costs.pose"},
    "point_encoder": {"pointnet": "g2g.models.pointnet", "pvcnn": "g2g.models.pvcnn"},
    "bridge_net": {"mlp": "g2g.models.mlp_bridge", "uvit": "g2g.models.uvit", "uvit_cached": "g2g.models.uvit_cached",
                   "uvit_shared": "g2g.models.uvit_shared"},
    "sampler": {"euler_maruyama": "g2g.bridge.samplers", "ode_euler": "g2g.bridge.samplers",
                "ode_heun": "g2g.bridge.samplers"},
    "baseline": {"crossdex": "g2g.baselines.crossdex", "dex_retargeting": "g2g.baselines.dex_retargeting",
                 "naive": "g2g.baselines.naive", "rfp": "g2g.baselines.rfp"},
    "metric": {name: "g2g.eval.metrics" for name in
               ("contact_alignment", "diversity", "gwh_iou_6d", "seconds_per_grasp", "success_rate")},
    "physics_engine": {"mujoco": "g2g.physics.engines.mujoco", "mujoco_warp": "g2g.physics.engines.mujoco_warp",
                       "sapien": "g2g.physics.engines.sapien"},
}

PLUGIN_GROUP = "g2g.plugins"


class RegistryError(KeyError):
    """An unknown kind or name; the message names what is allowed."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])


@dataclass(frozen=True)
class Entry:
    """One registered component."""

    kind: str
    name: str
    cls: Any
    config_cls: type | None
    description: str


_entries: dict[str, dict[str, Entry]] = {kind: {} for kind in KINDS}
_finders: dict[str, Callable[[str], str | None]] = {}
_discovered: set[str] = set()
_plugins_loaded = False


def _first_doc_line(obj: Any) -> str:
    doc = (getattr(obj, "__doc__", None) or "").strip()
    return doc.splitlines()[0].strip() if doc else ""


def _check_kind(kind: str) -> None:
    if kind in _RENAMED_KINDS and kind not in _entries:
        raise RegistryError(f"registry kind {kind!r} was split: use {_RENAMED_KINDS[kind]}")
    if kind not in _entries:
        raise RegistryError(f"unknown registry kind {kind!r}{suggest(kind, KINDS)}; known: {', '.join(KINDS)}")


def register(kind: str, name: str, config: type | None = None, description: str | None = None) -> Callable[[Any], Any]:
    """Class decorator: register ``cls`` under ``kind``/``name`` with its Config dataclass."""
    _check_kind(kind)

    def decorate(cls: Any) -> Any:
        add(kind, name, cls, config, description if description is not None else _first_doc_line(cls))
        return cls

    return decorate


def add(kind: str, name: str, cls: Any, config: type | None, description: str = "") -> Entry:
    """Register without a decorator (used for spec-file hands). Re-registering the same class is a no-op."""
    _check_kind(kind)
    old = _entries[kind].get(name)
    if old is not None and _qualname(old.cls) != _qualname(cls):
        raise RegistryError(f"{kind} {name!r} is already registered by {_qualname(old.cls)}")
    entry = Entry(kind, name, cls, config, description)
    _entries[kind][name] = entry
    return entry


def _qualname(obj: Any) -> str:
    return f"{getattr(obj, '__module__', '?')}.{getattr(obj, '__qualname__', repr(obj))}"


def suggest(name: str, known: Any) -> str:
    """'; did you mean 'x'?' for the closest known name, or ''."""
    close = difflib.get_close_matches(str(name), [str(k) for k in known], n=1, cutoff=0.5)
    return f"; did you mean {close[0]!r}?" if close else ""


def load_plugins() -> None:
    """Import the modules of the ``g2g.plugins`` entry-point group (once); a broken one is skipped with a warning."""
    global _plugins_loaded
    if _plugins_loaded:
        return
    _plugins_loaded = True
    for ep in entry_points(group=PLUGIN_GROUP):
        try:
            ep.load()
        except Exception as err:  # noqa: BLE001 - one broken plugin must not break every command
            print(f"g2g: warning: plugin {ep.name!r} ({ep.value}) failed to load and was skipped: "
                  f"{type(err).__name__}: {err}", file=sys.stderr)


def _import_builtin(kind: str, name: str) -> None:
    module = BUILTINS[kind][name]
    importlib.import_module(module)
    if name not in _entries[kind]:
        raise RegistryError(f"g2g/registry.py BUILTINS: module {module} does not register {kind} {name!r}")


def discover(kind: str | None = None) -> None:
    """Import every built-in module of ``kind`` (or of every kind), and the plugins, so all entries exist."""
    kinds = KINDS if kind is None else (kind,)
    for k in kinds:
        _check_kind(k)
        if k in _discovered:
            continue
        _discovered.add(k)
        for name in BUILTINS.get(k, {}):
            if name not in _entries[k]:
                _import_builtin(k, name)
    load_plugins()


def get(kind: str, name: str, where: str = "") -> Entry:
    """The entry for ``name``; an unknown name raises one message with the closest match.

    ``where`` says where the name came from, e.g. "conf/x.toml [bridge.cost]".
    """
    _check_kind(kind)
    load_plugins()
    if name not in _entries[kind] and name in BUILTINS.get(kind, {}):
        _import_builtin(kind, name)  # only the module of this name
    try:
        return _entries[kind][name]
    except KeyError:
        discover(kind)  # the kind's modules may install a finder (hand spec paths) or name it otherwise
        if name in _entries[kind]:
            return _entries[kind][name]
        found = _finders[kind](name) if kind in _finders else None
        if found is not None and found in _entries[kind]:
            return _entries[kind][found]
        known = sorted(_entries[kind])
        loc = f" in {where}" if where else ""
        raise RegistryError(
            f"unknown {kind.replace('_', ' ')} {name!r}{loc}{suggest(name, known)}; known: {', '.join(known) or '(none)'}"
        ) from None


def set_finder(kind: str, finder: Callable[[str], str | None]) -> None:
    """Let ``finder(name)`` register what an unknown ``name`` of ``kind`` stands for (e.g. a hand spec
    path, or a spec in a search folder) and return the registered name, or None."""
    _check_kind(kind)
    _finders[kind] = finder


def names(kind: str) -> list[str]:
    """Registered names of one kind, sorted: the built-ins' without importing them, the plugins', and any
    registered since (a hand spec path, a test's)."""
    _check_kind(kind)
    load_plugins()
    return sorted(set(BUILTINS.get(kind, {})) | set(_entries[kind]))


def describe(kind: str, name: str) -> str:
    """The one-line description of an entry; a built-in whose module is not imported yet is read from its
    source (the decorator's ``description=`` or the class docstring's first line), so listing stays light."""
    _check_kind(kind)
    if name not in _entries[kind] and name in BUILTINS.get(kind, {}):
        found = _description_in_source(BUILTINS[kind][name], kind, name)
        if found is not None:
            return found
    return get(kind, name).description


def _description_in_source(module: str, kind: str, name: str) -> str | None:
    """What ``@register(kind, name, ...)`` in ``module``'s file describes its class with, or None if not found there."""
    base = Path(__file__).parent.joinpath(*module.split(".")[1:])
    path = base / "__init__.py" if base.is_dir() else base.with_suffix(".py")
    try:
        tree = ast.parse(path.read_text(encoding="utf-8"))
    except (OSError, SyntaxError):
        return None
    for node in ast.walk(tree):
        if not isinstance(node, ast.ClassDef):
            continue
        for deco in node.decorator_list:
            if not (isinstance(deco, ast.Call) and getattr(deco.func, "id", getattr(deco.func, "attr", "")) == "register"):
                continue
            args = [a.value for a in deco.args if isinstance(a, ast.Constant)]
            if args[:2] != [kind, name]:
                continue
            for kw in deco.keywords:
                if kw.arg == "description" and isinstance(kw.value, ast.Constant):
                    return str(kw.value.value)
            doc = (ast.get_docstring(node) or "").strip()
            return doc.splitlines()[0].strip() if doc else ""
    return None


def entries(kind: str | None = None) -> list[Entry]:
    """All entries (of one kind, or of every kind), sorted by kind then name."""
    kinds = KINDS if kind is None else (kind,)
    out: list[Entry] = []
    for k in kinds:
        for n in names(k):
            out.append(get(k, n))
    return out


def name_of(config: Any, kind: str) -> str:
    """The registered name for a component Config: its ``name`` field, else the unique entry using its class."""
    explicit = getattr(config, "name", "")
    if explicit:
        return explicit
    discover(kind)
    matches = [e.name for e in _entries[kind].values() if e.config_cls is type(config)]
    if len(matches) == 1:
        return matches[0]
    raise RegistryError(f"cannot tell which {kind} a {type(config).__name__} configures; set its 'name' field")


def build(kind: str, config: Any, **kwargs: Any) -> Any:
    """Instantiate the component that ``config`` configures: ``cls(config, **kwargs)``."""
    entry = get(kind, name_of(config, kind))
    return entry.cls(config, **kwargs)
