"""``mode_dp``: the exact best modes (entry corner, pattern) for a given order.

:func:`solve_mode_dp` is the registered solver; :func:`exact_modes_plan` is the same step on a
problem the caller already built (:func:`rf_sb3.solvers.make_problem`), for refining many orders of
one mission (the planner's ``refine="mode_dp"`` and the modes of its tour decodes).
"""

from __future__ import annotations

import numpy as np

from envs import Mission, Plan
from envs.mode_dp import mode_dp
from rf_sb3.solvers._common import Problem, SolverRun, check_order, to_plan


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


def exact_modes_plan(mission: Mission, problem: Problem, order: np.ndarray, info: dict | None = None) -> Plan:
    """The plan of ``order`` with the exact best modes for it (the mode DP on ``problem.D``).

    :param mission: the mission
    :param problem: its problem (:func:`rf_sb3.solvers.make_problem`, in the plan's cost model)
    :param order: ``(n,)`` visiting order, a permutation of the areas (not checked)
    :param info: the plan's ``info``
    :return: the plan, priced by the geometry (``envs.make_plan``)
    """
    order = np.ascontiguousarray(order, dtype=np.int64)
    _, modes = mode_dp(problem.D, order)
    return to_plan(mission, problem, order, modes, info=info)
