"""``Planner`` with solvers and with a stand-in policy backend (decoding, refinement, limits, errors)."""

from __future__ import annotations

import numpy as np
import pytest
from _fake_backend import FakeBackend

from envs import Mission, make_missions, plan_cost
from rf_sb3.planner import AUTO_EXACT_MAX_N, Planner, best_solver
from rf_sb3.policy_backend import ModelNotFoundError, SB3PolicyBackend
from rf_sb3.symmetry import TRANSFORMS


@pytest.fixture(scope="module")
def missions() -> list[Mission]:
    return make_missions("paper", 10, 3, seed=11)


def _path_length(plan) -> float:
    w = plan.info["waypoints"]
    return float(np.linalg.norm(np.diff(w, axis=0), axis=1).sum())


def test_solver_planner_carries_the_whole_path(missions) -> None:
    planner = Planner(method="two_stage", cost_model="mission")
    plan = planner.plan(missions[0])
    assert plan.info["method"] == "two_stage" and plan.info["refine"] is None
    assert plan.cost == pytest.approx(plan_cost(missions[0], plan, "mission"), rel=1e-12)
    assert _path_length(plan) == pytest.approx(plan.cost, rel=1e-9)  # mission cost = flown length
    assert plan.cost == pytest.approx(plan.transit + plan.coverage, rel=1e-12)
    w = plan.info["waypoints"]
    assert np.array_equal(w[0], w[-1])  # closed tour
    assert not w.flags.writeable


def test_batch_in_list_out(missions) -> None:
    plans = Planner(method="nearest").plan(missions)
    assert isinstance(plans, list) and len(plans) == len(missions)
    for m, p in zip(missions, plans):
        assert p.cost == pytest.approx(plan_cost(m, p, "transit"), rel=1e-12)
        assert p.cost_model == "transit"


def test_auto_picks_a_solver_by_size(missions) -> None:
    assert best_solver(AUTO_EXACT_MAX_N) == "exact"
    assert best_solver(AUTO_EXACT_MAX_N + 1) == "local_search"
    plan = Planner(method="auto").plan(missions[0])
    assert plan.info["method"] == "exact"


@pytest.mark.parametrize("refine", ["mode_dp", "local_search"])
def test_refine_is_never_worse(missions, refine: str) -> None:
    planner = Planner(backend=FakeBackend(), cost_model="mission")
    for m in missions:
        raw = planner.plan(m, decode="sample", samples=2)
        refined = planner.plan(m, decode="sample", samples=2, refine=refine)
        assert refined.info["refine"] == refine
        # the stand-in samples differently each call: compare with the plan it refined
        before = refined.info.get("unrefined_cost", refined.cost)
        assert refined.cost <= before + 1e-12
        assert raw.cost >= 0


def test_mode_dp_refine_is_optimal_for_the_order(missions) -> None:
    from rf_sb3.solvers import solve

    planner = Planner(backend=FakeBackend(), cost_model="transit")
    plan = planner.plan(missions[1], refine="mode_dp")
    best = solve(missions[1], "mode_dp", order=plan.order, cost_model="transit")
    assert plan.cost == pytest.approx(best.cost, rel=1e-12)
    assert np.array_equal(plan.order, np.argsort(missions[1].centers[:, 0], kind="stable"))


def test_sample_keeps_the_cheapest(missions) -> None:
    backend = FakeBackend(seed=5)
    planner = Planner(backend=backend, cost_model="mission")
    plan = planner.plan(missions[0], decode="sample", samples=7)
    assert backend.calls == [(7, False)]
    assert plan.info["candidates"] == 7 and plan.info["decode"] == "sample"
    # replay the stand-in's draws: the plan is the cheapest of them
    replay = FakeBackend(seed=5).rollout([missions[0]] * 7, deterministic=False)
    from envs import make_plan

    costs = [make_plan(missions[0], d.order, d.corners, d.patterns, "mission").cost for d in replay]
    assert plan.cost == pytest.approx(min(costs), rel=1e-12)


def test_refine_improves_every_candidate_before_the_best_is_kept(missions) -> None:
    """With several candidates, each one is refined and the cheapest refined plan wins (refining only
    the unrefined best could miss it)."""
    from envs import make_plan
    from rf_sb3.solvers import solve

    planner = Planner(backend=FakeBackend(seed=9), cost_model="mission")
    plan = planner.plan(missions[0], decode="sample", samples=6, refine="mode_dp")
    replay = FakeBackend(seed=9).rollout([missions[0]] * 6, deterministic=False)
    refined = [solve(missions[0], "mode_dp", order=d.order, cost_model="mission").cost for d in replay]
    raw = [make_plan(missions[0], d.order, d.corners, d.patterns, "mission").cost for d in replay]
    assert plan.cost == pytest.approx(min(refined), rel=1e-12)
    winner = int(np.argmin(refined))
    assert np.array_equal(plan.order, replay[winner].order)
    assert plan.info["unrefined_cost"] == pytest.approx(raw[winner], rel=1e-12)
    assert plan.info["candidates"] == 6 and plan.info["refine"] == "mode_dp"


