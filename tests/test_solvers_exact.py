"""Exact solvers against brute force: mode DP over all modes, Held-Karp / CP-SAT over all orders x modes."""

from __future__ import annotations

import functools
import itertools

import numpy as np
import pytest

import envs
from envs import mode_dp as mdk
from rf_sb3.solvers import solve_with_info
from rf_sb3.solvers._common import Problem, make_problem
from rf_sb3.solvers.exact import DEFAULT_WORKERS, default_workers, held_karp, root_mode_classes


@functools.lru_cache(maxsize=8)
def mode_grid(m: int, n: int) -> np.ndarray:
    """``(m^n, n)`` every mode assignment."""
    return np.indices((m,) * n).reshape(n, -1).T


def brute_modes(D: np.ndarray, order: np.ndarray) -> float:
    """Cheapest cyclic tour over every mode assignment of a fixed order (vectorized)."""
    n, m = len(order), D.shape[1]
    grids = mode_grid(m, n)
    total = np.zeros(len(grids))
    for t in range(n):
        u = (t + 1) % n
        total += D[order[t], grids[:, t], order[u], grids[:, u]]
    return float(total.min())


def brute_force(D: np.ndarray) -> float:
    """Cheapest tour over all orders (area 0 first) and all modes."""
    n = D.shape[0]
    return min(brute_modes(D, np.array((0, *p))) for p in itertools.permutations(range(1, n)))


def random_problem(n: int, m: int, seed: int) -> Problem:
    """A non-geometric cost tensor (no structure the solvers could rely on)."""
    rng = np.random.default_rng(seed)
    D = rng.random((n, m, n, m))
    return Problem(D, np.tile(np.arange(m), (n, 1)), "transit", rng.random((n, 2)))


@pytest.mark.parametrize("regime", ["paper", "large", "dense", "polygons"])
@pytest.mark.parametrize("cost_model", ["transit", "mission"])
def test_mode_dp_equals_brute_force_over_modes(regime: str, cost_model: str) -> None:
    mission = envs.make_missions(regime, 5, 1, seed=7)[0]
    D = make_problem(mission, cost_model).D
    order = np.array([3, 0, 4, 1, 2])
    cost, modes = mdk.mode_dp(D, order)
    assert cost == pytest.approx(brute_modes(D, order), rel=1e-12)
    assert mdk.tour_cost(D, order, modes) == pytest.approx(cost, rel=1e-12)
    plan, _ = solve_with_info(mission, "mode_dp", order=order, cost_model=cost_model)
    assert plan.cost == pytest.approx(cost, rel=1e-12)
    assert envs.plan_cost(mission, plan, cost_model) == pytest.approx(cost, rel=1e-12)


@pytest.mark.parametrize("n", [1, 2, 3, 6])
def test_mode_dp_random_tensor(n: int) -> None:
    p = random_problem(n, 3, seed=n)
    order = np.random.default_rng(n).permutation(n)
    cost, _ = mdk.mode_dp(p.D, order)
    assert cost == pytest.approx(brute_modes(p.D, order), rel=1e-12)


@pytest.mark.parametrize(
    ("regime", "n", "seed", "cost_model"),
    [
        ("paper", 4, 0, "transit"),
        ("large", 4, 1, "mission"),
        ("dense", 5, 2, "transit"),
        ("polygons", 4, 3, "transit"),
    ],
)
def test_exact_equals_brute_force_geometric(regime: str, n: int, seed: int, cost_model: str) -> None:
    mission = envs.make_missions(regime, n, 1, seed=seed)[0]
    D = make_problem(mission, cost_model).D
    bf = brute_force(D)
    plan, info = solve_with_info(mission, "exact", cost_model=cost_model)
    assert info["optimal"]
    assert plan.cost == pytest.approx(bf, rel=1e-12)
    # Held-Karp itself (solve_exact enumerates for n <= 4)
    assert held_karp(make_problem(mission, cost_model))[0] == pytest.approx(bf, rel=1e-12)


def test_exact_held_karp_n6_equals_brute_force_over_orders_with_mode_dp() -> None:
    mission = envs.make_missions("dense", 6, 1, seed=4)[0]
    D = make_problem(mission).D
    best = min(mdk.mode_dp(D, np.array((0, *p)))[0] for p in itertools.permutations(range(1, 6)))
    plan, info = solve_with_info(mission, "exact", backend="held_karp")
    assert info["backend"] == "held_karp" and info["optimal"]
    assert plan.cost == pytest.approx(best, rel=1e-12)


