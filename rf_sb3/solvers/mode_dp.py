"""``mode_dp``: the exact best modes (entry corner, pattern) for a given order."""

from __future__ import annotations

import time

import numpy as np

from envs import Mission, Plan
from rf_sb3.solvers import _kernels
from rf_sb3.solvers._common import check_seed, make_problem, to_plan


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
    t0 = time.perf_counter()
    check_seed(seed)
    problem = make_problem(mission, cost_model, fixed_modes)
    n = problem.n
    if order is None:
        order_a = np.arange(n, dtype=np.int64)
    else:
        order_a = np.asarray(order)
        if order_a.shape != (n,) or not np.issubdtype(order_a.dtype, np.integer):
            raise ValueError(f"option 'order' must be an integer array of shape ({n},), got {order_a.shape}")
        if not np.array_equal(np.sort(order_a), np.arange(n)):
            raise ValueError(f"option 'order' must be a permutation of the {n} areas")
        order_a = order_a.astype(np.int64)
    _, modes = _kernels.mode_dp(problem.D, order_a)
    info = {
        "optimal": False,
        "optimal_for_order": True,
        "lower_bound": None,
        "time_s": time.perf_counter() - t0,
    }
    return to_plan(mission, problem, order_a, modes, info), info
