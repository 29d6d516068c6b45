"""Plain-dataclass configs: TOML load/save, dotted overrides, and errors that say where.

A config is a tree of ``@dataclass`` classes. Each field carries a one-line
docstring (the string literal right below it), which becomes CLI help.
A field made with :func:`component` holds the Config of a registered component;
its TOML table names the component with ``name = "..."`` and gives that
component's own fields beside it::

    [bridge.cost]
    name = "gwh"
    num_samples = 10000

A preset may hold only its differences from others: ``extends = "base.toml"`` (or
a list, relative to the file) is read first (:func:`read_preset`).

Loading checks every key and type and fails with one :class:`ConfigError`
naming the file, the key and what is allowed. Saving writes the fully resolved
tree, and loading that file gives back an equal config.
"""

from __future__ import annotations

import ast
import copy
import dataclasses
import inspect
import math
import operator
import os
import re
import textwrap
import tomllib
import types
import typing
from pathlib import Path
from typing import Any, Literal, TypeVar, Union, get_args, get_origin

from g2g import registry
from g2g.atomic import atomic_write_text

T = TypeVar("T")


class ConfigError(ValueError):
    """A config that cannot be used; the message names the source, the key and what was expected."""


@dataclasses.dataclass
class ComponentConfig:
    """Base of every registered component's Config."""

    name: str = ""
    """Registered name of the component this configures."""


def component(kind: str, default: str) -> Any:
    """A dataclass field holding the Config of a registered ``kind`` component (default ``default``)."""

    def make() -> Any:
        return make_component_config(kind, default)

    return dataclasses.field(default_factory=make, metadata={"registry": kind})


def make_component_config(kind: str, name: str, where: str = "") -> Any:
    """The default Config of the registered component ``kind``/``name``."""
    entry = registry.get(kind, name, where=where)
    if entry.config_cls is None:
        raise ConfigError(f"{kind} {name!r} has no Config class and cannot be configured")
    cfg = entry.config_cls()
    if hasattr(cfg, "name"):
        cfg.name = name
    return cfg


def check_ranges(cfg: Any, **rules: str) -> None:
    """Raise ValueError naming the first field of ``cfg`` outside its range (call from ``__post_init__``).

    A rule is ``">0"``, ``">=0"``, ``"<=1"`` ... or an interval ``"[0,1]"``, ``"(0,1]"``, ``"[0,180)"``;
    on a tuple field it applies to every item. Every float field must also be finite (no nan/inf).
    """
    ops = {">": operator.gt, ">=": operator.ge, "<": operator.lt, "<=": operator.le}
    for fld in dataclasses.fields(cfg):
        value = getattr(cfg, fld.name)
        items = list(value) if isinstance(value, (tuple, list)) else [value]
        nums = [v for v in items if isinstance(v, (int, float)) and not isinstance(v, bool)]
        for v in nums:
            if isinstance(v, float) and not math.isfinite(v):
                raise ValueError(f"{fld.name!r} must be a finite number, got {value!r}")
        rule = rules.get(fld.name)
        if rule is None:
            continue
        m = re.fullmatch(r"([\[(])\s*([-\d.e]+)\s*,\s*([-\d.e]+)\s*([\])])", rule)
        for v in nums:
            if m:
                lo, hi = float(m[2]), float(m[3])
                ok = (v >= lo if m[1] == "[" else v > lo) and (v <= hi if m[4] == "]" else v < hi)
                want = f"in {rule}"
            else:
                op, bound = re.fullmatch(r"(>=|<=|>|<)\s*([-\d.e]+)", rule).groups()  # type: ignore[union-attr]
                ok = ops[op](v, float(bound))
                want = f"{op} {bound}"
            if not ok:
                raise ValueError(f"{fld.name!r} must be {want}, got {value!r}")


# ----------------------------------------------------------------------------- field docs