@pytest.mark.parametrize("n", [2, 3, 5, 6])
def test_held_karp_random_tensor_equals_brute_force(n: int) -> None:
    # a structureless tensor: every root mode is its own class (the generic fallback)
    p = random_problem(n, 3, seed=10 + n)
    assert len(root_mode_classes(p.D)) == 3
    cost, order, modes = held_karp(p)
    assert cost == pytest.approx(brute_force(p.D), rel=1e-12)
    assert sorted(order.tolist()) == list(range(n))
    assert mdk.tour_cost(p.D, order, modes) == pytest.approx(cost, rel=1e-12)


def test_root_mode_classes_geometric() -> None:
    mission = envs.make_missions("paper", 5, 1, seed=0)[0]
    assert len(root_mode_classes(make_problem(mission, "transit").D)) == mission.n_corners
    assert len(root_mode_classes(make_problem(mission, "mission").D)) == mission.n_corners
    assert len(root_mode_classes(make_problem(mission, "tsp").D)) == 1


def test_cpsat_backend_agrees_with_held_karp() -> None:
    mission = envs.make_missions("large", 5, 1, seed=5)[0]
    hk, _ = solve_with_info(mission, "exact", backend="held_karp")
    cp, info = solve_with_info(mission, "exact", backend="cpsat", time_limit=30)
    assert info["backend"] == "cpsat" and info["optimal"]
    assert cp.cost == pytest.approx(hk.cost, rel=1e-9)
    assert info["lower_bound"] <= hk.cost + 1e-12
    assert info["lower_bound"] == pytest.approx(hk.cost, rel=1e-5)


@pytest.mark.parametrize(
    "env, expected", [("1", 1), ("3", 3), (None, DEFAULT_WORKERS), ("", 2), ("0", 2), ("x", 2)]
)
def test_exact_default_workers_follow_omp_num_threads(env, expected, monkeypatch) -> None:
    if env is None:
        monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    else:
        monkeypatch.setenv("OMP_NUM_THREADS", env)
    assert default_workers() == expected


def test_exact_cpsat_runs_the_resolved_workers(monkeypatch) -> None:
    """``solve(m, "exact")`` and ``Planner(method="exact")`` honour ``OMP_NUM_THREADS`` by default;
    an explicit ``workers`` wins."""
    from rf_sb3.planner import Planner

    mission = envs.make_missions("large", 5, 1, seed=5)[0]
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    _, info = solve_with_info(mission, "exact", backend="cpsat", time_limit=30)
    assert info["backend"] == "cpsat" and info["workers"] == 1
    _, info = solve_with_info(mission, "exact", backend="cpsat", time_limit=30, workers=2)
    assert info["workers"] == 2
    plan = Planner(method="exact", solver_options={"backend": "cpsat", "time_limit": 30}).plan(mission)
    assert plan.info["solver"]["workers"] == 1
    monkeypatch.delenv("OMP_NUM_THREADS")
    _, info = solve_with_info(mission, "exact", backend="cpsat", time_limit=30)
    assert info["workers"] == DEFAULT_WORKERS
    with pytest.raises(ValueError, match="option 'workers' must be a positive integer"):
        solve_with_info(mission, "exact", backend="cpsat", workers=0)


def test_exact_beyond_max_n_is_a_clear_error() -> None:
    mission = envs.make_missions("paper", 8, 1, seed=0)[0]
    with pytest.raises(ValueError, match=r"max_n=7"):
        solve_with_info(mission, "exact", backend="held_karp", max_n=7)
    with pytest.raises(ValueError, match="backend"):
        solve_with_info(mission, "exact", backend="gurobi")


def test_tsp_cost_model_exact_is_center_tsp() -> None:
    mission = envs.make_missions("paper", 6, 1, seed=9)[0]
    plan, _ = solve_with_info(mission, "exact", cost_model="tsp")
    c = mission.centers
    best = min(
        float(np.linalg.norm(c[list(o)] - c[list(np.roll(o, -1))], axis=1).sum())
        for o in ((0, *p) for p in itertools.permutations(range(1, 6)))
    )
    assert plan.cost == pytest.approx(best, rel=1e-12)
