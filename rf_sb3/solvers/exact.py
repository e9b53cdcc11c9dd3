"""``exact``: proven-optimal plans — Held-Karp over areas x modes (numba), or CP-SAT beyond its reach."""

from __future__ import annotations

import os
import time

import numpy as np

from envs import Mission, Plan
from envs.mode_dp import mode_dp
from rf_sb3.solvers._common import Problem, SolverRun, check_positive, enumerate_small
from rf_sb3.solvers._held_karp_kernels import held_karp_class

#: default largest ``n`` for Held-Karp (memory ``2^(n-1) · (n-1) · M · 8`` bytes: 214 MB at n = 18)
DEFAULT_MAX_N = 18
BACKENDS = ("auto", "held_karp", "cpsat")
#: CP-SAT worker threads when ``OMP_NUM_THREADS`` does not say
DEFAULT_WORKERS = 2


def default_workers() -> int:
    """CP-SAT's worker threads by default: ``OMP_NUM_THREADS`` when it is a positive integer
    (``OMP_NUM_THREADS=1``: one thread, as the benchmark harness gives), else :data:`DEFAULT_WORKERS`."""
    try:
        n = int(os.environ.get("OMP_NUM_THREADS", ""))
    except ValueError:
        return DEFAULT_WORKERS
    return n if n > 0 else DEFAULT_WORKERS


def root_mode_classes(
    D: np.ndarray, root: int = 0, rtol: float = 1e-12
) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """Group the root area's modes whose incoming legs differ only by a constant.

    If ``D[i, c, root, a] = D[i, c, root, rep] + off[a]`` for every ``(i ≠ root, c)``, the closing
    leg of a tour into ``a`` can be charged as a leg into ``rep`` plus ``off[a]``, so Held-Karp runs
    once per class instead of once per mode. In the geometric cost models the incoming leg depends
    only on the entry corner (plus the mode's coverage length in ``"mission"``), so there are ``K``
    classes (one in ``"tsp"``); for an arbitrary tensor the classes fall back to single modes.

    :param D: ``(n, M, n, M)`` cost tensor
    :param root: the root area
    :return: list of ``(rep, members (r,), offsets (r,))``
    """
    n, m = D.shape[0], D.shape[1]
    others = [i for i in range(n) if i != root]
    cols = D[others][:, :, root, :].reshape(-1, m)  # (rows, M)
    scale = max(1.0, float(np.abs(cols).max()))
    left = list(range(m))
    classes = []
    while left:
        rep = left[0]
        diff = cols - cols[:, rep : rep + 1]
        same = [a for a in left if np.ptp(diff[:, a]) <= rtol * scale]
        offs = np.array([diff[0, a] for a in same])
        classes.append((rep, np.array(same, dtype=np.int64), offs))
        left = [a for a in left if a not in same]
    return classes


def held_karp(problem: Problem, upper: float = np.inf) -> tuple[float, np.ndarray, np.ndarray]:
    """Optimal tour of a problem by Held-Karp over areas x modes (area 0 is the root).

    :param problem: the problem (``n ≥ 2``)
    :param upper: any upper bound on the optimum (prunes states; ``inf`` for none)
    :return: ``(cost, order, modes)``
    """
    D = problem.D
    n, m = problem.n, problem.m
    f = np.empty((1 << (n - 1), n - 1, m))
    best = (np.inf, np.arange(n, dtype=np.int64), np.zeros(n, dtype=np.int64))
    for rep, members, offs in root_mode_classes(D):
        # first leg from the root in any member mode a, charged with its offset off[a]
        first = D[0, members, 1:, :] + offs[:, None, None]  # (r, n-1, M)
        arg = np.argmin(first, axis=0)
        init = np.ascontiguousarray(np.take_along_axis(first, arg[None], axis=0)[0])
        init_arg = np.ascontiguousarray(members[arg])
        cost, order, modes = held_karp_class(D, init, init_arg, int(rep), float(upper), f)
        if cost < best[0]:
            best = (cost, order, modes)
    return best


