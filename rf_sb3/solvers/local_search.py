"""``local_search``: an iterated local search that scales, started from the best construction.

Every step only accepts improvements, so the result is never worse than its initial order:

1. **Initial order.** ``init="best"`` (default): the cheaper of ``two_stage``'s tour (the LKH-3 tour over
   the area centers with the same ``seed``, both directions, exact modes by mode DP — the plan
   ``solve(m, "two_stage", seed=seed)`` returns) and a nearest-neighbour tour over modes. So by
   default the result is never worse than ``two_stage``. ``initial_order`` replaces the construction
   by a given order (the result is then never worse than that order with exact modes).
2. **Fast descent** (:func:`rf_sb3.solvers._fast_descent_kernels.descend`) from the initial order and
   from its reverse (``both_directions``; the mode problem is asymmetric): 2-opt and or-opt of 1 to
   ``max_seg`` areas (1 = relocate; forward or reversed), generated from neighbour lists (the
   ``neighbours`` nearest areas) with don't-look bits. A move is scored by an exact incremental
   cost in which the ``window`` areas at each end of every moved segment re-choose their modes by
   a small DP (the GTSP-aware part) and the rest keep theirs; when no move improves, the modes of
   the whole order are re-solved by the exact mode DP. One pass is about linear in ``n``.
3. **Exact polish** (:func:`rf_sb3.solvers._exact_polish_kernels.descent`), only up to ``exact_max_n`` areas:
   or-opt and 2-opt scored with every mode re-optimised (one anchor held); stronger, ``O(n²)`` per
   pass.
4. **Perturbation rounds** (``restarts``; ``None``: :func:`default_rounds`, ``max(20, min(5 n,
   400))``): a local double bridge (two adjacent segments of 1 to ``kick_span`` areas swapped, the
   areas at the three new legs re-choosing their modes) on the current tour, then the fast descent
   from the areas it touched. A round that beats the best tour is polished (step 3, and its reverse
   is tried) and becomes the best; a round's tour becomes the current one if it costs less than
   ``1 + accept`` times the current cost.

The result is a function of ``seed`` and the options when ``time_limit`` does not bind. With
``time_limit`` (seconds, counted from the call), no new round starts after it and the best tour so
far is returned (anytime); the initial order and the first descent always run.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from envs import Mission, Plan
from envs.mode_dp import mode_dp
from rf_sb3.solvers._common import Problem, SolverRun, check_order, check_positive, enumerate_small
from rf_sb3.solvers._exact_polish_kernels import descent
from rf_sb3.solvers._fast_descent_kernels import descend, kick
from rf_sb3.solvers._local_search_inputs import candidate_matrix, neighbour_lists, reverse_modes
from rf_sb3.solvers._move_eval_kernels import _MAX_WIN
from rf_sb3.solvers._nearest_kernels import nearest_neighbour

__all__ = [
    "EXACT_MAX_N",
    "INITS",
    "KICK_SPAN",
    "candidate_matrix",
    "default_rounds",
    "local_search",
    "neighbour_lists",
    "reverse_modes",
    "solve_local_search",
]

INITS = ("best", "two_stage", "nearest", "random")
#: ``exact_max_n`` default: the exact-DP polish runs up to this many areas
EXACT_MAX_N = 60
#: ``kick_span`` default: the longest segment a perturbation moves
KICK_SPAN = 10


def default_rounds(n: int) -> int:
    """Perturbation rounds of ``restarts=None``: ``min(5 n, 400)``, at least 20."""
    return max(20, min(5 * n, 400))


def _initial_order(
    problem: Problem, init: str, rng: np.random.Generator, seed: int
) -> tuple[float, np.ndarray]:
    """Cost and order of the construction named by ``init`` (the initial order)."""
    n = problem.n
    cands = []
    if init in ("best", "two_stage"):
        from rf_sb3.solvers.two_stage import center_tour

        order = center_tour(problem.centers, seed=seed)
        cands += [order, order[::-1].copy()]
    if init in ("best", "nearest"):
        cands.append(nearest_neighbour(problem.D, int(rng.integers(n)), 0))
    if init == "random":
        cands.append(rng.permutation(n).astype(np.int64))
    costs = [mode_dp(problem.D, o)[0] for o in cands]
    b = int(np.argmin(costs))  # first of equal costs: two_stage's forward tour wins ties, as there
    return float(costs[b]), cands[b]


def local_search(
    problem: Problem,
    *,
    restarts: int | None = None,
    seed: int = 0,
    time_limit: float | None = None,
    max_seg: int = 3,
    use_2opt: bool = True,
    anchors: int = 3,
    neighbours: int | None = 10,
    init: str = "best",
    max_moves: int = 100_000,
    initial_order: np.ndarray | None = None,
    rev: np.ndarray | None = None,
    exact_max_n: int = EXACT_MAX_N,
    kick_span: int = KICK_SPAN,
    accept: float = 0.0,
    window: int = 2,
    both_directions: bool = True,
) -> tuple[float, np.ndarray, np.ndarray, dict]:
    """Iterated local search on a problem (see the module docstring).

    :param problem: the problem
    :param restarts: perturbation rounds after the first descent (``None``: :func:`default_rounds`)
    :param seed: seed of the construction and of the perturbations
    :param time_limit: stop starting new rounds after this many seconds (``None``: no limit)
    :param max_seg: longest or-opt segment
    :param use_2opt: include 2-opt moves
    :param anchors: anchors tried without improvement before an exact polish stops
    :param neighbours: candidate neighbours per area (``None``: every area)
    :param init: ``"best"``, ``"two_stage"``, ``"nearest"`` or ``"random"``
    :param max_moves: cap on applied moves per descent
    :param initial_order: ``(n,)`` the order to start from (overrides ``init``)
    :param rev: ``(n, M)`` reverse mode of each (area, mode) (default: the identity)
    :param exact_max_n: run the exact-DP polish only up to this many areas
    :param kick_span: longest segment a perturbation moves
    :param accept: a round's tour becomes the one the next kick starts from if it costs less than
        ``1 + accept`` times the current one (``0``: only improvements; the best tour is kept apart)
    :param window: areas that re-choose their modes at each end of a moved segment (1 to 4)
    :param both_directions: also descend from the reversed initial order, and try the reversed tour each
        time the best improves (the mode problem is asymmetric)
    :return: ``(cost, order, modes, info)``; ``info`` has ``rounds``, ``time_limit_hit``,
        ``initial_cost`` and ``improved_rounds``
    """
    t0 = time.perf_counter()
    n = problem.n
    D = problem.D
    if n <= 4:
        cost, order, modes = enumerate_small(problem)
        return (
            cost,
            order,
            modes,
            {"rounds": 0, "time_limit_hit": False, "initial_cost": cost, "improved_rounds": 0},
        )
    rng = np.random.default_rng(seed)
    if initial_order is not None:
        order0 = np.asarray(initial_order, dtype=np.int64)
        initial_cost = float(mode_dp(D, order0)[0])
    else:
        initial_cost, order0 = _initial_order(problem, init, rng, seed)
    if rev is None:
        rev = np.tile(np.arange(problem.m, dtype=np.int64), (n, 1))
    near = candidate_matrix(D, neighbours) if n <= exact_max_n else None
    dmin = np.ascontiguousarray(D.min(axis=(1, 3)))
    desc = _Descents(
        D, rev, neighbour_lists(D, neighbours), dmin, near, max_seg, use_2opt, anchors, max_moves, window
    )
    _, modes0 = mode_dp(D, order0)
    best = desc.polish(order0, modes0, desc.all_active())
    if both_directions:  # the mode problem is asymmetric: the other direction can be another basin
        rev_order = order0[::-1].copy()
        other = desc.polish(rev_order, mode_dp(D, rev_order)[1], desc.all_active())
        if other[0] < best[0]:
            best = other
    if best[0] > initial_cost:  # cannot happen (every step only improves); guard the promise anyway
        best = (initial_cost, order0, modes0)
    total_rounds = default_rounds(n) if restarts is None else restarts
    span = max(1, min(kick_span, (n - 1) // 2))
    best, rounds, hit, improved = _perturbation_rounds(
        desc, best, rng, total_rounds, span, accept, both_directions, t0, time_limit
    )
    info = {
        "rounds": rounds,
        "time_limit_hit": hit,
        "initial_cost": initial_cost,
        "improved_rounds": improved,
    }
    return (*best, info)


Tour = tuple[float, np.ndarray, np.ndarray]


@dataclass(frozen=True)
class _Descents:
    """The two descents of one search, with the problem's fixed arrays and the options.

    :param D: ``(n, M, n, M)`` cost tensor
    :param rev: ``(n, M)`` reverse mode of each (area, mode)
    :param neigh: ``(n, k)`` neighbour lists (:func:`neighbour_lists`)
    :param dmin: ``(n, n)`` cheapest leg between two areas over all modes
    :param near: ``(n, n)`` candidate matrix of the exact polish (``None``: no exact polish)
    """

    D: np.ndarray
    rev: np.ndarray
    neigh: np.ndarray
    dmin: np.ndarray
    near: np.ndarray | None
    max_seg: int = 3
    use_2opt: bool = True
    anchors: int = 3
    max_moves: int = 100_000
    window: int = 2

    def all_active(self) -> np.ndarray:
        return np.ones(self.D.shape[0], dtype=np.bool_)

    def fast(self, order: np.ndarray, modes: np.ndarray, active: np.ndarray, final_dp: bool) -> Tour:
        """The fast descent (:func:`descend`) from a tour, from the areas marked in ``active``."""
        cost, order, modes, _ = descend(
            self.D,
            order,
            modes,
            self.rev,
            self.neigh,
            self.dmin,
            active,
            self.max_seg,
            self.use_2opt,
            self.max_moves,
            final_dp,
            self.window,
        )
        return cost, order, modes

    def polish(self, order: np.ndarray, modes: np.ndarray, active: np.ndarray) -> Tour:
        """The fast descent with exact modes at its end, then (up to ``exact_max_n``) the exact one."""
        cost, order, modes = self.fast(order, modes, active, True)
        if self.near is not None:
            c2, o2, m2, _ = descent(
                self.D,
                order,
                self.max_seg,
                self.use_2opt,
                self.anchors,
                self.max_moves,
                self.all_active(),
                self.near,
            )
            if c2 < cost:
                cost, order, modes = c2, o2, m2
        return float(cost), order, modes


def _perturbation_rounds(
    desc: _Descents,
    best: Tour,
    rng: np.random.Generator,
    total_rounds: int,
    span: int,
    accept: float,
    both_directions: bool,
    t0: float,
    time_limit: float | None,
) -> tuple[Tour, int, bool, int]:
    """Step 4 of the module docstring: kicks, each followed by a fast descent from the areas it touched.

    :return: ``(best tour, rounds run, whether the time limit stopped them, rounds that improved)``
    """
    D = desc.D
    n = D.shape[0]
    best_cost = best[0]
    eps = 1e-10 * max(1.0, best_cost)
    rounds = improved = 0
    hit = False
    cur_cost, cur_order, cur_modes = best
    for _ in range(total_rounds):
        if time_limit is not None and time.perf_counter() - t0 >= time_limit:
            hit = True
            break
        rounds += 1
        p = int(rng.integers(n))
        a = int(rng.integers(1, span + 1))
        b = a + int(rng.integers(1, span + 1))
        _, cand, cmodes = kick(D, cur_order, cur_modes, desc.rev, desc.dmin, p, a, b, desc.window)
        active = np.zeros(n, dtype=np.bool_)
        active[cand[[n - 1, 0, b - a - 1, b - a, b - 1, b]]] = True
        cost, order, modes = desc.fast(cand, cmodes, active, False)
        if cost < best_cost - eps:
            cost, order, modes = desc.polish(order, modes, active)
            if both_directions:
                rev_order = order[::-1].copy()
                cost_r, modes_r = mode_dp(D, rev_order)
                if cost_r < cost:
                    cost, order, modes = desc.polish(rev_order, modes_r, desc.all_active())
            best = (float(cost), order, modes)
            best_cost = best[0]
            improved += 1
        if cost < cur_cost * (1.0 + accept):
            cur_cost, cur_order, cur_modes = float(cost), order, modes
    return best, rounds, hit, improved


def solve_local_search(
    mission: Mission,
    *,
    cost_model: str = "transit",
    seed: int = 0,
    time_limit: float | None = None,
    restarts: int | None = None,
    max_seg: int = 3,
    use_2opt: bool = True,
    anchors: int = 3,
    init: str = "best",
    initial_order: np.ndarray | None = None,
    neighbours: int | None = 10,
    exact_max_n: int = EXACT_MAX_N,
    kick_span: int = KICK_SPAN,
    accept: float = 0.0,
    window: int = 2,
    fixed_modes: object = None,
) -> tuple[Plan, dict]:
    """Iterated local search over orders with exact modes; never worse than its initial order (see the
    module docstring: by default never worse than ``two_stage`` with the same ``seed``).

    :param mission: the mission
    :param cost_model: ``"transit"``, ``"mission"`` or ``"tsp"``
    :param seed: seed (the result is a function of the seed when ``time_limit`` does not bind)
    :param time_limit: wall-clock budget in seconds; no new round starts after it (anytime: the best
        tour so far is returned)
    :param restarts: perturbation rounds after the first descent (``None``: :func:`default_rounds`)
    :param max_seg: longest or-opt segment (1 = relocate only)
    :param use_2opt: include 2-opt (segment reversal) moves
    :param anchors: anchors tried without improvement before the exact polish stops
    :param init: ``"best"`` (two_stage's tour or nearest neighbour, the cheaper), ``"two_stage"``,
        ``"nearest"`` or ``"random"``
    :param initial_order: ``(n,)`` order to start from (a permutation of the areas; overrides ``init``)
    :param neighbours: candidate neighbours per area for move generation (``None``: all areas)
    :param exact_max_n: the exact-DP polish runs up to this many areas (0: never)
    :param kick_span: longest segment a perturbation moves
    :param accept: a round's tour becomes the one the next kick starts from if it costs less than
        ``1 + accept`` times the current one (the best tour is kept apart)
    :param window: areas that re-choose their modes at each end of a moved segment (1 to 4)
    :param fixed_modes: fix every area's mode in advance (see ``make_problem``)
    :return: ``(plan, info)``
    """
    t0 = time.perf_counter()
    _check_options(
        restarts, max_seg, anchors, time_limit, exact_max_n, kick_span, accept, window, init, neighbours
    )
    run = SolverRun.start(mission, cost_model, seed, fixed_modes, t0=t0)
    _, order, modes, info = local_search(
        run.problem,
        restarts=restarts,
        seed=run.seed,
        time_limit=None if time_limit is None else time_limit - run.elapsed(),
        max_seg=max_seg,
        use_2opt=bool(use_2opt),
        anchors=anchors,
        init=init,
        initial_order=None
        if initial_order is None
        else check_order("initial_order", initial_order, run.problem.n),
        neighbours=neighbours,
        rev=reverse_modes(mission, run.problem),
        exact_max_n=exact_max_n,
        kick_span=kick_span,
        accept=accept,
        window=window,
    )
    return run.finish(order, modes, info)


def _check_options(
    restarts: object,
    max_seg: object,
    anchors: object,
    time_limit: object,
    exact_max_n: object,
    kick_span: object,
    accept: object,
    window: object,
    init: object,
    neighbours: object,
) -> None:
    """Raise ``ValueError`` naming the first bad option of :func:`solve_local_search`."""
    check_positive("restarts", restarts, integer=True, allow_zero=True, allow_none=True)
    check_positive("max_seg", max_seg, integer=True)
    check_positive("anchors", anchors, integer=True)
    check_positive("time_limit", time_limit, allow_none=True)
    check_positive("exact_max_n", exact_max_n, integer=True, allow_zero=True)
    check_positive("kick_span", kick_span, integer=True)
    check_positive("accept", accept, allow_zero=True)
    check_positive("window", window, integer=True)
    if window > _MAX_WIN:
        raise ValueError(f"option 'window' must be at most {_MAX_WIN}, got {window!r}")
    if init not in INITS:
        raise ValueError(f"option 'init' must be one of {list(INITS)}, got {init!r}")
    check_positive("neighbours", neighbours, integer=True, allow_none=True)