def test_symmetry_runs_all_eight_and_maps_back(missions) -> None:
    backend = FakeBackend()
    planner = Planner(backend=backend, cost_model="transit")
    plans = planner.plan(missions, decode="symmetry")
    assert backend.calls == [(8 * len(missions), True)]  # one batched call
    greedy = Planner(backend=FakeBackend(), cost_model="transit").plan(missions)
    for m, p, g in zip(missions, plans, greedy):
        assert p.info["transform"] in TRANSFORMS and p.info["candidates"] == 8
        assert p.cost <= g.cost + 1e-12  # identity is one of the eight
        assert p.cost == pytest.approx(plan_cost(m, p, "transit"), rel=1e-12)
    # the backend saw each mission under 8 different (valid, re-canonicalized) transforms
    for b, m in enumerate(missions):
        seen = backend.seen[8 * b : 8 * b + 8]
        assert all(s.n_areas == m.n_areas for s in seen)
        assert len({s.corners.tobytes() for s in seen}) == 8


def test_symmetry_with_samples(missions) -> None:
    backend = FakeBackend()
    plan = Planner(backend=backend).plan(missions[0], decode="symmetry", samples=3)
    assert sorted(backend.calls) == [(8, True), (24, False)]
    assert plan.info["candidates"] == 32


def test_model_limits_are_clear_errors() -> None:
    backend = FakeBackend(max_areas=20)
    planner = Planner(backend=backend)
    big = make_missions("paper", 25, 1, seed=0)[0]
    with pytest.raises(ValueError, match="mission 0 has 25 areas; this planner is capped at 20"):
        planner.plan(big)
    assert backend.calls == []  # refused before any rollout
    # more corners than the model reads is no limit (read through 4 of them: envs.corner_view)
    hexagon = Mission.from_polygons([np.array([[0.2, 0.1], [0.3, 0.15], [0.3, 0.25], [0.2, 0.3], [0.1, 0.25], [0.1, 0.15]])])  # fmt: skip
    assert planner.plan(hexagon).order.tolist() == [0]


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"decode": "beam"}, "unknown decode 'beam'"),
        ({"refine": "lkh"}, "unknown refine 'lkh'"),
        ({"samples": 0}, "samples must be a positive integer"),
        ({"decode": "sample"}, "needs a model"),
    ],
)
def test_bad_plan_arguments(missions, kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        Planner(method="nearest").plan(missions[0], **kwargs)


def test_bad_construction() -> None:
    with pytest.raises(ValueError, match="exactly one of method"):
        Planner()
    with pytest.raises(ValueError, match="exactly one of method"):
        Planner(method="nearest", backend=FakeBackend())
    with pytest.raises(ValueError, match="unknown method 'magic'"):
        Planner(method="magic")
    with pytest.raises(ValueError, match="unknown cost_model"):
        Planner(method="nearest", cost_model="fuel")
    with pytest.raises(ValueError, match=r"expected an envs\.Mission"):
        Planner(method="nearest").plan([np.zeros((2, 4, 2))])


def test_no_shipped_model_yet_is_explained(tmp_path) -> None:
    from rf_sb3.models.loading import SHIPPED_MODEL

    if SHIPPED_MODEL.exists():
        pytest.skip("a shipped model exists in this version")
    with pytest.raises(ModelNotFoundError, match=r"no shipped model exists yet.*rf-sb3 train.*method="):
        Planner.load()
    with pytest.raises(ModelNotFoundError, match="no such model file"):
        Planner.load(tmp_path / "missing.zip")
    (tmp_path / "junk.zip").write_text("not a zip")
    with pytest.raises(ValueError, match="not a readable SB3 model zip"):
        Planner.load(tmp_path / "junk.zip")


def test_backend_rejects_a_foreign_model() -> None:
    class Foreign:
        observation_space = None

    with pytest.raises(ValueError, match="not the coverage-routing Dict observation"):
        SB3PolicyBackend(Foreign())


@pytest.mark.parametrize(("refine", "pricings"), [(None, 1), ("mode_dp", 2), ("local_search", 2)])
def test_solver_planner_prices_each_plan_once(
    missions, monkeypatch, refine: str | None, pricings: int
) -> None:
    # one geometric pricing per plan a solver makes (the solver's, and the refinement's); the
    # Planner's own bookkeeping (info, waypoints, comparisons) reuses plan.cost
    import envs
    import rf_sb3.planner

    calls: list[str] = []

    def counted(name: str, fn):
        def wrapper(*args, **kwargs):
            calls.append(name)
            return fn(*args, **kwargs)

        return wrapper

    monkeypatch.setattr(envs, "make_plan", counted("make_plan", envs.make_plan))
    monkeypatch.setattr(envs, "plan_cost", counted("plan_cost", envs.plan_cost))
    monkeypatch.setattr(rf_sb3.planner, "make_plan", counted("make_plan", rf_sb3.planner.make_plan))
    plan = Planner(method="two_stage", cost_model="mission").plan(missions[1], refine=refine)
    assert calls == ["make_plan"] * pricings
    assert plan.cost == pytest.approx(plan_cost(missions[1], plan, "mission"), rel=1e-12)
    if refine is not None:
        assert plan.info["unrefined_cost"] >= plan.cost
