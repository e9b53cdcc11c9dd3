"""``local_search``: iterated local search over the order, every move scored with exact mode DP.

Moves (numba kernel :func:`rf_sb3.solvers._kernels.descent`): or-opt of segments of 1 to
``max_seg`` areas (length 1 = relocate), forward or reversed, and 2-opt segment reversal. A move is
scored exactly in ``O(M²)`` (or-opt) or ``O(M³)`` (2-opt) from prefix/suffix min-plus vectors,
with one area (the anchor) held in its current optimal mode and all other modes re-optimised;
after each applied move the modes are re-solved by the full mode DP. Between descents the best
tour is perturbed by a random double bridge (``n ≥ 8``) or random segment reversals (smaller
``n``); a perturbed tour replaces the best only if its descent ends strictly better.
"""

from __future__ import annotations

import time

import numpy as np

from envs import Mission, Plan
from rf_sb3.solvers import _kernels
from rf_sb3.solvers._common import Problem, check_positive, check_seed, enumerate_small, make_problem, to_plan

INITS = ("nearest", "two_stage", "random")


def _perturb(order: np.ndarray, rng: np.random.Generator, kicks: int, near: np.ndarray | None) -> np.ndarray:
    """``kicks`` random or-opt moves: a segment of 1-3 areas, reversed with probability 1/2, moved
    next to a random candidate neighbour of its first area (anywhere if ``near`` is ``None``)."""
    out = order
    n = order.shape[0]
    for _ in range(kicks):
        L = int(rng.integers(1, min(3, n - 2) + 1))
        s = int(rng.integers(0, n - L + 1))
        seg = out[s : s + L]
        rest = np.concatenate([out[:s], out[s + L :]])
        if near is not None:
            cands = np.flatnonzero(near[seg[0]][rest])
        if near is None or cands.size == 0:
            p = int(rng.integers(0, rest.shape[0] + 1))
        else:
            p = int(cands[rng.integers(cands.size)]) + int(rng.integers(2))  # before or after it
        if rng.random() < 0.5:
            seg = seg[::-1]
        out = np.concatenate([rest[:p], seg, rest[p:]])
    return out.astype(np.int64)


def _changed(old: np.ndarray, new: np.ndarray) -> np.ndarray:
    """``(n,)`` by area: whether its predecessor or successor differs between two tours."""
    n = old.shape[0]
    succ_old = np.empty(n, dtype=np.int64)
    succ_new = np.empty(n, dtype=np.int64)
    succ_old[old] = np.roll(old, -1)
    succ_new[new] = np.roll(new, -1)
    diff = succ_old != succ_new
    out = diff.copy()
    out[succ_old[diff]] = True
    out[succ_new[diff]] = True
    return out


def candidate_matrix(D: np.ndarray, k: int | None) -> np.ndarray:
    """``(n, n)`` bool: ``near[i, j]`` if ``j`` is among the ``k`` areas nearest to ``i`` (cheapest
    leg over all modes, either direction); all ``True`` for ``k=None`` or ``k ≥ n - 1``."""
    n = D.shape[0]
    if k is None or k >= n - 1:
        return np.ones((n, n), dtype=np.bool_)
    d = D.min(axis=(1, 3))
    d = np.minimum(d, d.T)
    np.fill_diagonal(d, np.inf)
    idx = np.argsort(d, axis=1, kind="stable")[:, :k]
    near = np.zeros((n, n), dtype=np.bool_)
    near[np.arange(n)[:, None], idx] = True
    return near | near.T


def _initial_order(problem: Problem, init: str, rng: np.random.Generator) -> np.ndarray:
    n = problem.n
    if init == "random":
        return rng.permutation(n).astype(np.int64)
    if init == "two_stage":
        from rf_sb3.solvers.two_stage import center_tour

        return center_tour(problem.centers, seed=int(rng.integers(1 << 30)))
    return _kernels.nearest_neighbour(problem.D, int(rng.integers(n)), 0)


