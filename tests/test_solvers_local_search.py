"""The scalable local search: exact incremental move costs, never worse than two_stage, anytime, errors."""

from __future__ import annotations

import numpy as np
import pytest

import envs
from envs import mode_dp as mdk
from rf_sb3.solvers import SOLVERS, solve, solve_with_info
from rf_sb3.solvers import _fast_descent_kernels as fdk
from rf_sb3.solvers import _move_eval_kernels as mek
from rf_sb3.solvers._common import make_problem
from rf_sb3.solvers.local_search import neighbour_lists, reverse_modes


def _tour_state(D: np.ndarray, order: np.ndarray, modes: np.ndarray, rev: np.ndarray):
    n = order.shape[0]
    pos, rmode = np.empty(n, np.int64), np.empty(n, np.int64)
    F, G = np.empty(n + 1), np.empty(n + 1)
    cost = mek.prepare(D, order, modes, rev, pos, rmode, F, G)
    return cost, rmode, F, G


@pytest.mark.parametrize("win", [1, 2, 3])
def test_move_cost_is_the_exact_cost_of_the_chosen_modes(win: int) -> None:
    # every 2-opt / or-opt move: the incremental cost equals the mode DP of the new order with the
    # interior areas held in their (reverse) modes, and the modes it reports attain it
    rng = np.random.default_rng(win)
    checked = 0
    for trial in range(60):
        n = int(rng.integers(8, 16))
        mission = envs.make_missions("polygons" if trial % 2 else "dense", n, 1, seed=trial)[0]
        problem = make_problem(mission)
        D, m = problem.D, problem.m
        rev = reverse_modes(mission, problem)
        order = rng.permutation(n).astype(np.int64)
        modes = rng.integers(0, m, n).astype(np.int64)
        cost, rmode, F, G = _tour_state(D, order, modes, rev)
        assert cost == pytest.approx(mdk.tour_cost(D, order, modes), rel=1e-12)
        ss, ll, rr = np.zeros(3, np.int64), np.zeros(3, np.int64), np.zeros(3, np.bool_)
        if trial % 3 == 0:
            K = 2
            fdk._set_two_opt(int(rng.integers(n)), int(rng.integers(2, n - 1)), n, ss, ll, rr)
        else:
            K, L, s = 3, int(rng.integers(1, 4)), int(rng.integers(n))
            g = next(g for g in rng.permutation(n) if (g - s + 1) % n > L)
            fdk._set_or_opt(s, L, int(g), bool(trial % 2), n, ss, ll, rr)
        out = np.empty(n, np.int64)
        x = mek.evaluate(
            D, order, modes, rmode, F, G, ss, ll, rr, K, win, np.inf, np.empty(m), np.empty(m), True,
            np.zeros((mek._MAX_VISITS, m), np.int64), out, np.zeros((5, mek._MAX_VISITS), np.int64),
            D.min(axis=(1, 3)),
        )  # fmt: skip
        new = np.empty(n, np.int64)
        mek._build(order, ss, ll, rr, K, new)
        assert sorted(new.tolist()) == list(range(n))
        if x == -1.0:  # no area keeps its mode: the caller uses the full mode DP
            continue
        allowed = np.ones((n, m), dtype=bool)
        for k in range(K):
            for j in range(win, ll[k] - win):
                p = mek._node_pos(ss[k], ll[k], rr[k], j, n)
                allowed[order[p]] = False
                allowed[order[p], rmode[p] if rr[k] else modes[p]] = True
        masked = D.copy()
        for a in range(n):
            masked[:, :, a, ~allowed[a]] = np.inf
        assert x == pytest.approx(mdk.mode_dp(masked, new)[0], rel=1e-12)
        assert x == pytest.approx(mdk.tour_cost(D, new, out), rel=1e-12)
        checked += 1
    assert checked >= 20


def test_descent_never_increases_cost_and_ends_with_exact_modes() -> None:
    mission = envs.make_missions("large", 40, 1, seed=4)[0]
    problem = make_problem(mission)
    D = problem.D
    rev, neigh, dmin = reverse_modes(mission, problem), neighbour_lists(D, 8), D.min(axis=(1, 3))
    rng = np.random.default_rng(0)
    for _ in range(3):
        order = rng.permutation(40).astype(np.int64)
        modes = rng.integers(0, problem.m, 40).astype(np.int64)
        start = mdk.tour_cost(D, order, modes)
        cost, new, new_modes, moves = fdk.descend(
            D, order, modes, rev, neigh, dmin, np.ones(40, bool), 3, True, 100_000, True, 2
        )
        assert moves > 0 and cost < start
        assert sorted(new.tolist()) == list(range(40))
        assert cost == pytest.approx(mdk.tour_cost(D, new, new_modes), rel=1e-12)
        assert cost == pytest.approx(mdk.mode_dp(D, new)[0], rel=1e-12)


