"""Every import runs down the layers of g2g/layers.py: module-level and function-level imports, and modules
named by a string, walked with ast (nothing is imported)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import g2g
from g2g.layers import KNOWN_HIDDEN, KNOWN_UPWARD, LAYERS, NAMES_MODULES, rank, room_of

PACKAGE = Path(g2g.__file__).parent


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES: dict[str, Path] = {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _imports(module: str, path: Path) -> list[tuple[str, int, bool]]:
    """(imported g2g module, line, named by a string?) for every import in ``path``."""
    is_package = path.name == "__init__.py"
    out: list[tuple[str, int, bool]] = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno, False) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: from the package, up level - 1
                base = module.split(".") if is_package else module.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            # `from g2g.x import y`: y may be a submodule
            subs = [f"{target}.{a.name}" for a in node.names if f"{target}.{a.name}" in MODULES]
            out += [(t, node.lineno, False) for t in (subs or [target])]
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value in MODULES:
            if node.value != "g2g":
                out.append((node.value, node.lineno, True))
    return [(t, line, s) for t, line, s in out if t == "g2g" or t.startswith("g2g.")]


def _arrows() -> tuple[dict[tuple[str, str], list[str]], dict[tuple[str, str], list[str]]]:
    upward: dict[tuple[str, str], list[str]] = {}
    hidden: dict[tuple[str, str], list[str]] = {}
    for module, path in MODULES.items():
        for target, line, by_string in _imports(module, path):
            if by_string and module in NAMES_MODULES:
                continue
            where = f"{path.relative_to(PACKAGE.parent)}:{line}"
            if rank(room_of(target)) > rank(room_of(module)):
                upward.setdefault((module, target), []).append(where)
            if by_string and room_of(target) != room_of(module):
                hidden.setdefault((module, target), []).append(where)
    return upward, hidden


def test_every_room_has_a_layer() -> None:
    rooms = {room_of(m) for m in MODULES}
    declared = [r for layer in LAYERS for r in layer]
    assert len(declared) == len(set(declared)), "a room is in two layers"
    missing = sorted(rooms - set(declared))
    assert not missing, f"rooms in no layer of g2g/layers.py: {missing}"


def test_imports_run_down_the_layers(capsys: pytest.CaptureFixture[str]) -> None:
    upward, hidden = _arrows()
    with capsys.disabled():
        print("\nknown upward arrows (g2g/layers.py KNOWN_UPWARD):")
        for (a, b), why in KNOWN_UPWARD.items():
            print(f"  {a} -> {b}: {why}")
        print("known hidden imports (KNOWN_HIDDEN):")
        for (a, b), why in KNOWN_HIDDEN.items():
            print(f"  {a} -> {b!r}: {why}")
    new_up = {k: v for k, v in upward.items() if k not in KNOWN_UPWARD}
    assert not new_up, "imports that run up the layers of g2g/layers.py (move the code they need down):\n" + "\n".join(
        f"  {a} -> {b} ({', '.join(w)})" for (a, b), w in sorted(new_up.items()))
    new_hidden = {k: v for k, v in hidden.items() if k not in KNOWN_HIDDEN}
    assert not new_hidden, "modules of another room named by a string (import them, or register them):\n" + "\n".join(
        f"  {a} -> {b!r} ({', '.join(w)})" for (a, b), w in sorted(new_hidden.items()))


def test_known_arrows_still_exist() -> None:
    """An allow-list entry whose arrow is gone must be removed, so the list only shrinks."""
    upward, hidden = _arrows()
    assert not set(KNOWN_UPWARD) - set(upward), f"fixed, remove from KNOWN_UPWARD: {sorted(set(KNOWN_UPWARD) - set(upward))}"
    assert not set(KNOWN_HIDDEN) - set(hidden), f"fixed, remove from KNOWN_HIDDEN: {sorted(set(KNOWN_HIDDEN) - set(hidden))}"


def test_the_walk_sees_function_level_and_string_imports(tmp_path: Path) -> None:
    """The walker itself: an import inside a function, a relative one and a module named by string are found."""
    src = ("def f():\n    from g2g.cli import main\n"
           "from .evaluate import EvalError\n"
           "MODS = ['g2g.viz.rerun_log']\n")
    path = tmp_path / "fake.py"
    path.write_text(src)
    found = _imports("g2g.eval.fake", path)
    assert sorted(found) == [("g2g.cli", 2, False), ("g2g.eval.evaluate", 3, False), ("g2g.viz.rerun_log", 4, True)]
