"""Output paths, checked before the work: a result computed for minutes must not die at its last line on a
path that could never be written (an existing file where a folder is needed, or the reverse, or a read-only
folder)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


class OutputPathError(ValueError):
    """An output path that cannot be written; the message names the argument and the path."""


def check_output(path: str | os.PathLike, arg: str, folder: bool = False) -> Path:
    """``path`` (a file, or with ``folder`` a folder) if it can be written, else OutputPathError naming ``arg``.

    Missing parent folders are fine (writers create them); the nearest existing one must be a writable folder,
    tried by creating (and removing) a temporary file in it, which also catches read-only file systems."""
    path = Path(path)
    if folder and path.exists() and not path.is_dir():
        raise OutputPathError(f"{arg} {path}: is a file; expected a folder")
    if not folder and path.is_dir():
        raise OutputPathError(f"{arg} {path}: is a folder; expected a file path")
    base = path if folder and path.is_dir() else path.parent
    while not base.exists() and not base.is_symlink():
        base = base.parent
    if not base.is_dir():
        raise OutputPathError(f"{arg} {path}: {base} is a file, not a folder")
    try:
        with tempfile.TemporaryFile(dir=base):
            pass
    except OSError as err:
        raise OutputPathError(f"{arg} {path}: cannot write in {base} ({err.strerror or type(err).__name__})") from None
    return path


def beside(input_path: str | os.PathLike, name: str) -> Path:
    """Default output ``name`` beside an input file, unless that file lies in a data root (a folder above it holds
    manifest.json): a command run on stored grasps must not add files to the dataset, so then the current folder."""
    input_path = Path(input_path)
    in_root = any((parent / "manifest.json").is_file() for parent in input_path.resolve().parents)
    return Path(name) if in_root else input_path.with_name(name)