def field_docs(cls: type) -> dict[str, str]:
    """Field name -> its docstring (the string literal under the field), for this class and its bases."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        try:
            source = textwrap.dedent(inspect.getsource(klass))
        except (OSError, TypeError):
            continue
        tree = ast.parse(source)
        body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
        for node, nxt in zip(body, body[1:]):
            if (
                isinstance(node, ast.AnnAssign)
                and isinstance(node.target, ast.Name)
                and isinstance(nxt, ast.Expr)
                and isinstance(nxt.value, ast.Constant)
                and isinstance(nxt.value.value, str)
            ):
                docs[node.target.id] = " ".join(nxt.value.value.split())
    return docs


# ----------------------------------------------------------------------------- dict -> dataclass


def _type_name(tp: Any) -> str:
    origin = get_origin(tp)
    if origin is Literal:
        return " | ".join(repr(a) for a in get_args(tp))
    if origin in (Union, types.UnionType):
        return " | ".join(_type_name(a) for a in get_args(tp))
    if origin is not None:
        args = ", ".join(_type_name(a) for a in get_args(tp) if a is not Ellipsis)
        return f"{getattr(origin, '__name__', str(origin))}[{args}]"
    if tp is type(None):
        return "none"
    if dataclasses.is_dataclass(tp):
        return f"table ({tp.__name__})"
    return getattr(tp, "__name__", str(tp))


def _where(source: str, section: str, key: str | None = None) -> str:
    full = ".".join(p for p in (section, key) if p)
    return f"{source} [{full}]" if full else source


def _convert(value: Any, tp: Any, source: str, section: str, key: str) -> Any:
    """Check/convert one TOML value against a field type."""
    origin = get_origin(tp)
    args = get_args(tp)
    loc = _where(source, section, key)
    bad = ConfigError(f"wrong type for {key!r} in {loc}: expected {_type_name(tp)}, got {type(value).__name__} {value!r}")
    if tp is Any:
        return value
    if origin in (Union, types.UnionType):
        for arg in args:
            if arg is type(None):
                if value is None:
                    return None
                continue
            try:
                return _convert(value, arg, source, section, key)
            except ConfigError:
                continue
        raise bad
    if origin is Literal:
        if value in args:
            return value
        raise ConfigError(
            f"bad value {value!r} for {key!r} in {loc}{registry.suggest(value, args)}; allowed: "
            + ", ".join(repr(a) for a in args)
        )
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise bad
        return from_dict(tp, value, source, f"{section}.{key}" if section else key)
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise bad
    if tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise bad
    if tp is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
        raise bad
    if tp is str:
        if isinstance(value, str):
            return value
        raise bad
    if tp is Path:
        if isinstance(value, (str, Path)):
            return Path(value)
        raise bad
    if origin in (list, tuple):
        if not isinstance(value, (list, tuple)):
            raise bad
        if origin is tuple and args and (len(args) != 2 or args[1] is not Ellipsis):
            if len(value) != len(args):
                raise ConfigError(f"wrong length for {key!r} in {loc}: expected {len(args)} items, got {len(value)}")
            return tuple(_convert(v, a, source, section, f"{key}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
        item = args[0] if args else Any
        items = [_convert(v, item, source, section, f"{key}[{i}]") for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if origin is dict:
        if not isinstance(value, dict):
            raise bad
        vt = args[1] if len(args) == 2 else Any
        return {str(k): _convert(v, vt, source, section, f"{key}.{k}") for k, v in value.items()}
    if isinstance(tp, type) and isinstance(value, tp):
        return value
    raise bad


def from_dict(cls: type[T], data: dict[str, Any], source: str = "<dict>", section: str = "") -> T:
    """Build ``cls`` from a (TOML) dict, checking every key and type.

    ``source`` names the file (or "--set") and ``section`` the table, for messages.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"expected a table at {_where(source, section)}, got {type(data).__name__}")
    moved = getattr(cls, "MOVED_KEYS", None)
    if moved:
        data = _move_keys(data, moved, source, section)
    renamed = getattr(cls, "RENAMED_KEYS", None)
    if renamed:
        data = _rename_keys(data, renamed, source, section)
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        if key not in fields:
            allowed = ", ".join(fields)
            raise ConfigError(
                f"unknown key {key!r} in {_where(source, section)}{registry.suggest(key, fields)}; allowed: {allowed}"
            )
        fld = fields[key]
        kind = fld.metadata.get("registry")
        if kind is not None:
            kwargs[key] = _component_from_dict(kind, fld, value, source, f"{section}.{key}" if section else key)
        else:
            kwargs[key] = _convert(value, hints[key], source, section, key)
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as err:
        raise ConfigError(f"invalid config at {_where(source, section)}: {err}") from None


