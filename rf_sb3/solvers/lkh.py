"""``lkh``: LKH-3 on the whole generalized problem, turned into an ATSP by the Noon-Bean transform.

Noon-Bean: the ``M`` mode nodes of each area form a zero-cost cycle ``v_0 -> v_1 -> ... -> v_0``;
the arc from ``v_a`` to a node ``w`` of another area costs ``D(v_{a+1}, w) + β``, i.e. a tour
that *enters* an area at ``v_s``, walks its cycle and leaves from ``v_{s-1}`` pays the original leg
out of ``v_s``. With ``β`` above the cost of any feasible plan, an optimal ATSP tour visits every
area's nodes consecutively and costs ``n·β + the plan's cost``; the mode of an area is the node the
tour enters it at. The order LKH finds is then given its exact modes by mode DP.

LKH is for research use only (see its licence).
"""

from __future__ import annotations

import numpy as np

from envs import Mission, Plan
from envs.mode_dp import mode_dp
from rf_sb3.solvers._common import SolverRun, enumerate_small
from rf_sb3.solvers._lkh_backend import run_lkh
from rf_sb3.solvers._nearest_kernels import nearest_neighbour


def noon_bean(D: np.ndarray, beta: float) -> np.ndarray:
    """The Noon-Bean ATSP of a generalized ATSP.

    :param D: ``(n, M, n, M)`` cost tensor
    :param beta: the constant added to every inter-area arc (above any feasible plan's cost)
    :return: ``(n·M, n·M)`` weights, node ``i·M + a``; ``inf`` marks forbidden intra-area arcs
    """
    n, m = D.shape[0], D.shape[1]
    succ = (np.arange(m) + 1) % m
    W = D[:, succ, :, :].reshape(n * m, n * m) + beta
    for i in range(n):
        blk = slice(i * m, (i + 1) * m)
        W[blk, blk] = np.inf
        if m > 1:
            W[i * m + np.arange(m), i * m + succ] = 0.0
    return W


def noon_bean_encode(order: np.ndarray, modes: np.ndarray, m: int) -> np.ndarray:
    """The transformed tour of a plan: enter each area at its mode's node, walk its cycle.

    :param order: ``(n,)`` areas in visiting order
    :param modes: ``(n,)`` their modes
    :param m: modes per area
    :return: ``(n·M,)`` node tour
    """
    return np.concatenate([int(i) * m + (int(a) + np.arange(m)) % m for i, a in zip(order, modes)])


def noon_bean_decode(tour: np.ndarray, n: int, m: int) -> tuple[np.ndarray, np.ndarray, bool]:
    """Decode a transformed tour: areas by first entry, each area's mode = the node it is entered at.

    :param tour: ``(n·M,)`` node tour, cyclic, starting anywhere
    :return: ``(order, modes, consistent)``; ``consistent`` is whether every area's nodes were visited
        consecutively along its zero-cost cycle (only then is the cost preserved exactly)
    """
    area = tour // m
    changes = np.flatnonzero(area != np.roll(area, 1))  # positions where another area begins
    if changes.size == 0:  # a single area
        return np.array([0], dtype=np.int64), np.array([tour[0] % m], dtype=np.int64), True
    rolled = np.roll(tour, -int(changes[0]))
    area = rolled // m
    entered = np.flatnonzero(area != np.roll(area, 1))
    order, first = np.unique(area[entered], return_index=True)
    pick = np.sort(first)
    order = area[entered][pick].astype(np.int64)
    modes = (rolled[entered][pick] % m).astype(np.int64)
    consistent = entered.size == n
    if consistent:
        consistent = bool(np.array_equal(rolled, noon_bean_encode(order, modes, m)))
    return order, modes, consistent


def solve_lkh(
    mission: Mission,
    *,
    cost_model: str = "transit",
    seed: int = 0,
    time_limit: float | None = None,
    runs: int = 1,
    max_candidates: int = 12,
    max_trials: int | None = None,
    fixed_modes: object = None,
) -> tuple[Plan, dict]:
    """LKH-3 on the Noon-Bean transform of the full problem, then exact mode DP on its order.

    :param mission: the mission
    :param cost_model: ``"transit"``, ``"mission"`` or ``"tsp"``
    :param seed: LKH seed
    :param time_limit: LKH ``TIME_LIMIT`` in seconds (``None``: bounded by ``runs`` x ``max_trials``;
        a binding limit makes the result depend on the machine's load)
    :param runs: LKH runs
    :param max_candidates: LKH candidate edges per node (``SYMMETRIC``); LKH's default 5 is too few
        for the transformed instances
    :param max_trials: LKH trials per run (``None``: the dimension ``n·M``)
    :param fixed_modes: fix every area's mode in advance: then a plain ATSP (see ``make_problem``)
    :return: ``(plan, info)``; ``info["consistent"]`` says whether LKH's tour was a valid transform tour
    """
    run = SolverRun.start(mission, cost_model, seed, fixed_modes)
    problem = run.problem
    n, m = problem.n, problem.m
    info: dict = {}
    if n <= 3 or n * m < 3:
        cost, order, modes = enumerate_small(problem)
        info.update(optimal=True, lower_bound=float(cost), consistent=True)
    else:
        if m == 1:
            W = problem.D[:, 0, :, 0].copy()
            np.fill_diagonal(W, 0.0)
        else:
            # β: the cost of a feasible plan (nearest neighbour + mode DP) plus one leg
            beta = float(mode_dp(problem.D, nearest_neighbour(problem.D, 0, 0))[0])
            beta += float(problem.D.max()) + 1e-9
            W = noon_bean(problem.D, beta)
        tour = run_lkh(
            W,
            runs=runs,
            max_candidates=max_candidates,
            max_trials=max_trials,
            time_limit=time_limit,
            seed=run.seed,
        )
        order, modes, consistent = noon_bean_decode(tour, n, m)
        if order.shape[0] != n:
            raise RuntimeError(f"LKH tour decoded to {order.shape[0]} of {n} areas")
        cost, modes = mode_dp(problem.D, order)
        info["consistent"] = consistent
    return run.finish(order, modes, info)