@pytest.mark.parametrize(("regime", "n"), [("paper", 30), ("large", 25), ("dense", 25), ("paper", 80)])
def test_never_worse_than_two_stage(regime: str, n: int) -> None:
    for seed, mission in enumerate(envs.make_missions(regime, n, 2, seed=n)):
        base = solve(mission, "two_stage", seed=seed).cost
        plan, info = solve_with_info(mission, "local_search", seed=seed, restarts=10)
        assert plan.cost <= base * (1 + 1e-12)
        assert info["initial_cost"] == pytest.approx(base, rel=1e-12)


def test_improves_on_two_stage_at_scale() -> None:
    # behaviour, not a benchmark: at n = 100 a short run clearly beats the center tour
    missions = envs.make_missions("paper", 100, 2, seed=7)
    for mission in missions:
        base = solve(mission, "two_stage").cost
        assert solve(mission, "local_search", restarts=150).cost < base * (1 - 0.003)


def test_reproducible_under_seed_without_exact_polish() -> None:
    mission = envs.make_missions("paper", 60, 1, seed=2)[0]
    a = solve(mission, "local_search", seed=5, restarts=30, exact_max_n=0)
    b = solve(mission, "local_search", seed=5, restarts=30, exact_max_n=0)
    assert np.array_equal(a.order, b.order) and np.array_equal(a.modes, b.modes)


def test_time_limit_is_anytime() -> None:
    mission = envs.make_missions("paper", 60, 1, seed=3)[0]
    base = solve(mission, "two_stage").cost
    plan, info = solve_with_info(mission, "local_search", time_limit=1e-6, restarts=10_000)
    assert info["time_limit_hit"] and info["rounds"] == 0
    assert plan.cost <= base * (1 + 1e-12)
    more = solve(mission, "local_search", restarts=200)
    assert more.cost <= plan.cost * (1 + 1e-12)


def test_initial_order_and_old_options_still_work() -> None:
    mission = envs.make_missions("large", 15, 1, seed=8)[0]
    initial = np.arange(15)[::-1].copy()
    base = solve(mission, "mode_dp", order=initial).cost
    plan = solve(
        mission, "local_search", initial_order=initial, restarts=3, max_seg=2, use_2opt=False, anchors=2
    )
    assert plan.cost <= base
    for init in ("nearest", "two_stage", "random"):
        assert solve(mission, "local_search", init=init, restarts=3, neighbours=None).cost <= base


def test_bad_options_name_the_problem() -> None:
    mission = envs.make_missions("paper", 8, 1, seed=0)[0]
    for bad in (0, -1.0, float("nan"), "1"):
        with pytest.raises(ValueError, match="'time_limit'"):
            solve(mission, "local_search", time_limit=bad)
    for bad in (1.5, "3", None, True, -2):
        with pytest.raises(ValueError, match="'seed'"):
            solve(mission, "local_search", seed=bad)
    with pytest.raises(ValueError, match="'time_limt'"):
        solve(mission, "local_search", time_limt=1.0)
    with pytest.raises(ValueError, match="'window'"):
        solve(mission, "local_search", window=5)
    with pytest.raises(ValueError, match="'kick_span'"):
        solve(mission, "local_search", kick_span=0)
    with pytest.raises(ValueError, match="'accept'"):
        solve(mission, "local_search", accept=-0.1)
    with pytest.raises(ValueError, match="'restarts'"):
        solve(mission, "local_search", restarts=2.5)


@pytest.mark.parametrize("method", sorted(SOLVERS))
def test_every_method_names_a_bad_time_limit_or_seed(method: str) -> None:
    mission = envs.make_missions("paper", 5, 1, seed=0)[0]
    with pytest.raises(ValueError, match="'time_limit'"):
        solve(mission, method, time_limit=0)
    with pytest.raises(ValueError, match="'seed'"):
        solve(mission, method, seed=2.5)
