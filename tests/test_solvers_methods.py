"""Every solver: valid plans, never below the optimum, fixed-entry agreement, determinism, errors."""

from __future__ import annotations

import numpy as np
import pytest

import envs
from rf_sb3.solvers import SOLVERS, solve, solve_with_info, solver_options
from rf_sb3.solvers._common import make_problem
from rf_sb3.solvers._lkh_backend import integer_weights
from rf_sb3.solvers.lkh import noon_bean, noon_bean_decode, noon_bean_encode

FAST = {"ortools": {"time_limit": None, "solution_limit": 100}, "local_search": {"restarts": 5}}
HEURISTICS = ["mode_dp", "nearest", "two_stage", "local_search", "lkh", "ortools", "fixed_entry"]


def check_valid(mission: envs.Mission, plan: envs.Plan, cost_model: str) -> None:
    n = mission.n_areas
    assert sorted(plan.order.tolist()) == list(range(n))
    assert np.all((plan.corners >= 0) & (plan.corners < mission.n_corners))
    assert np.all((plan.patterns >= 0) & (plan.patterns < envs.N_PATTERNS))
    assert envs.plan_cost(mission, plan, cost_model) == pytest.approx(plan.cost, rel=1e-12)


def test_registry_has_every_method() -> None:
    assert set(SOLVERS) == {
        "exact",
        "mode_dp",
        "nearest",
        "two_stage",
        "local_search",
        "lkh",
        "ortools",
        "fixed_entry",
    }
    assert "restarts" in solver_options("local_search")


@pytest.mark.parametrize(
    ("regime", "cost_model"),
    [("paper", "transit"), ("large", "mission"), ("dense", "transit"), ("polygons", "transit")],
)
def test_every_method_valid_and_not_below_exact(regime: str, cost_model: str) -> None:
    mission = envs.make_missions(regime, 7, 1, seed=len(regime))[0]
    opt, info = solve_with_info(mission, "exact", cost_model=cost_model)
    assert info["optimal"]
    check_valid(mission, opt, cost_model)
    for method in HEURISTICS:
        plan = solve(mission, method, cost_model=cost_model, **FAST.get(method, {}))
        check_valid(mission, plan, cost_model)
        assert plan.cost >= opt.cost * (1 - 1e-12), (method, regime)


def test_local_search_finds_the_optimum_on_small_instances() -> None:
    # behaviour, not a benchmark: with enough rounds the ILS reaches the optimum at n = 8
    hits = 0
    missions = envs.make_missions("large", 8, 6, seed=21)
    for m in missions:
        opt = solve(m, "exact").cost
        hits += solve(m, "local_search", restarts=30).cost <= opt * (1 + 1e-9)
    assert hits >= 5


@pytest.mark.parametrize("n", [5, 7, 9])
def test_lkh_and_ortools_agree_with_exact_on_fixed_entry(n: int) -> None:
    for seed in range(2):
        mission = envs.make_missions("large", n, 1, seed=100 + seed)[0]
        modes = np.random.default_rng(seed).integers(0, mission.n_corners * envs.N_PATTERNS, size=n)
        exact = solve(mission, "exact", fixed_modes=modes)
        lkh = solve(mission, "lkh", fixed_modes=modes, seed=seed)
        ort = solve(mission, "ortools", fixed_modes=modes, **FAST["ortools"])
        for plan in (exact, lkh, ort):
            by_area = np.empty(n, dtype=int)
            by_area[plan.order] = plan.modes
            assert np.array_equal(by_area, modes)
        assert lkh.cost == pytest.approx(exact.cost, rel=1e-6)
        assert ort.cost == pytest.approx(exact.cost, rel=1e-6)


def test_fixed_entry_is_the_paper_setup() -> None:
    mission = envs.make_missions("paper", 9, 1, seed=3)[0]
    plan, info = solve_with_info(mission, "fixed_entry", corner=2, pattern=1)
    assert np.all(plan.corners == 2) and np.all(plan.patterns == 1)
    fixed_exact = solve(mission, "exact", fixed_modes=2 * envs.N_PATTERNS + 1)
    assert plan.cost == pytest.approx(fixed_exact.cost, rel=1e-6)
    assert plan.cost >= solve(mission, "exact").cost
    assert "paper" in info["setup"]


