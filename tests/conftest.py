"""Shared test fixtures."""

from __future__ import annotations

import os
import re
import tempfile

import pytest

# A developer's running `g2g serve` must not take the suite's `g2g translate` calls (tests/test_serve.py turns it on).
os.environ["G2G_SERVE"] = "0"


@pytest.fixture(scope="module")
def one_torch_thread():
    """Small ops on a shared 2-core machine: intra-op threads only spin against other processes."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture
def terminal_sigint():
    """SIGINT as in a terminal: a suite run in the background (`nohup pytest &`, CI wrappers) inherits the shell's
    SIG_IGN, which training rightly keeps (g2g.train.trainer), so tests that send SIGINT install Python's handler."""
    import signal

    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


# ----------------------------------------------------------------------------- nothing left in the temp folder
# A CI run once died on "No space left on device" on a reused box: every run's leftovers add up. The suite's own
# files go under pytest's tmp_path (pyproject.toml keeps only failed tests' folders); this check fails the run when
# it leaves a folder of its own in the temp folder: g2g*, a package's mkdtemp prefix, or mkdtemp's default name.
_LEAK_PREFIXES = ("g2g", "dex_retargeting")
_MKDTEMP_DEFAULT = re.compile(r"tmp[a-z0-9_]{8}")


def _temp_folders() -> set[str]:
    root = tempfile.gettempdir()
    try:
        return {e.name for e in os.scandir(root) if e.is_dir(follow_symlinks=False)
                and (e.name.startswith(_LEAK_PREFIXES) or _MKDTEMP_DEFAULT.fullmatch(e.name))}
    except OSError:
        return set()


def pytest_sessionstart(session):
    if not hasattr(session.config, "workerinput"):  # the controller (or a serial run): before any worker starts
        session.config._g2g_temp_before = _temp_folders()


def pytest_sessionfinish(session, exitstatus):
    before = getattr(session.config, "_g2g_temp_before", None)
    if before is None or exitstatus != 0 or getattr(session.config.option, "collectonly", False):
        return
    left = sorted(_temp_folders() - before)
    if left:
        print(f"\nerror: the suite left {len(left)} folder(s) in {tempfile.gettempdir()}: {', '.join(left[:10])} "
              "(write under tmp_path, or remove what a library leaves)")
        session.exitstatus = 1
