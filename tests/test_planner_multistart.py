"""Multi-start decoding (``Planner.plan(..., starts=k)``) and ranking candidates by their tours' costs
on the mission's cost tensor."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from _env_helpers import save_tiny_maskable_ppo

import rf_sb3.planner as planner_module
from envs import Mission, make_missions, plan_cost
from rf_sb3.planner import Planner

MAX_AREAS = 10


@pytest.fixture(scope="module")
def model_zip(tmp_path_factory) -> Path:
    return save_tiny_maskable_ppo(tmp_path_factory.mktemp("model") / "tiny.zip", 8, MAX_AREAS)


@pytest.fixture(scope="module")
def missions() -> list[Mission]:
    # different sizes in one batch, all within the model's max_areas
    return make_missions("paper", 6, 2, seed=0) + make_missions("large", MAX_AREAS, 1, seed=1)


def same_plans(a, b) -> bool:
    return all(
        np.array_equal(p.order, q.order)
        and np.array_equal(p.corners, q.corners)
        and np.array_equal(p.patterns, q.patterns)
        and p.cost == q.cost
        for p, q in zip(a, b, strict=True)
    )


@pytest.mark.parametrize("n_starts", [1, 4, 50])
def test_rollouts_start_with_the_greedy_tour_then_force_areas_of_it(
    model_zip: Path, missions, n_starts: int
) -> None:
    planner = Planner.load(model_zip, trusted=True)
    greedy = planner.backend.rollout(missions, deterministic=True)
    groups = planner.backend.rollout_multistart(missions, n_starts)
    plans = planner.plan(missions)
    for m, g, group, plan in zip(missions, greedy, groups, plans, strict=True):
        assert group[0].cost == pytest.approx(plan.cost, rel=1e-6)  # the backend's cost is the plan's
        k = min(n_starts, m.n_areas)  # at most one start per area
        assert len(group) == k
        assert np.array_equal(group[0].order, g.order) and np.array_equal(group[0].corners, g.corners)
        for j, d in enumerate(group):
            assert d.order[0] == g.order[(j * m.n_areas) // k]
            assert sorted(d.order.tolist()) == list(range(m.n_areas))  # a whole tour


def test_starts_plans_are_never_worse_and_count_their_candidates(model_zip: Path, missions) -> None:
    planner = Planner.load(model_zip, trusted=True)
    greedy = planner.plan(missions)
    multi = planner.plan(missions, starts=3)
    sym = planner.plan(missions, decode="symmetry")
    sym_multi = planner.plan(missions, decode="symmetry", starts=3)
    for m, g, p, s, sp in zip(missions, greedy, multi, sym, sym_multi, strict=True):
        assert p.cost <= g.cost and sp.cost <= s.cost and sp.cost <= p.cost
        assert p.info["candidates"] == 3 and sp.info["candidates"] == 24
        for q in (p, sp):  # None: the greedy tour won; else the first area it was forced to
            assert q.info["first_area"] is None or q.info["first_area"] == q.order[0]
        assert "transform" not in p.info and "transform" in sp.info
        assert sp.cost == pytest.approx(plan_cost(m, sp, "transit"), rel=1e-12)
    assert "first_area" not in greedy[0].info  # starts=1: plans as before


@pytest.mark.parametrize("refine", [None, "mode_dp"])
def test_ranking_by_the_tour_costs_keeps_the_same_plans(
    model_zip: Path, missions, monkeypatch: pytest.MonkeyPatch, refine
) -> None:
    """Only near-best candidates become ``Plan``s; the chosen plan is the one building all gives,
    for squares and polygons (every candidate is priced in its mission's frame)."""
    polygons = make_missions("polygons", 7, 2, seed=3)
    planner = Planner.load(model_zip, trusted=True)
    fast = [planner.plan(ms, decode="symmetry", starts=2, refine=refine) for ms in (missions, polygons)]
    monkeypatch.setattr(planner_module, "RANK_MARGIN", np.inf)  # every candidate is built
    full = [planner.plan(ms, decode="symmetry", starts=2, refine=refine) for ms in (missions, polygons)]
    for a, b in zip(fast, full):
        assert same_plans(a, b)


def test_the_shipped_models_rank_exactly_with_solved_heads(monkeypatch: pytest.MonkeyPatch) -> None:
    planner = Planner.load("paper")
    assert planner.backend.solved_heads  # costs are the mode DP's: ranked without building all
    missions = make_missions("paper", 20, 3, seed=12)
    built = []
    make_plan = planner_module.make_plan
    monkeypatch.setattr(planner_module, "make_plan", lambda *a, **k: built.append(1) or make_plan(*a, **k))
    fast = planner.plan(missions, decode="symmetry", starts=2, refine="mode_dp")
    n_fast, built[:] = len(built), []
    monkeypatch.setattr(planner_module, "RANK_MARGIN", np.inf)  # every candidate is built
    assert same_plans(fast, planner.plan(missions, decode="symmetry", starts=2, refine="mode_dp"))
    assert len(built) == 3 * 16 and n_fast < len(built)  # all 48 candidates, against the near-best


def test_bad_starts_are_rejected_by_name(model_zip: Path, missions) -> None:
    planner = Planner.load(model_zip, trusted=True)
    for bad in (0, -1, True, 2.0, "4"):
        with pytest.raises(ValueError, match="starts must be a positive integer"):
            planner.plan(missions, starts=bad)
    with pytest.raises(ValueError, match="decode='greedy' or 'symmetry'"):
        planner.plan(missions, decode="sample", starts=2)
    with pytest.raises(ValueError, match="starts > 1 needs a model"):
        Planner(method="nearest").plan(missions, starts=2)


def test_benchmark_method_takes_starts() -> None:
    from rf_sb3.benchmarking.methods import make_method

    method = make_method("routeformer:model=paper:decode=symmetry:refine=mode_dp:starts=4")
    assert method.options()["starts"] == 4
    with pytest.raises(ValueError, match="starts must be a positive integer"):
        make_method("routeformer:model=paper:starts=0")
    with pytest.raises(ValueError, match="starts > 1 needs decode=greedy or decode=symmetry"):
        make_method("routeformer:model=paper:decode=sample:starts=2")