def _move_keys(data: dict[str, Any], moved: dict[str, tuple[str, str]], source: str, section: str) -> dict[str, Any]:
    """A table with keys that moved into a sub-table (``cls.MOVED_KEYS``: old key -> (table, key)) put there,
    so files written before the move and ``--set`` lines of the old name still load. Given in both places, the
    old key wins: it is what a user wrote or an old file holds, while the table is often the defaults merged in."""
    if not any(k in data for k in moved):
        return data
    data = dict(data)
    for old, (table, key) in moved.items():
        if old not in data:
            continue
        sub = data.get(table, {})
        if not isinstance(sub, dict):
            raise ConfigError(f"expected a table at {_where(source, f'{section}.{table}' if section else table)}, "
                              f"got {type(sub).__name__}")
        data[table] = {**sub, key: data.pop(old)}
    return data


def _rename_keys(data: dict[str, Any], renamed: dict[str, tuple[str, Any]], source: str, section: str) -> dict[str, Any]:
    """A table with keys that were renamed (``cls.RENAMED_KEYS``: old key -> (new key, old value -> new value), the
    function raising ValueError on a bad old value) given their new names, so that files written before the rename
    still load. Given both, the old key wins, as in :func:`_move_keys`."""
    if not any(k in data for k in renamed):
        return data
    data = dict(data)
    for old, (new, convert) in renamed.items():
        if old in data:
            value = data.pop(old)
            try:
                data[new] = convert(value)
            except ValueError as err:
                raise ConfigError(f"bad value {value!r} for {old!r} in {_where(source, section)} (now {new!r}): {err}") from None
    return data


def _component_from_dict(kind: str, fld: dataclasses.Field, value: Any, source: str, section: str) -> Any:
    if isinstance(value, str):  # shorthand: cost = "gwh"
        value = {"name": value}
    if not isinstance(value, dict):
        raise ConfigError(f"expected a table with a 'name' for {section!r} in {source}, got {value!r}")
    value = dict(value)
    default = fld.default_factory() if fld.default_factory is not dataclasses.MISSING else None  # type: ignore[misc]
    name = value.pop("name", getattr(default, "name", ""))
    if not isinstance(name, str) or not name:
        raise ConfigError(f"missing 'name' in {_where(source, section)}: which {kind} is this?")
    try:
        if isinstance(value.get("spec_path"), str) and value["spec_path"]:
            entry = registry.get(kind, value["spec_path"], where=_where(source, section))  # registers the file
            if entry.name != name:
                raise ConfigError(f"{_where(source, section)}: spec_path {value['spec_path']!r} defines {entry.name!r}, "
                                  f"not {name!r}; set name = {entry.name!r}")
        else:
            entry = registry.get(kind, name, where=_where(source, section))
    except registry.RegistryError as err:
        raise ConfigError(str(err)) from None
    if entry.config_cls is None:
        if value:
            raise ConfigError(f"{kind} {name!r} takes no options, got {sorted(value)} in {_where(source, section)}")
        return name
    cfg = from_dict(entry.config_cls, value, source, section)
    if hasattr(cfg, "name"):
        cfg.name = entry.name  # a name the registry resolved (e.g. a hand spec path) becomes the registered one
    if entry.name != name and hasattr(cfg, "spec_path") and not getattr(cfg, "spec_path"):
        cfg.spec_path = name
    return cfg


