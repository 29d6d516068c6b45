"""Names -> (class, Config) for every pluggable component kind.

Registering is one decorator in the component's own file::

    @register("cost", "gwh", config=GWHCostConfig)
    class GWHCost(OTCost):
        \"\"\"1 - IoU of 3D grasp-wrench hulls.\"\"\"

Built-ins are found by importing every module of the kind's package (so a new
file in ``g2g/costs/`` registers itself); external packages register through the
``g2g.plugins`` entry-point group, whose entries are modules to import.
"""

from __future__ import annotations

import difflib
import importlib
import pkgutil
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Any, Callable

KINDS: tuple[str, ...] = ("hand", "object_set", "cost", "point_encoder", "bridge_net", "sampler", "baseline", "metric",
                          "physics_engine")

# Kinds that were split or renamed -> what to use instead (a plugin registering the old kind is told).
_RENAMED_KINDS: dict[str, str] = {
    "backbone": "point_encoder (hand point-cloud encoders, [vae.encoder]) or bridge_net (bridge networks, "
                "[bridge.backbone] / [diffusion.backbone])",
}

# Package whose modules are imported to discover the built-ins of each kind.
_BUILTIN_PACKAGES: dict[str, str] = {
    "hand": "g2g.hands",
    "object_set": "g2g.objects",
    "cost": "g2g.costs",
    "point_encoder": "g2g.models",
    "bridge_net": "g2g.models",
    "sampler": "g2g.bridge",
    "baseline": "g2g.baselines",
    "metric": "g2g.eval",
    "physics_engine": "g2g.physics.engines",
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


def discover(kind: str | None = None) -> None:
    """Import built-in modules (and plugins) so that their decorators have run."""
    global _plugins_loaded
    kinds = KINDS if kind is None else (kind,)
    for k in kinds:
        _check_kind(k)
        if k in _discovered:
            continue
        _discovered.add(k)
        package_name = _BUILTIN_PACKAGES[k]
        try:
            package = importlib.import_module(package_name)
        except ModuleNotFoundError as err:
            if err.name == package_name:  # that room of the house is not built yet
                continue
            raise
        for info in pkgutil.walk_packages(getattr(package, "__path__", []), prefix=package_name + "."):
            importlib.import_module(info.name)
    if not _plugins_loaded:
        _plugins_loaded = True
        for ep in entry_points(group=PLUGIN_GROUP):
            try:
                ep.load()
            except Exception as err:  # noqa: BLE001 - one broken plugin must not break every command
                import sys

                print(f"g2g: warning: plugin {ep.name!r} ({ep.value}) failed to load and was skipped: "
                      f"{type(err).__name__}: {err}", file=sys.stderr)


def get(kind: str, name: str, where: str = "") -> Entry:
    """The entry for ``name``; an unknown name raises one message with the closest match.

    ``where`` says where the name came from, e.g. "conf/x.toml [bridge.cost]".
    """
    _check_kind(kind)
    discover(kind)
    try:
        return _entries[kind][name]
    except KeyError:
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
    """Registered names of one kind, sorted."""
    _check_kind(kind)
    discover(kind)
    return sorted(_entries[kind])


def entries(kind: str | None = None) -> list[Entry]:
    """All entries (of one kind, or of every kind), sorted by kind then name."""
    kinds = KINDS if kind is None else (kind,)
    out: list[Entry] = []
    for k in kinds:
        for n in names(k):
            out.append(_entries[k][n])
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
