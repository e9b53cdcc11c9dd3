"""Mode geometry of a mission and the ``K·P`` mode cost tensor ``D[i, a, j, b]``."""

from __future__ import annotations

import numpy as np

from envs.geometry import N_PATTERNS, mode_points
from envs.mission import Mission

COST_MODELS: tuple[str, ...] = ("transit", "mission", "tsp")


def check_cost_model(cost_model: str) -> str:
    """Return ``cost_model`` or raise ``ValueError`` naming the valid ones."""
    if cost_model not in COST_MODELS:
        raise ValueError(f"unknown cost_model {cost_model!r}; choose one of {list(COST_MODELS)}")
    return cost_model


def mode_geometry(mission: Mission, cost_model: str = "transit") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Entry points, exit points and coverage lengths of every mode of every area.

    Cost model ``"tsp"`` treats areas as points: entry = exit = center and zero coverage.
    Cached on the (immutable) mission.

    :return: ``entries (n, K, P, 2)``, ``exits (n, K, P, 2)``, ``lengths (n, K, P)``
    """
    check_cost_model(cost_model)
    if cost_model == "tsp":
        shape = (mission.n_areas, mission.n_corners, N_PATTERNS, 2)
        pts = np.broadcast_to(mission.centers[:, None, None, :], shape)
        return pts, pts, np.zeros(shape[:-1])
    cache = mission.__dict__.setdefault("_mode_cache", {})
    if "modes" not in cache:
        entries, exits, lengths = mode_points(mission.corners, mission.sweep_width)
        for a in (entries, exits, lengths):
            a.setflags(write=False)
        cache["modes"] = (entries, exits, lengths)
    return cache["modes"]


def mode_cost_tensor(mission: Mission, cost_model: str = "transit") -> np.ndarray:
    """The generalized-ATSP cost tensor over modes ``a = k * P + z``.

    ``D[i, a, j, b] = ‖entry(j, b) − exit(i, a)‖₂``; in the ``"mission"`` cost model the coverage
    length ``ℓ(j, b)`` of the destination mode is added, so a closed tour's cost
    ``Σ_t D[π_t, a_t, π_{t+1}, a_{t+1}]`` is transit + coverage. Diagonal blocks ``D[i, :, i, :]``
    are computed but never used by a tour.

    :param mission: the mission
    :param cost_model: ``"transit"``, ``"mission"`` or ``"tsp"`` (areas as points)
    :return: ``(n, M, n, M)`` float64 with ``M = K * P``
    """
    entries, exits, lengths = mode_geometry(mission, cost_model)
    n = mission.n_areas
    ent = entries.reshape(n, -1, 2)
    ext = exits.reshape(n, -1, 2)
    # in place, one (n, M, n, M) array at a time (8x faster than a (..., 2) difference at n = 200)
    d = ent[None, None, :, :, 0] - ext[:, :, None, None, 0]
    dy = ent[None, None, :, :, 1] - ext[:, :, None, None, 1]
    d *= d
    dy *= dy
    d += dy
    del dy
    np.sqrt(d, out=d)
    if cost_model == "mission":
        d += lengths.reshape(n, -1)[None, None, :, :]
    return d
