"""Locks of a data root: one synthesis run per share of its pairs, and one manifest writer at a time.

Why: shards of one dataset (``g2g data synth --shard I/N`` on many machines) write into one shared root,
while two runs over the same pairs would synthesise each pair twice and race on its file. A run
holds ``ROOT/.synth-locks/shard-I-of-N.lock`` (an exclusive ``flock``, released by the kernel when the
process ends, so a killed run leaves no stale lock); it refuses to start while a run of the same
share, or of any share of another split (whose pairs overlap), holds its lock. An unsharded run is
shard 0/1: it overlaps every other. ``flock`` on NFS is emulated with byte-range locks by Linux,
so the lock also holds between machines on a shared file system that supports locking.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import re
import socket
import time
from pathlib import Path
from typing import IO, Iterable, Iterator

from g2g.data.storage import DatasetError

LOCK_DIR = ".synth-locks"
_NAME = re.compile(r"shard-(\d+)-of-(\d+)(?:\.hands-([^/]+))?\.lock")
_HAND_SEP = "+"


def _try_lock(fh: IO[str]) -> bool:
    try:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    return True


def _holder(path: Path) -> str:
    try:
        info = json.loads(path.read_text() or "{}")
        return f"pid {info['pid']} on {info['host']} since {info['since']}"
    except (OSError, ValueError, KeyError, TypeError):
        return "another process"


@contextlib.contextmanager
def root_lock(root: Path, name: str) -> Iterator[None]:
    """Hold ``ROOT/.synth-locks/NAME`` exclusively for the block (waits for another holder)."""
    folder = Path(root) / LOCK_DIR
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / name, "a") as fh:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh.fileno(), fcntl.LOCK_UN)


@contextlib.contextmanager
def synth_lock(root: Path, shard: tuple[int, int] | None = None,
               hands: Iterable[str] | None = None) -> Iterator[None]:
    """Hold the lock of ``shard`` (index, count; None: the whole root) of ``hands`` (None: every hand) of
    ``root`` for the block, or raise DatasetError (one line) when a run over overlapping pairs holds one.
    Runs over disjoint hands never overlap: a sweep's data stages (one per hand) share a root."""
    index, count = shard or (0, 1)
    mine_hands = None if hands is None else sorted(set(hands))
    if mine_hands is not None and any(_HAND_SEP in h or "/" in h or not h for h in mine_hands):
        raise ValueError(f"synth_lock: hand names must be non-empty without {_HAND_SEP!r} or '/', got {mine_hands}")
    folder = Path(root) / LOCK_DIR
    folder.mkdir(parents=True, exist_ok=True)
    tag = "" if mine_hands is None else ".hands-" + _HAND_SEP.join(mine_hands)
    mine = folder / f"shard-{index}-of-{count}{tag}.lock"
    with root_lock(root, "guard.lock"):  # one run at a time checks and takes its lock
        for other in sorted(folder.glob("shard-*-of-*.lock")):
            m = _NAME.fullmatch(other.name)
            if m is None or other == mine:
                continue
            i, n = int(m.group(1)), int(m.group(2))
            if n == count and count > 1 and i != index:  # another share of the same split: disjoint pairs
                continue
            theirs = None if m.group(3) is None else set(m.group(3).split(_HAND_SEP))
            if mine_hands is not None and theirs is not None and not theirs & set(mine_hands):
                continue  # other hands: disjoint pairs
            with open(other, "a") as probe:
                if not _try_lock(probe):
                    what = ("the whole root" if n == 1 else f"shard {i}/{n}") + (
                        f" for {', '.join(sorted(theirs))}" if theirs is not None else "")
                    raise DatasetError(f"{root}: another g2g data synth is writing {what} ({_holder(other)}), whose pairs "
                                       f"overlap {'these' if shard else 'this run'}'s; wait for it to finish or use another --out")
                fcntl.flock(probe.fileno(), fcntl.LOCK_UN)
        fh = open(mine, "a+")
        if not _try_lock(fh):
            fh.close()
            what = f"shard {index}/{count}" if shard else "it"
            raise DatasetError(f"{root}: another g2g data synth is writing {what} ({_holder(mine)}); "
                               "wait for it to finish or use another --out")
        fh.seek(0)
        fh.truncate()
        fh.write(json.dumps({"pid": os.getpid(), "host": socket.gethostname(),
                             "since": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}))
        fh.flush()
    try:
        yield
    finally:
        fcntl.flock(fh.fileno(), fcntl.LOCK_UN)
        fh.close()


def parse_shard(text: str) -> tuple[int, int]:
    """'I/N' -> (I, N) with 0 <= I < N (ValueError naming the expected form otherwise)."""
    m = re.fullmatch(r"\s*(\d+)\s*/\s*(\d+)\s*", str(text))
    if m is None or not 0 <= int(m.group(1)) < int(m.group(2)):
        raise ValueError(f"--shard {text!r}: expected I/N with 0 <= I < N (e.g. --shard 0/4 ... 3/4, "
                         "or --shard $SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT)")
    return int(m.group(1)), int(m.group(2))


def shard_of(pairs: list, index: int, count: int) -> list:
    """Shard ``index`` of ``count`` of an ordered pair list: the index-th of ``count`` contiguous, near-equal
    blocks (objects come first in the order, so an object's hands stay on one machine and share its SDF grid)."""
    n = len(pairs)
    return pairs[index * n // count:(index + 1) * n // count]
