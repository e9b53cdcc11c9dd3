"""``mode_dp``: the exact best modes (entry corner, pattern) for a given order."""

from __future__ import annotations

import numpy as np

from envs import Mission, Plan
from envs.mode_dp import mode_dp
from rf_sb3.solvers._common import SolverRun, check_order


def solve_mode_dp(
    mission: Mission,
    *,
    cost_model: str = "transit",
    seed: int = 0,
    time_limit: float | None = None,
    order: np.ndarray | None = None,
    fixed_modes: object = None,
) -> tuple[Plan, dict]:
    """Exact modes for a fixed order: shortest cycle through the cyclic layered graph, ``O(n·M³)``.

    :param mission: the mission
    :param cost_model: ``"transit"``, ``"mission"`` or ``"tsp"``
    :param seed: unused (deterministic); accepted for a uniform interface
    :param time_limit: unused; accepted for a uniform interface
    :param order: ``(n,)`` visiting order, a permutation of the areas (default ``0 .. n-1``)
    :param fixed_modes: fix every area's mode in advance (see ``make_problem``)
    :return: ``(plan, info)``; ``info["optimal"]`` is ``False`` (optimal for the order only)
    """
    run = SolverRun.start(mission, cost_model, seed, fixed_modes)
    n = run.problem.n
    order_a = np.arange(n, dtype=np.int64) if order is None else check_order("order", order, n)
    _, modes = mode_dp(run.problem.D, order_a)
    return run.finish(order_a, modes, {"optimal_for_order": True})