def from_dict_component(kind: str, table: dict[str, Any], source: str = "<dict>", section: str = "") -> Any:
    """The Config of a registered ``kind`` component from a table holding its ``name`` and options."""
    if not isinstance(table, dict) or not isinstance(table.get("name"), str) or not table["name"]:
        raise ConfigError(f"missing 'name' in {_where(source, section)}: which {kind} is this?")
    return _component_from_dict(kind, dataclasses.field(), table, source, section)


# ----------------------------------------------------------------------------- dataclass -> dict / TOML


def to_dict(cfg: Any) -> dict[str, Any]:
    """The config as plain TOML-able data (None-valued fields are left out)."""
    out: dict[str, Any] = {}
    for fld in dataclasses.fields(cfg):
        value = getattr(cfg, fld.name)
        if value is None:
            continue
        out[fld.name] = _plain(value)
    return out


def _plain(value: Any) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return to_dict(value)
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    return value


def _toml_key(key: str) -> str:
    return key if key.replace("_", "").replace("-", "").isalnum() else _toml_scalar(key)


def _toml_scalar(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if value != value:
            return "nan"
        if value in (float("inf"), float("-inf")):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        escaped = value.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n").replace("\t", "\\t")
        return f'"{escaped}"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml_scalar(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_scalar(v)}" for k, v in value.items()) + "}"
    raise TypeError(f"cannot write {type(value).__name__} to TOML")


def dumps_toml(data: dict[str, Any], _prefix: str = "") -> str:
    """Write nested dicts as TOML: scalars and lists inline, every dict as its own [table]."""
    lines = [f"{_toml_key(k)} = {_toml_scalar(v)}" for k, v in data.items() if not isinstance(v, dict)]
    blocks = ["\n".join(lines)] if lines else []
    for key, table in ((k, v) for k, v in data.items() if isinstance(v, dict)):
        name = f"{_prefix}.{_toml_key(key)}" if _prefix else _toml_key(key)
        blocks.append(f"[{name}]\n{dumps_toml(table, name)}".rstrip("\n"))
    return "\n\n".join(blocks) + "\n"


def to_toml(cfg: Any) -> str:
    """The fully resolved config as TOML text."""
    return dumps_toml(to_dict(cfg))


def save_config(cfg: Any, path: str | os.PathLike) -> None:
    """Save the resolved config as TOML (atomically)."""
    atomic_write_text(path, to_toml(cfg))


# ----------------------------------------------------------------------------- load + overrides


def read_toml(path: str | os.PathLike) -> dict[str, Any]:
    """Parse a TOML file; a syntax error names the file."""
    path = Path(path)
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"config file not found: {path}") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"cannot parse {path}: {err}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"cannot parse {path}: not UTF-8 text (a TOML file is UTF-8)") from None
    except OSError as err:  # a folder, unreadable
        raise ConfigError(f"cannot read {path}: {err.strerror or type(err).__name__}") from None


def anchor_paths(data: dict[str, Any], folder: Path) -> dict[str, Any]:
    """A config file's relative spec paths (``spec_path``, and a hand ``name`` that is a .toml path) made absolute
    from the file's own folder, as TOML tools resolve paths; ``--set`` values stay relative to the current one."""
    out: dict[str, Any] = {}
    for key, value in data.items():
        if isinstance(value, dict):
            value = anchor_paths(value, folder)
            name = value.get("name")
            if key.endswith("_hand") and isinstance(name, str) and name.endswith(".toml") and not Path(name).is_absolute():
                value = {**value, "name": str((folder / name).resolve())}
        elif key == "spec_path" and isinstance(value, str) and value and not Path(value).is_absolute():
            value = str((folder / value).resolve())
        out[key] = value
    return out


def read_preset(path: str | os.PathLike) -> dict[str, Any]:
    """A config TOML with its ``extends`` resolved, so a preset holds only its differences from another.

    ``extends = "base.toml"`` (or a list of such paths, relative to the file): each named file is read the
    same way and merged in order, then this file's own keys on top (later entries override earlier ones).
    A missing file or a cycle is one ConfigError line naming the file."""
    return _read_extending(Path(path), ())


