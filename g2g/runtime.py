"""Facts about the process a run lives in, read in one place: cache folder, CPU count, torch device, distributed rank.

Everything else asks here instead of reading ``G2G_CACHE``, ``os.cpu_count()`` or ``RANK`` itself, so a
container limit, a torchrun launch or a moved cache is honoured everywhere at once. Importing this module
is cheap (no torch import at module level).
"""

from __future__ import annotations

import ctypes
import os
import re
import signal
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any


def cache_dir() -> Path:
    """The g2g cache folder: ``$G2G_CACHE``, else ``~/.cache/g2g`` (read at each call)."""
    return Path(os.environ.get("G2G_CACHE") or "~/.cache/g2g").expanduser()


def cpu_count() -> int:
    """CPUs this process may use: the affinity mask (which honours containers and taskset), capped by
    ``$G2G_CPUS`` when set. A parallel sweep sets it in each stage worker to that worker's share, so that a
    stage's own pools (the physics test's processes, synthesis jobs, torch threads) split the machine with the
    other workers instead of each taking all of it."""
    try:
        n = max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        n = max(1, os.cpu_count() or 1)
    cap = os.environ.get("G2G_CPUS", "").strip()
    if cap:
        if not cap.isdigit() or int(cap) < 1:
            raise ValueError(f"G2G_CPUS={cap!r}: expected a positive whole number of CPUs")
        n = min(n, int(cap))
    return n


class DeviceError(ValueError):
    """A device string torch cannot use here (unknown, or CUDA on a machine without it); one line."""


DEVICE_NAMES = "'auto', 'cpu', 'cuda', 'cuda:N' or 'mps'"


def check_device_name(name: str) -> str:
    """``name`` if it is a device string g2g understands (whatever this machine has), else DeviceError."""
    if not re.fullmatch(r"auto|cpu|cuda(:\d+)?|mps|", str(name)):
        raise DeviceError(f"bad device {name!r}: expected {DEVICE_NAMES}")
    return name


def resolve_device(name: str = "auto") -> Any:
    """A ``torch.device`` for a config's device string: 'auto' = this rank's CUDA device when present, else CPU."""
    import torch

    if name in ("", "auto"):
        if torch.cuda.is_available():
            return torch.device("cuda", dist_info().local_rank % max(1, torch.cuda.device_count()))
        return torch.device("cpu")
    try:
        device = torch.device(name)
    except RuntimeError:
        raise DeviceError(f"bad device {name!r}: expected {DEVICE_NAMES}") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise DeviceError(f"device {name!r} asked for, but torch sees no CUDA device (use --device cpu or 'auto')")
    return device


@dataclass(frozen=True)
class DistInfo:
    """Where this process sits in a torchrun launch (rank 0 of 1 when not launched by torchrun)."""

    rank: int = 0
    local_rank: int = 0
    world_size: int = 1

    @property
    def is_main(self) -> bool:
        """Rank 0: the process that writes checkpoints, logs and metrics."""
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world_size > 1


def dist_info() -> DistInfo:
    """Rank, local rank and world size from torchrun's environment variables."""
    def read(key: str, default: int) -> int:
        try:
            return int(os.environ.get(key, default))
        except ValueError:
            return default

    return DistInfo(rank=read("RANK", 0), local_rank=read("LOCAL_RANK", 0), world_size=read("WORLD_SIZE", 1))


def die_with_parent(parent: int | None = None, sig: int | None = None) -> None:
    """Make this (worker) process exit when its parent dies, even by SIGKILL.

    Linux: prctl(PR_SET_PDEATHSIG, sig) (default SIGTERM; the sweep runner's workers take SIGKILL). Always also a daemon thread that polls the parent's pid every
    second and exits the process once it has changed: the only guard where prctl is unavailable, and the
    backstop where a library imported later (SAPIEN, torch) handles or blocks SIGTERM. ``parent``: the pid the
    parent passed in (``initargs=(os.getpid(),)``); without it a worker whose parent died while it was still
    starting would take its new parent (init) for the real one and never exit.
    """
    if parent is None:
        parent = os.getppid()
    elif os.getppid() != parent:
        os._exit(1)  # the parent died while this worker was starting
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        PR_SET_PDEATHSIG = 1
        death = int(signal.SIGTERM if sig is None else sig)
        if libc.prctl(PR_SET_PDEATHSIG, death, 0, 0, 0) == 0 and os.getppid() != parent:
            os._exit(1)  # the parent died before prctl took effect
    except (OSError, AttributeError):
        pass

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, name="g2g-parent-watch", daemon=True).start()