def test_noon_bean_tour_decodes_to_plan_with_same_cost() -> None:
    mission = envs.make_missions("dense", 6, 1, seed=2)[0]
    D = make_problem(mission).D
    n, m = D.shape[0], D.shape[1]
    rng = np.random.default_rng(0)
    beta = 50.0
    W = noon_bean(D, beta)
    for _ in range(5):
        order = rng.permutation(n)
        modes = rng.integers(0, m, size=n)
        tour = noon_bean_encode(order, modes, m)
        assert sorted(tour.tolist()) == list(range(n * m))
        atsp = W[tour, np.roll(tour, -1)].sum()
        plan_cost = sum(D[order[t], modes[t], order[(t + 1) % n], modes[(t + 1) % n]] for t in range(n))
        assert atsp == pytest.approx(n * beta + plan_cost, rel=1e-12)
        # decode from any rotation of the tour
        shift = int(rng.integers(n * m))
        dec_order, dec_modes, ok = noon_bean_decode(np.roll(tour, shift), n, m)
        assert ok
        k = int(np.flatnonzero(dec_order == order[0])[0])
        assert np.array_equal(np.roll(dec_order, -k), order)
        assert np.array_equal(np.roll(dec_modes, -k), modes)
    # a tour that splits an area is reported inconsistent
    bad = noon_bean_encode(order, modes, m)
    bad[[1, m + 1]] = bad[[m + 1, 1]]
    assert not noon_bean_decode(bad, n, m)[2]


def test_integer_weights_scale_and_forbid() -> None:
    W = np.array([[0.0, 1.5, np.inf], [0.25, 0.0, 3.0], [1.0, np.inf, 0.0]])
    Wi, scale = integer_weights(W)
    assert Wi.max() <= 1e7 and Wi[0, 2] == Wi.max()
    assert Wi[1, 2] == pytest.approx(3.0 * scale, abs=0.5)


@pytest.mark.parametrize("method", ["local_search", "lkh", "nearest", "two_stage"])
def test_deterministic_for_a_seed(method: str) -> None:
    mission = envs.make_missions("dense", 12, 1, seed=5)[0]
    a = solve(mission, method, seed=3)
    b = solve(mission, method, seed=3)
    assert np.array_equal(a.order, b.order) and np.array_equal(a.modes, b.modes)


def test_local_search_from_an_initial_order_never_worse() -> None:
    mission = envs.make_missions("large", 12, 1, seed=8)[0]
    initial = np.arange(12)[::-1].copy()
    base = solve(mission, "mode_dp", order=initial).cost
    assert solve(mission, "local_search", initial_order=initial, restarts=0).cost <= base


def test_single_area_and_tiny_missions() -> None:
    for n in (1, 2, 3):
        mission = envs.make_missions("paper", n, 1, seed=n)[0]
        opt = solve(mission, "exact").cost
        for method in ["exact", *HEURISTICS]:
            plan = solve(mission, method, **FAST.get(method, {}))
            check_valid(mission, plan, "transit")
            assert plan.cost >= opt * (1 - 1e-12)


def test_bad_input_errors_name_the_problem() -> None:
    mission = envs.make_missions("paper", 6, 1, seed=0)[0]
    with pytest.raises(ValueError, match="'simplex'"):
        solve(mission, "simplex")
    with pytest.raises(ValueError, match="'restart'"):
        solve(mission, "local_search", restart=3)
    with pytest.raises(ValueError, match="'restarts'"):
        solve(mission, "local_search", restarts=-1)
    with pytest.raises(ValueError, match="'init'"):
        solve(mission, "local_search", init="greedy")
    with pytest.raises(ValueError, match="cost_model"):
        solve(mission, "nearest", cost_model="energy")
    with pytest.raises(ValueError, match=r"fixed_modes\[2\]"):
        solve(mission, "lkh", fixed_modes=[0, 1, 99, 0, 0, 0])
    with pytest.raises(ValueError, match="'order'"):
        solve(mission, "mode_dp", order=[0, 0, 1, 2, 3, 4])
    with pytest.raises(ValueError, match="'corner'"):
        solve(mission, "fixed_entry", corner=4)
    with pytest.raises(ValueError, match="'runs'"):
        solve(mission, "lkh", runs=0)
    with pytest.raises(ValueError, match="solution_limit"):
        solve(mission, "ortools", time_limit=None)
    with pytest.raises(TypeError, match="Mission"):
        solve(mission.corners, "nearest")


def test_solvers_do_not_import_the_policy_or_algorithms() -> None:
    import subprocess
    import sys

    code = (
        "import sys, rf_sb3.solvers, rf_sb3.benchmarking;"
        "bad = [m for m in sys.modules if m.startswith(('rf_sb3.policy', 'rf_sb3.algos', 'torch'))];"
        "print(bad); sys.exit(1 if bad else 0)"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert res.returncode == 0, res.stdout + res.stderr
