"""``nearest``: nearest-neighbour orders over modes, each given its exact modes by mode DP."""

from __future__ import annotations

import time

import numpy as np

from envs import Mission, Plan
from rf_sb3.solvers import _kernels
from rf_sb3.solvers._common import check_positive, check_seed, make_problem, to_plan


def solve_nearest(
    mission: Mission,
    *,
    cost_model: str = "transit",
    seed: int = 0,
    time_limit: float | None = None,
    starts: int = 8,
    fixed_modes: object = None,
) -> tuple[Plan, dict]:
    """Greedy construction: from the current exit go to the unvisited area and mode with the cheapest
    leg; repeated from ``starts`` (area, mode) pairs, each order re-solved by exact mode DP; best kept.

    :param mission: the mission
    :param cost_model: ``"transit"``, ``"mission"`` or ``"tsp"``
    :param seed: picks the start pairs (area 0 in mode 0 is always one of them)
    :param time_limit: unused; accepted for a uniform interface
    :param starts: number of start (area, mode) pairs
    :param fixed_modes: fix every area's mode in advance (see ``make_problem``)
    :return: ``(plan, info)``
    """
    t0 = time.perf_counter()
    check_positive("starts", starts, integer=True)
    rng = np.random.default_rng(check_seed(seed))
    problem = make_problem(mission, cost_model, fixed_modes)
    n, m = problem.n, problem.m
    pairs = np.arange(n * m)
    chosen = np.concatenate([[0], rng.permutation(pairs[1:])[: starts - 1]])
    best = (np.inf, None, None)
    for p in chosen:
        order = _kernels.nearest_neighbour(problem.D, int(p) // m, int(p) % m)
        cost, modes = _kernels.mode_dp(problem.D, order)
        if cost < best[0]:
            best = (cost, order, modes)
    info = {"optimal": False, "lower_bound": None, "starts": len(chosen), "time_s": time.perf_counter() - t0}
    return to_plan(mission, problem, best[1], best[2], info), info
