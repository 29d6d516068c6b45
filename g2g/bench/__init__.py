"""Named benchmarks with machine-readable results: ``g2g bench NAME [--json] [--out FILE] [ARGS...]``.

A benchmark is one decorated function that takes its own command-line arguments and returns a dict of
figures (JSON-serialisable: numbers, strings, lists, dicts)::

    from g2g.bench import benchmark

    @benchmark("inference", "ms per grasp of the sampler at batch 1 / 64 / 512")
    def inference(argv: list[str]) -> dict:
        ap = argparse.ArgumentParser(prog="g2g bench inference")
        ...
        return {"ms_per_grasp": {...}}

:func:`run_benchmark` wraps the result with the machine (CPU model, cores, GPU, torch version, load),
the date and the arguments, so two result files from different versions can be put side by side by
:func:`compare` (``g2g bench --compare OLD.json NEW.json``). Built-in benchmarks live in the modules of
this package (every module is imported by :func:`load_builtin`); a name appears only once its function
exists.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import importlib
import json
import os
import platform
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import g2g

__all__ = ["Benchmark", "BENCHMARKS", "benchmark", "machine_info", "run_benchmark", "compare", "load_builtin"]



@dataclass
class Benchmark:
    """A registered benchmark: ``fn(argv) -> dict`` of figures."""

    name: str
    fn: Callable[[list[str]], dict]
    help: str = ""


BENCHMARKS: dict[str, Benchmark] = {}


def benchmark(name: str, help: str = "") -> Callable[[Callable[[list[str]], dict]], Callable[[list[str]], dict]]:
    """Register ``fn(argv: list[str]) -> dict`` as benchmark ``name`` (``g2g bench name``)."""

    def deco(fn: Callable[[list[str]], dict]) -> Callable[[list[str]], dict]:
        if name in BENCHMARKS and BENCHMARKS[name].fn is not fn:
            raise ValueError(f"benchmark {name!r} is already registered (by {BENCHMARKS[name].fn.__module__})")
        doc = (fn.__doc__ or "").strip()
        BENCHMARKS[name] = Benchmark(name, fn, help or (doc.splitlines()[0] if doc else ""))
        return fn

    return deco


def load_builtin() -> dict[str, Benchmark]:
    """Import every module of this package (except ``cli`` and ``_private`` ones): their decorated
    functions are the built-in benchmarks, so a new one is just a decorated function in a new file."""
    import pkgutil

    for mod in pkgutil.iter_modules(__path__):
        if mod.name != "cli" and not mod.name.startswith("_"):
            importlib.import_module(f"{__name__}.{mod.name}")
    return BENCHMARKS


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _git_commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=Path(__file__).resolve().parent,
                             capture_output=True, text=True, timeout=5)
        if out.returncode == 0:
            dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                                   cwd=Path(__file__).resolve().parent, capture_output=True, text=True, timeout=5)
            return out.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        pass
    return ""


def machine_info() -> dict[str, Any]:
    """Where a figure was measured: CPU model and cores, GPU (if any), versions, load, date (UTC)."""
    import numpy
    import torch

    from g2g.runtime import cpu_count  # light: g2g --help loads this module

    info: dict[str, Any] = {
        "date": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "cpu": _cpu_model(),
        "cores": cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "gpu": torch.cuda.get_device_name() if torch.cuda.is_available() else None,
        "gpu_count": torch.cuda.device_count() if torch.cuda.is_available() else 0,
        "torch": torch.__version__,
        "cuda": torch.version.cuda,
        "numpy": numpy.__version__,
        "python": platform.python_version(),
        "platform": platform.platform(),
        "g2g": g2g.__version__,
        "git": _git_commit(),
    }
    try:
        info["load_average"] = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        pass
    return info


def run_benchmark(name: str, argv: list[str] | None = None, quiet: bool = False) -> dict[str, Any]:
    """Run benchmark ``name`` with its arguments -> {'benchmark', 'args', 'machine', 'results', 'machine_after'}.

    ``quiet``: the benchmark's own printing goes to stderr (stdout is left for the JSON).
    """
    load_builtin()
    if name not in BENCHMARKS:
        raise KeyError(f"unknown benchmark {name!r}; available: {', '.join(sorted(BENCHMARKS))}")
    argv = list(argv or [])
    machine = machine_info()
    ctx = contextlib.redirect_stdout(sys.stderr) if quiet else contextlib.nullcontext()
    with ctx:
        results = BENCHMARKS[name].fn(argv)
    import torch

    machine["torch_threads"] = torch.get_num_threads()  # as the benchmark left it (it may set its own)
    out = {"benchmark": name, "args": argv, "machine": machine, "results": results}
    with contextlib.suppress(OSError):
        out["load_average_after"] = [round(x, 2) for x in os.getloadavg()]
    return json.loads(json.dumps(out, default=_jsonable))  # plain JSON types only


def _jsonable(v: Any) -> Any:
    try:
        import numpy as np

        if isinstance(v, np.generic):
            return v.item()
        if isinstance(v, np.ndarray):
            return v.tolist()
    except ImportError:
        pass
    if hasattr(v, "tolist"):
        return v.tolist()
    return str(v)


def _leaves(d: Any, prefix: str = "") -> dict[str, float]:
    out: dict[str, float] = {}
    if isinstance(d, dict):
        for k, v in d.items():
            out.update(_leaves(v, f"{prefix}.{k}" if prefix else str(k)))
    elif isinstance(d, list):
        for i, v in enumerate(d):
            out.update(_leaves(v, f"{prefix}[{i}]"))
    elif isinstance(d, (int, float)) and not isinstance(d, bool):
        out[prefix] = float(d)
    return out


def compare(old: dict[str, Any], new: dict[str, Any]) -> list[tuple[str, float | None, float | None, float | None]]:
    """Numeric figures of two :func:`run_benchmark` results side by side: (key, old, new, new / old)."""
    a, b = _leaves(old.get("results", old)), _leaves(new.get("results", new))
    rows = []
    for key in list(a) + [k for k in b if k not in a]:
        x, y = a.get(key), b.get(key)
        ratio = y / x if (x is not None and y is not None and x != 0) else None
        rows.append((key, x, y, ratio))
    return rows