def local_search(
    problem: Problem,
    *,
    restarts: int = 20,
    seed: int = 0,
    time_limit: float | None = None,
    max_seg: int = 3,
    use_2opt: bool = True,
    anchors: int = 3,
    kicks: int = 2,
    accept: float = 0.01,
    neighbours: int | None = 10,
    local_kicks: bool = False,
    init: str = "nearest",
    max_moves: int = 100_000,
    start: np.ndarray | None = None,
) -> tuple[float, np.ndarray, np.ndarray, dict]:
    """Iterated local search on a problem (see the module docstring).

    :param problem: the problem
    :param restarts: perturbation + descent rounds after the first descent
    :param seed: seed of the start area and of the perturbations
    :param time_limit: stop starting new rounds after this many seconds (``None``: no limit)
    :param max_seg: longest or-opt segment
    :param use_2opt: include 2-opt moves
    :param anchors: consecutive anchors without an improving move before a descent stops
    :param kicks: random or-opt moves per perturbation
    :param accept: a round's tour becomes the current one if it is less than ``1 + accept`` times
        the current cost (the best tour is kept apart)
    :param neighbours: candidate neighbours per area; a move is scored only if it creates a leg
        to one (``None``: score every move)
    :param local_kicks: kicks move a segment next to a candidate neighbour (else anywhere)
    :param init: ``"nearest"``, ``"two_stage"`` (LKH over the centers) or ``"random"``
    :param max_moves: cap on applied moves per descent
    :param start: ``(n,)`` start order (overrides ``init``)
    :return: ``(cost, order, modes, info)``
    """
    t0 = time.perf_counter()
    n = problem.n
    if n <= 4:
        cost, order, modes = enumerate_small(problem)
        return cost, order, modes, {"rounds": 0, "time_limit_hit": False}
    rng = np.random.default_rng(seed)
    order0 = np.asarray(start, dtype=np.int64) if start is not None else _initial_order(problem, init, rng)
    all_active = np.ones(n, dtype=np.bool_)
    near = candidate_matrix(problem.D, neighbours)
    best_cost, best_order, best_modes, _ = _kernels.descent(
        problem.D, order0, max_seg, use_2opt, anchors, max_moves, all_active, near
    )
    cur_cost, cur_order = best_cost, best_order
    eps = 1e-12 * max(1.0, best_cost)
    rounds = 0
    hit = False
    for _ in range(restarts):
        if time_limit is not None and time.perf_counter() - t0 >= time_limit:
            hit = True
            break
        cand = _perturb(cur_order, rng, kicks, near if local_kicks else None)
        cost, order, modes, _ = _kernels.descent(
            problem.D, cand, max_seg, use_2opt, anchors, max_moves, _changed(cur_order, cand), near
        )
        rounds += 1
        if cost < best_cost - eps:
            best_cost, best_order, best_modes = cost, order, modes
        if cost < cur_cost * (1.0 + accept):
            cur_cost, cur_order = cost, order
    return best_cost, best_order, best_modes, {"rounds": rounds, "time_limit_hit": hit}


def solve_local_search(
    mission: Mission,
    *,
    cost_model: str = "transit",
    seed: int = 0,
    time_limit: float | None = None,
    restarts: int = 20,
    max_seg: int = 3,
    use_2opt: bool = True,
    anchors: int = 3,
    init: str = "nearest",
    start: np.ndarray | None = None,
    neighbours: int | None = 10,
    fixed_modes: object = None,
) -> tuple[Plan, dict]:
    """Iterated local search over orders with exact mode DP.

    :param mission: the mission
    :param cost_model: ``"transit"``, ``"mission"`` or ``"tsp"``
    :param seed: seed (the result is a function of the seed when ``time_limit`` does not bind)
    :param time_limit: wall-clock budget in seconds for starting new rounds
    :param restarts: perturbation rounds after the first descent
    :param max_seg: longest or-opt segment (1 = relocate only)
    :param use_2opt: include 2-opt (segment reversal) moves
    :param anchors: anchors tried without improvement before a descent stops
    :param init: ``"nearest"``, ``"two_stage"`` or ``"random"``
    :param start: ``(n,)`` order to start from (a permutation of the areas; overrides ``init``)
    :param neighbours: candidate neighbours per area for move scoring (``None``: all moves)
    :param fixed_modes: fix every area's mode in advance (see ``make_problem``)
    :return: ``(plan, info)``
    """
    t0 = time.perf_counter()
    check_positive("restarts", restarts, integer=True, allow_zero=True)
    check_positive("max_seg", max_seg, integer=True)
    check_positive("anchors", anchors, integer=True)
    check_positive("time_limit", time_limit, allow_none=True)
    if init not in INITS:
        raise ValueError(f"option 'init' must be one of {list(INITS)}, got {init!r}")
    check_positive("neighbours", neighbours, integer=True, allow_none=True)
    problem = make_problem(mission, cost_model, fixed_modes)
    if start is not None:
        start = np.asarray(start)
        n = problem.n
        if start.shape != (n,) or not np.issubdtype(start.dtype, np.integer):
            raise ValueError(f"option 'start' must be an integer array of shape ({n},), got {start.shape}")
        if not np.array_equal(np.sort(start), np.arange(n)):
            raise ValueError(f"option 'start' must be a permutation of the {n} areas")
    _, order, modes, info = local_search(
        problem,
        restarts=restarts,
        seed=check_seed(seed),
        time_limit=time_limit,
        max_seg=max_seg,
        use_2opt=bool(use_2opt),
        anchors=anchors,
        init=init,
        start=start,
        neighbours=neighbours,
    )
    info.update(optimal=False, lower_bound=None, time_s=time.perf_counter() - t0)
    return to_plan(mission, problem, order, modes, info), info
