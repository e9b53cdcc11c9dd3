"""``ortools``: OR-Tools routing with one disjunction over the mode nodes of each area.

A generic-VRP-solver reference. One vehicle; area 0 is split into a *start* copy and an *end*
copy of each of its modes, tied by pickup-and-delivery pairs (the tour leaves area 0 in the mode
it returns to); every other area is one mandatory disjunction over its ``M`` mode nodes. Costs are
scaled to integers; the plan's cost is recomputed from the geometry. Guided local search runs
until ``time_limit`` (or ``solution_limit`` solutions, which makes the run deterministic).
"""

from __future__ import annotations

import time

import numpy as np

from envs import Mission, Plan
from envs.mode_dp import mode_dp
from rf_sb3.solvers._common import SolverRun, check_positive, enumerate_small

_INT_SCALE = 1_000_000


def solve_ortools(
    mission: Mission,
    *,
    cost_model: str = "transit",
    seed: int = 0,
    time_limit: float | None = 2.0,
    solution_limit: int | None = None,
    polish: bool = False,
    fixed_modes: object = None,
) -> tuple[Plan, dict]:
    """OR-Tools routing (path-cheapest-arc start, guided local search).

    :param mission: the mission
    :param cost_model: ``"transit"``, ``"mission"`` or ``"tsp"``
    :param seed: unused by OR-Tools routing (deterministic for a ``solution_limit``); accepted for
        a uniform interface
    :param time_limit: search time in seconds (``None`` needs ``solution_limit``)
    :param solution_limit: stop after this many solutions (deterministic)
    :param polish: re-solve the modes of OR-Tools' order by exact mode DP
    :param fixed_modes: fix every area's mode in advance (see ``make_problem``)
    :return: ``(plan, info)``
    """
    t0 = time.perf_counter()
    check_positive("time_limit", time_limit, allow_none=True)
    check_positive("solution_limit", solution_limit, allow_none=True, integer=True)
    if time_limit is None and solution_limit is None:
        raise ValueError(
            "ortools needs option 'time_limit' or 'solution_limit' (guided local search never stops)"
        )
    run = SolverRun.start(mission, cost_model, seed, fixed_modes, t0=t0)
    problem = run.problem
    D = problem.D
    n, m = problem.n, problem.m
    if n <= 3:
        cost, order, modes = enumerate_small(problem)
        return run.finish(order, modes, {"optimal": True, "lower_bound": float(cost)})
    C, area, mode = _node_costs(D)
    order, modes = _route(C, area, mode, n, m, time_limit, solution_limit)
    order_a = np.array(order, dtype=np.int64)
    modes_a = np.array(modes, dtype=np.int64)
    if order_a.shape[0] != n or order_a[0] != 0:
        raise RuntimeError(
            f"OR-Tools route decoded to {order_a.tolist()}, expected all {n} areas from area 0"
        )
    if polish:
        _, modes_a = mode_dp(D, order_a)
    return run.finish(order_a, modes_a)


