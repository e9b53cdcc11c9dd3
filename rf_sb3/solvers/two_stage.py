"""``two_stage``: a TSP tour over the area centers (LKH-3), then the exact modes for that order."""

from __future__ import annotations

import numpy as np

from envs import Mission, Plan
from envs.mode_dp import mode_dp
from rf_sb3.solvers._common import SolverRun
from rf_sb3.solvers._lkh_backend import run_lkh


def center_tour(centers: np.ndarray, *, seed: int = 0, runs: int = 1, max_candidates: int = 5) -> np.ndarray:
    """A (near-)optimal Euclidean TSP tour over points by LKH-3 (exact order for ``n ≤ 3``).

    :param centers: ``(n, 2)`` points
    :param seed: LKH seed
    :param runs: LKH runs
    :param max_candidates: LKH candidates per node
    :return: ``(n,)`` order
    """
    n = centers.shape[0]
    if n <= 3:
        return np.arange(n, dtype=np.int64)
    W = np.linalg.norm(centers[:, None, :] - centers[None, :, :], axis=-1)
    return run_lkh(W, runs=runs, max_candidates=max_candidates, symmetric_candidates=False, seed=seed)


def two_stage_order(
    centers: np.ndarray, D: np.ndarray, *, seed: int = 0, runs: int = 1, both_directions: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """``two_stage``'s tour on a mission's cost tensor: the center TSP, then the exact modes (and
    the reversed tour when cheaper).

    :param centers: ``(n, 2)`` area centers
    :param D: ``(n, M, n, M)`` the mission's cost tensor (``make_problem(...).D``)
    :param seed: LKH seed
    :param runs: LKH runs on the center TSP
    :param both_directions: also try the reversed center tour (the mode problem is asymmetric)
    :return: ``(order, modes)``, ``(n,)`` each
    """
    order = center_tour(centers, seed=seed, runs=runs)
    cost, modes = mode_dp(D, order)
    if both_directions and len(order) > 2:
        rev = order[::-1].copy()
        cost_r, modes_r = mode_dp(D, rev)
        if cost_r < cost:
            order, modes = rev, modes_r
    return order, modes


def solve_two_stage(
    mission: Mission,
    *,
    cost_model: str = "transit",
    seed: int = 0,
    time_limit: float | None = None,
    runs: int = 1,
    both_directions: bool = True,
    fixed_modes: object = None,
) -> tuple[Plan, dict]:
    """TSP over the centers, then the exact mode DP on that order.

    :param mission: the mission
    :param cost_model: ``"transit"``, ``"mission"`` or ``"tsp"``
    :param seed: LKH seed
    :param time_limit: unused (the center TSP takes milliseconds); accepted for a uniform interface
    :param runs: LKH runs on the center TSP
    :param both_directions: also try the reversed center tour (the mode problem is asymmetric)
    :param fixed_modes: fix every area's mode in advance (see ``make_problem``)
    :return: ``(plan, info)``
    """
    run = SolverRun.start(mission, cost_model, seed, fixed_modes)
    order, modes = two_stage_order(
        mission.centers, run.problem.D, seed=run.seed, runs=runs, both_directions=both_directions
    )
    return run.finish(order, modes)