def _read_extending(path: Path, chain: tuple[Path, ...]) -> dict[str, Any]:
    data = anchor_paths(read_toml(path), path.parent)  # each file's relative spec paths from its own folder
    parents = data.pop("extends", [])
    if isinstance(parents, str):
        parents = [parents]
    if not isinstance(parents, list) or not all(isinstance(p, str) for p in parents):
        raise ConfigError(f"{path}: key 'extends' must be a path or a list of paths (relative to the file), "
                          f"got {parents!r}")
    chain = chain + (path.resolve(),)
    merged: dict[str, Any] = {}
    for rel in parents:
        parent = path.parent / rel
        if parent.resolve() in chain:
            cycle = " -> ".join(str(p) for p in chain[chain.index(parent.resolve()):] + (parent.resolve(),))
            raise ConfigError(f"{path}: extends {rel!r}: a cycle ({cycle})")
        if not parent.is_file():
            raise ConfigError(f"{path}: extends {rel!r}: file not found: {parent}")
        merged = _merge(merged, _read_extending(parent, chain))
    return _merge(merged, data)


def parse_override(text: str) -> tuple[list[str], Any]:
    """'a.b.c=VALUE' -> (['a','b','c'], value). VALUE is TOML (1e-2, true, [1,2], "s") or a bare string."""
    if "=" not in text:
        raise ConfigError(f"bad override {text!r} for --set: expected KEY=VALUE, e.g. bridge.sigma=0.01")
    key, raw = text.split("=", 1)
    key, raw = key.strip(), raw.strip()
    if not key or any(not part for part in key.split(".")):
        raise ConfigError(f"bad override {text!r} for --set: empty key")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return key.split("."), value


def apply_overrides(data: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Set dotted keys in a config dict (a copy); the result is validated when the config is built."""
    out = copy.deepcopy(data)
    for text in overrides:
        parts, value = parse_override(text)
        node = out
        for part in parts[:-1]:
            child = node.get(part)
            if child is None:
                child = node[part] = {}
            if not isinstance(child, dict):
                raise ConfigError(f"bad override {text!r} for --set: {part!r} is not a table")
            node = child
        if parts[-1] == "name" and node.get("name") not in (None, value):
            node.clear()  # switching component: the old one's options do not apply
        node[parts[-1]] = value
    return out


def load_config(cls: type[T], path: str | os.PathLike | None = None, overrides: list[str] | None = None) -> T:
    """Defaults of ``cls``, updated by the TOML file at ``path`` (its ``extends`` resolved), then by ``--set``."""
    base = to_dict(cls())
    source = "defaults"
    before_load = getattr(cls, "before_load", None)  # a hook that must see raw keys first (e.g. search folders)
    if path is not None:
        file_data = read_preset(path)
        if before_load is not None:
            before_load(apply_overrides(file_data, [o for o in overrides or [] if "=" in o]), str(path))
        from_dict(cls, file_data, str(path))  # validate the file on its own, so errors name it
        base = _merge(base, file_data)
        source = str(path)
    if before_load is not None and path is None:
        before_load(apply_overrides(base, [o for o in overrides or [] if "=" in o]), source)
    if not overrides:
        return from_dict(cls, base, source)
    try:
        return from_dict(cls, apply_overrides(base, overrides), source)
    except ConfigError as err:
        raise ConfigError(f"{err} (after --set {' '.join(overrides)})") from None


def _merge(base: dict[str, Any], update: dict[str, Any]) -> dict[str, Any]:
    """Recursive dict update; a component table whose 'name' changes replaces the default wholesale."""
    out = dict(base)
    for key, value in update.items():
        old = out.get(key)
        if isinstance(value, dict) and isinstance(old, dict):
            if "name" in value and value.get("name") != old.get("name"):
                out[key] = dict(value)
            else:
                out[key] = _merge(old, value)
        else:
            out[key] = value
    return out