def _cpsat_model(D: np.ndarray, scale: float):
    """The CP-SAT model of a problem: ``AddCircuit`` over mode nodes (self-loop = mode not used),
    one mode per area, and an area-level circuit linked to the mode arcs; leg costs ``round(D · scale)``.

    :return: ``(model, used, x)``: ``used[u]`` whether mode node ``u = i·M + a`` is visited,
        ``x[u, v]`` the literal of the arc ``u → v``
    """
    from ortools.sat.python import cp_model

    n, m = D.shape[0], D.shape[1]
    model = cp_model.CpModel()
    arcs = []
    used = [model.NewBoolVar(f"use{u}") for u in range(n * m)]
    area_arcs: dict[tuple[int, int], list] = {}
    x = {}
    obj = []
    for i in range(n):
        for a in range(m):
            u = i * m + a
            arcs.append((u, u, used[u].Not()))
            for j in range(n):
                if j == i:
                    continue
                for b in range(m):
                    v = j * m + b
                    lit = model.NewBoolVar("")
                    x[u, v] = lit
                    arcs.append((u, v, lit))
                    area_arcs.setdefault((i, j), []).append(lit)
                    obj.append(round(D[i, a, j, b] * scale) * lit)
    model.AddCircuit(arcs)
    for i in range(n):
        model.AddExactlyOne(used[i * m : (i + 1) * m])
    y_arcs = []
    for (i, j), lits in area_arcs.items():
        y = model.NewBoolVar("")
        model.Add(sum(lits) == y)
        y_arcs.append((i, j, y))
    model.AddCircuit(y_arcs)
    model.Minimize(sum(obj))
    return model, used, x


def _cpsat_hint(model, used: list, x: dict, order: np.ndarray, modes: np.ndarray, m: int) -> None:
    """Hint a tour (its mode nodes and arcs) to the model."""
    n = len(order)
    succ = {
        int(order[t]) * m + int(modes[t]): int(order[(t + 1) % n]) * m + int(modes[(t + 1) % n])
        for t in range(n)
    }
    for u in range(len(used)):
        model.AddHint(used[u], u in succ)
    for (u, v), lit in x.items():
        model.AddHint(lit, succ.get(u) == v)


