"""The one solver registry: read by solve, the Planner, the benchmark harness and the CLI; plug-ins."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

import envs
from rf_sb3.benchmarking import METHODS, make_method
from rf_sb3.cli import build_parser
from rf_sb3.planner import Planner
from rf_sb3.solvers import (
    SOLVERS,
    SolverSpec,
    get_solver,
    register_solver,
    solve,
    solve_with_info,
    solver_names,
)
from rf_sb3.solvers.mode_dp import solve_mode_dp


@pytest.fixture()
def plugin() -> Iterator[SolverSpec]:
    """A test-only solver (mode_dp on the reversed identity order) that takes ``transit`` only."""

    def solve_reversed(mission: envs.Mission, *, cost_model: str = "transit", seed: int = 0) -> tuple:
        order = np.arange(mission.n_areas)[::-1].copy()
        return solve_mode_dp(mission, cost_model=cost_model, seed=seed, order=order)

    spec = register_solver("reversed_test", solve_reversed, cost_models=("transit",), max_n=8)
    yield spec
    del SOLVERS["reversed_test"]
    METHODS.pop("reversed_test", None)


def test_every_solver_is_a_spec_with_capabilities() -> None:
    assert solver_names() == sorted(SOLVERS)
    for name, spec in SOLVERS.items():
        assert isinstance(spec, SolverSpec) and spec.name == name
        assert set(spec.accepted_cost_models()) <= set(envs.COST_MODELS)
        assert {"cost_model", "seed", "time_limit"} <= set(spec.options())
    assert SOLVERS["exact"].exact and not SOLVERS["local_search"].exact
    assert not SOLVERS["fixed_entry"].free_modes and SOLVERS["lkh"].free_modes


def test_a_spec_is_still_called_like_the_solver_function() -> None:
    mission = envs.make_missions("paper", 6, 1, seed=2)[0]
    plan, info = SOLVERS["two_stage"](mission, cost_model="mission")
    assert plan.cost == solve(mission, "two_stage", cost_model="mission").cost
    assert "time_s" in info and info["optimal"] is False


def test_harness_planner_and_cli_read_the_registry() -> None:
    for name in SOLVERS:
        assert name in METHODS
        assert make_method(name).name == name
        assert Planner(method=name).method == name
    help_text = build_parser(["plan"])._subparsers._group_actions[0].choices["plan"].format_help()
    for name in SOLVERS:
        assert name in " ".join(help_text.split())


@pytest.mark.parametrize(
    "call",
    [
        lambda: solve(envs.make_missions("paper", 5, 1, seed=0)[0], "magic"),
        lambda: get_solver("magic"),
        lambda: Planner(method="magic"),
        lambda: make_method("magic"),
    ],
)
def test_an_unknown_name_lists_the_registered_ones(call) -> None:
    with pytest.raises(ValueError, match="'magic'") as err:
        call()
    for name in SOLVERS:
        assert name in str(err.value)


def test_a_registered_plugin_is_seen_everywhere_and_its_capabilities_hold(plugin: SolverSpec) -> None:
    mission = envs.make_missions("paper", 6, 1, seed=4)[0]
    plan = solve(mission, "reversed_test")
    assert plan.order.tolist() == [5, 4, 3, 2, 1, 0]
    assert Planner(method="reversed_test").plan(mission).order.tolist() == plan.order.tolist()
    result = make_method("reversed_test").solve_one(mission, "transit")
    assert result.plan.cost == plan.cost
    with pytest.raises(ValueError, match="does not take cost_model='mission'"):
        solve(mission, "reversed_test", cost_model="mission")
    with pytest.raises(ValueError, match="at most 8 areas, got 9"):
        solve_with_info(envs.make_missions("paper", 9, 1, seed=4)[0], "reversed_test")
    with pytest.raises(ValueError, match="already registered"):
        register_solver("reversed_test", plugin.fn)
