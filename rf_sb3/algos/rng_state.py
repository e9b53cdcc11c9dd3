"""The process-wide python, numpy and torch RNG states, read and restored together."""

from __future__ import annotations

import random
from typing import Any

import numpy as np
import torch as th


def global_rng_states() -> tuple[Any, ...]:
    """``(python, numpy, torch CPU, torch CUDA or None)`` states of the global generators."""
    cuda = th.cuda.get_rng_state_all() if th.cuda.is_available() and th.cuda.is_initialized() else None
    return random.getstate(), np.random.get_state(), th.get_rng_state(), cuda  # noqa: NPY002 (the global state itself)


def set_global_rng_states(states: tuple[Any, ...]) -> None:
    """Restore what :func:`global_rng_states` returned."""
    py, npy, torch_cpu, cuda = states
    random.setstate(py)
    np.random.set_state(npy)  # noqa: NPY002
    th.set_rng_state(torch_cpu)
    if cuda is not None:
        th.cuda.set_rng_state_all(cuda)