def _cpsat(
    problem: Problem, time_limit: float, seed: int, workers: int, hint: tuple[np.ndarray, np.ndarray] | None
) -> tuple[float, np.ndarray, np.ndarray, bool, float]:
    """CP-SAT on the problem (:func:`_cpsat_model`); costs are scaled to integers.

    :return: ``(cost, order, modes, optimal, lower_bound)``; ``lower_bound`` accounts for rounding
    """
    from ortools.sat.python import cp_model

    D = problem.D
    n, m = problem.n, problem.m
    finite = D.transpose(0, 2, 1, 3)[~np.eye(n, dtype=bool)]
    scale = 1e7 / max(1e-12, float(finite.max()))
    model, used, x = _cpsat_model(D, scale)
    if hint is not None:
        _cpsat_hint(model, used, x, hint[0], hint[1], m)
    solver = cp_model.CpSolver()
    solver.parameters.max_time_in_seconds = float(time_limit)
    solver.parameters.num_workers = int(workers)
    solver.parameters.random_seed = int(seed)
    status = solver.Solve(model)
    if status not in (cp_model.OPTIMAL, cp_model.FEASIBLE):
        raise RuntimeError(
            f"CP-SAT found no plan within time_limit={time_limit} s (status {solver.StatusName(status)})"
        )
    succ = {u: v for (u, v), lit in x.items() if solver.Value(lit)}
    order, u = [], next(iter(succ))
    for _ in range(n):
        order.append(u // m)
        u = succ[u]
    order_a = np.array(order, dtype=np.int64)
    # the circuit's modes are optimal for its order up to rounding; re-solve them exactly
    cost, modes_a = mode_dp(D, order_a)
    bound = (solver.BestObjectiveBound() - 0.5 * n) / scale
    return cost, order_a, modes_a, status == cp_model.OPTIMAL, min(bound, cost)


def solve_exact(
    mission: Mission,
    *,
    cost_model: str = "transit",
    seed: int = 0,
    time_limit: float | None = None,
    backend: str = "auto",
    max_n: int = DEFAULT_MAX_N,
    workers: int | None = None,
    fixed_modes: object = None,
) -> tuple[Plan, dict]:
    """Proven-optimal plan.

    :param mission: the mission
    :param cost_model: ``"transit"``, ``"mission"`` or ``"tsp"``
    :param seed: CP-SAT random seed (Held-Karp is deterministic)
    :param time_limit: CP-SAT wall-clock limit in seconds (default 60); Held-Karp ignores it (its
        run time is fixed by ``n``: about 0.2 s at n = 15 here)
    :param backend: ``"held_karp"``, ``"cpsat"`` or ``"auto"`` (Held-Karp up to ``max_n``, else CP-SAT)
    :param max_n: the largest ``n`` Held-Karp accepts (memory grows as ``2^n``)
    :param workers: CP-SAT worker threads; ``None``: :func:`default_workers` (``OMP_NUM_THREADS``
        when set, else 2); Held-Karp and enumeration run one thread
    :param fixed_modes: fix every area's mode in advance (see ``make_problem``)
    :return: ``(plan, info)`` with ``optimal`` (proven), ``lower_bound``, ``backend``, ``time_s``
        and, for CP-SAT, ``workers`` (the threads it ran);
        CP-SAT's optimality and bound hold up to integer rounding of ``1e-7`` of the largest leg per leg
    :raises ValueError: for an unknown backend, or ``backend="held_karp"`` with ``n > max_n``
    """
    t0 = time.perf_counter()
    if backend not in BACKENDS:
        raise ValueError(f"option 'backend' must be one of {list(BACKENDS)}, got {backend!r}")
    check_positive("max_n", max_n, integer=True)
    check_positive("time_limit", time_limit, allow_none=True)
    if workers is None:
        workers = default_workers()
    check_positive("workers", workers, integer=True)
    run = SolverRun.start(mission, cost_model, seed, fixed_modes, t0=t0)
    problem, seed = run.problem, run.seed
    n = problem.n
    if backend == "auto":
        backend = "held_karp" if n <= max_n else "cpsat"
    if backend == "held_karp" and n > max_n:
        raise ValueError(
            f"exact (held_karp) supports n <= max_n={max_n} areas, got n={n}: memory grows as 2^n "
            f"({(1 << (n - 1)) * (n - 1) * problem.m * 8 / 1e9:.1f} GB here); "
            "raise max_n or use backend='cpsat'"
        )
    info: dict = {"backend": backend}
    if n <= 4:
        cost, order, modes = enumerate_small(problem)
        optimal, bound = True, cost
        info["backend"] = "enumeration"
    elif backend == "held_karp":
        from rf_sb3.solvers.local_search import local_search

        upper = local_search(problem, restarts=2, seed=seed)[0]
        cost, order, modes = held_karp(problem, upper=upper * (1 + 1e-9) + 1e-12)
        optimal, bound = True, cost
    else:
        from rf_sb3.solvers.local_search import local_search

        ub_cost, ub_order, ub_modes, _ = local_search(problem, restarts=10, seed=seed)
        cost, order, modes, optimal, bound = _cpsat(
            problem, 60.0 if time_limit is None else time_limit, seed, workers, (ub_order, ub_modes)
        )
        info["workers"] = int(workers)
        if ub_cost < cost:
            cost, order, modes = ub_cost, ub_order, ub_modes
    info.update(optimal=bool(optimal), lower_bound=float(bound))
    return run.finish(order, modes, info)
