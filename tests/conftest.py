"""Shared test fixtures."""

from __future__ import annotations

import os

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
