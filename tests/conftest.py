"""Shared test settings."""

from __future__ import annotations

import pytest
import torch as th


@pytest.fixture(autouse=True, scope="session")
def _one_torch_thread():
    """Every test runs torch on one thread: the CI machine has 2 shared cores, where more threads
    only slow small models down (see docs/benchmarks.md)."""
    n = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(n)
