"""Hand models: a URDF plus a small TOML hand spec (see docs/add_a_hand.md).

Importing this package registers every spec in ``g2g/hands/specs/`` as a registry
entry of kind ``"hand"`` (name = the spec's ``name``; class :class:`HandModel`,
Config :class:`HandConfig`). Third-party spec files register with
:func:`register_hand_spec`; :func:`load_hand` takes a registered name or a spec path.
"""

from __future__ import annotations

import os
import tomllib
from pathlib import Path

import torch

from g2g import registry
from g2g.hands.model import HandConfig, HandModel
from g2g.hands.spec import (
    KEYPOINT_NAMES,
    HandSpec,
    HandSpecError,
    load_spec,
    register_spec_path,
    registered_spec_paths,
    spec_path_for,
)

SPECS_DIR = Path(__file__).resolve().parent / "specs"
URDF_DIR = Path(__file__).resolve().parent / "urdf"

__all__ = [
    "HandConfig",
    "HandModel",
    "HandSpec",
    "HandSpecError",
    "KEYPOINT_NAMES",
    "add_hand_folder",
    "find_hand",
    "hand_folders",
    "load_hand",
    "load_spec",
    "register_hand_spec",
    "registered_spec_paths",
    "spec_path_for",
    "SPECS_DIR",
    "URDF_DIR",
]


def register_hand_spec(path: str | Path) -> str:
    """Check a hand spec file and register its hand (kind "hand", name = the spec's name); returns the name.

    Registering the same file twice is a no-op; another file under a taken name is an error.
    """
    spec = load_spec(path)
    register_spec_path(spec.name, spec.path)
    registry.add("hand", spec.name, HandModel, HandConfig, spec.description or f"hand from {spec.path.name}")
    return spec.name


def load_hand(
    name_or_spec_path: str | Path,
    device: str | torch.device = "cpu",
    dtype: torch.dtype = torch.float32,
    config: HandConfig | None = None,
) -> HandModel:
    """A HandModel from a registered name ("allegro") or a spec file path (registered on the way).

    ``config`` gives non-default options (surface points, seed, ...); its name is ignored.
    """
    name = registry.get("hand", str(name_or_spec_path)).name  # a spec path or a folder spec registers here
    cfg = HandConfig(name=name) if config is None else HandConfig(**{**vars(config), "name": name, "spec_path": ""})
    return HandModel(cfg, device=device, dtype=dtype)


HAND_PATH_ENV = "G2G_HAND_PATH"
"""Environment variable: folders of hand spec files (separated by ':'), searched for unknown hand names."""

_folders: list[Path] = []


def add_hand_folder(folder: str | Path) -> None:
    """Search ``folder`` for hand spec files when a hand name is not registered (config key hand_path)."""
    path = Path(folder).expanduser().resolve()
    if not path.is_dir():
        raise HandSpecError(f"hand spec folder {folder} does not exist; expected a folder of hand spec .toml files")
    if path not in _folders:
        _folders.append(path)


def hand_folders() -> list[Path]:
    """Folders searched for hand specs: those added by add_hand_folder, then $G2G_HAND_PATH's."""
    env = [Path(p).expanduser() for p in os.environ.get(HAND_PATH_ENV, "").split(os.pathsep) if p]
    return [*_folders, *(p for p in env if p.is_dir())]


def find_hand(name: str) -> str | None:
    """Register what an unknown hand name stands for: a spec file path, or ``NAME.toml`` (or a spec
    whose ``name`` is NAME) in a hand folder. Returns the registered name, or None."""
    path = Path(name).expanduser()
    if path.is_file() or name.endswith(".toml"):
        return register_hand_spec(path) if path.is_file() or path.suffix == ".toml" else None
    for folder in hand_folders():
        if (folder / f"{name}.toml").is_file():
            return register_hand_spec(folder / f"{name}.toml")
        for spec in sorted(folder.glob("*.toml")):
            try:
                declared = tomllib.loads(spec.read_text()).get("name")
            except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError):
                continue
            if declared == name:
                return register_hand_spec(spec)
    return None


def _register_builtins() -> None:
    for path in sorted(SPECS_DIR.glob("*.toml")):
        register_hand_spec(path)


_register_builtins()
registry.set_finder("hand", find_hand)
