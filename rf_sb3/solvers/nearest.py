"""``nearest``: nearest-neighbour orders over modes, each given its exact modes by mode DP."""

from __future__ import annotations

import numpy as np

from envs import Mission, Plan
from envs.mode_dp import mode_dp
from rf_sb3.solvers._common import SolverRun, check_positive
from rf_sb3.solvers._nearest_kernels import nearest_neighbour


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
    leg; repeated from ``starts`` first (area, mode) pairs, each order re-solved by exact mode DP; best
    kept.

    :param mission: the mission
    :param cost_model: ``"transit"``, ``"mission"`` or ``"tsp"``
    :param seed: picks the first (area, mode) pairs (area 0 in mode 0 is always one of them)
    :param time_limit: unused; accepted for a uniform interface
    :param starts: number of first (area, mode) pairs tried (the multi-start count)
    :param fixed_modes: fix every area's mode in advance (see ``make_problem``)
    :return: ``(plan, info)``
    """
    check_positive("starts", starts, integer=True)
    run = SolverRun.start(mission, cost_model, seed, fixed_modes)
    rng = np.random.default_rng(run.seed)
    problem = run.problem
    n, m = problem.n, problem.m
    pairs = np.arange(n * m)
    chosen = np.concatenate([[0], rng.permutation(pairs[1:])[: starts - 1]])
    best = (np.inf, None, None)
    for p in chosen:
        order = nearest_neighbour(problem.D, int(p) // m, int(p) % m)
        cost, modes = mode_dp(problem.D, order)
        if cost < best[0]:
            best = (cost, order, modes)
    return run.finish(best[1], best[2], {"starts": len(chosen)})