def _node_costs(D: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The routing graph of a problem and its integer arc costs.

    Nodes: 0 the depot, ``1 .. M`` start copies of area 0's modes, then the modes of areas
    ``1 .. n-1``, then end copies of area 0's modes; forbidden arcs cost ``1000 x`` the scale.

    :return: ``(C, area, mode)``: ``(N, N)`` int64 costs, and each node's area and mode (``-1``
        for the depot; ``n`` for an end copy)
    """
    n, m = D.shape[0], D.shape[1]
    n_nodes = 1 + (n + 1) * m
    area = np.empty(n_nodes, dtype=np.int64)
    mode = np.empty(n_nodes, dtype=np.int64)
    area[0], mode[0] = -1, -1
    area[1:] = np.repeat(np.arange(n + 1), m)
    mode[1:] = np.tile(np.arange(m), n + 1)
    start_nodes = np.arange(1, 1 + m)
    end_nodes = np.arange(1 + n * m, 1 + (n + 1) * m)
    scale = _INT_SCALE / max(1e-12, float(D.transpose(0, 2, 1, 3)[~np.eye(n, dtype=bool)].max()))
    big = 1000 * _INT_SCALE
    C = np.full((n_nodes, n_nodes), big, dtype=np.int64)
    inner = np.arange(1 + m, 1 + n * m)  # nodes of areas 1..n-1
    Di = np.rint(D * scale).astype(np.int64)
    ai, mi = area[inner], mode[inner]
    sub = Di[ai[:, None], mi[:, None], ai[None, :], mi[None, :]]
    sub[ai[:, None] == ai[None, :]] = big
    C[np.ix_(inner, inner)] = sub
    C[np.ix_(start_nodes, inner)] = Di[0][np.arange(m)[:, None], ai[None, :], mi[None, :]]
    C[np.ix_(inner, end_nodes)] = Di[ai[:, None], mi[:, None], 0, np.arange(m)[None, :]]
    C[0, start_nodes] = 0
    C[end_nodes, 0] = 0
    return C, area, mode


def _route(
    C: np.ndarray,
    area: np.ndarray,
    mode: np.ndarray,
    n: int,
    m: int,
    time_limit: float | None,
    solution_limit: int | None,
) -> tuple[list[int], list[int]]:
    """OR-Tools routing on the graph of :func:`_node_costs`: one vehicle, one disjunction per area,
    area 0's start and end copies tied by pickup-and-delivery pairs.

    :return: ``(order, modes)`` of the route, start copy of area 0 first
    """
    from ortools.constraint_solver import pywrapcp, routing_enums_pb2

    start_nodes = np.arange(1, 1 + m)
    end_nodes = np.arange(1 + n * m, 1 + (n + 1) * m)
    manager = pywrapcp.RoutingIndexManager(C.shape[0], 1, 0)
    routing = pywrapcp.RoutingModel(manager)
    Cl = C.tolist()

    def arc_cost(i: int, j: int) -> int:
        return Cl[manager.IndexToNode(i)][manager.IndexToNode(j)]

    cb = routing.RegisterTransitCallback(arc_cost)
    routing.SetArcCostEvaluatorOfAllVehicles(cb)
    for i in range(1, n):
        routing.AddDisjunction([manager.NodeToIndex(int(u)) for u in range(1 + i * m, 1 + (i + 1) * m)])
    routing.AddDisjunction([manager.NodeToIndex(int(u)) for u in start_nodes])
    routing.AddDisjunction([manager.NodeToIndex(int(u)) for u in end_nodes])
    solver = routing.solver()
    for s, e in zip(start_nodes, end_nodes):
        si, ei = manager.NodeToIndex(int(s)), manager.NodeToIndex(int(e))
        routing.AddPickupAndDelivery(si, ei)
        solver.Add(routing.ActiveVar(si) == routing.ActiveVar(ei))
    params = pywrapcp.DefaultRoutingSearchParameters()
    params.first_solution_strategy = routing_enums_pb2.FirstSolutionStrategy.PATH_CHEAPEST_ARC
    params.local_search_metaheuristic = routing_enums_pb2.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH
    if time_limit is not None:
        params.time_limit.FromMilliseconds(max(1, round(1000 * time_limit)))
    if solution_limit is not None:
        params.solution_limit = int(solution_limit)
    sol = routing.SolveWithParameters(params)
    if sol is None:
        raise RuntimeError(f"OR-Tools found no plan (status {routing.status()})")
    order, modes = [], []
    idx = routing.Start(0)
    while not routing.IsEnd(idx):
        node = manager.IndexToNode(idx)
        if 1 <= node < 1 + n * m:
            order.append(int(area[node]))
            modes.append(int(mode[node]))
        idx = sol.Value(routing.NextVar(idx))
    return order, modes
