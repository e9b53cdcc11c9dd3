"""The fixed inputs of a local search on a problem: neighbour lists, candidate matrix, reverse modes."""

from __future__ import annotations

import numpy as np

import envs
from envs import Mission
from rf_sb3.solvers._common import Problem


def neighbour_lists(D: np.ndarray, k: int | None) -> np.ndarray:
    """``(n, k')`` the ``k`` areas nearest to each area (cheapest leg over all modes, either
    direction), nearest first; ``k' = min(k, n - 1)``, every other area for ``k=None``."""
    n = D.shape[0]
    kk = n - 1 if k is None else min(int(k), n - 1)
    d = D.min(axis=(1, 3))
    d = np.minimum(d, d.T)
    np.fill_diagonal(d, np.inf)
    return np.ascontiguousarray(np.argsort(d, axis=1, kind="stable")[:, :kk], dtype=np.int64)


def candidate_matrix(D: np.ndarray, k: int | None) -> np.ndarray:
    """``(n, n)`` bool: ``near[i, j]`` if ``j`` is among the ``k`` areas nearest to ``i`` or the other
    way round (see :func:`neighbour_lists`); all ``True`` for ``k=None`` or ``k ≥ n - 1``."""
    n = D.shape[0]
    if k is None or k >= n - 1:
        return np.ones((n, n), dtype=np.bool_)
    idx = neighbour_lists(D, k)
    near = np.zeros((n, n), dtype=np.bool_)
    near[np.arange(n)[:, None], idx] = True
    return near | near.T


def reverse_modes(mission: Mission, problem: Problem) -> np.ndarray:
    """``(n, M')`` for every area and solver mode, the mode whose entry and exit points are closest
    to that mode's exit and entry (the same path flown backwards, where the geometry has one).

    Only a heuristic for the modes of a reversed segment: a move's cost is exact whatever it says.
    """
    entries, exits, _ = envs.mode_geometry(mission, problem.cost_model)
    n = problem.n
    rows = np.arange(n)[:, None]
    ent = entries.reshape(n, -1, 2)[rows, problem.mode_map]  # (n, M', 2)
    ext = exits.reshape(n, -1, 2)[rows, problem.mode_map]
    mis = np.linalg.norm(ent[:, None, :, :] - ext[:, :, None, :], axis=-1)  # [i, a, b]: entry b vs exit a
    mis = mis + np.linalg.norm(ext[:, None, :, :] - ent[:, :, None, :], axis=-1)
    return np.ascontiguousarray(np.argmin(mis, axis=2), dtype=np.int64)
