"""``Planner.plan(decode="auto")``: each mission gets the recommended decode for its size, the
same plans as naming those options, in the caller's order; a solver planner plans as with
``"greedy"``; options the choice sets itself are refused by name."""

from __future__ import annotations

import pytest

import envs
from rf_sb3.planner import AUTO_MODEL_MAX_N, Planner, auto_decode
from rf_sb3.policy_backend import SB3PolicyBackend

TINY = dict(embed_dim=16, n_attention_heads=2, n_layers=2, mode_dim=8)


@pytest.fixture(scope="module")
def planner() -> Planner:
    from rf_sb3 import REINFORCE

    env = envs.CoverageRoutingVecEnv(4, n_areas=8, seed=0, solved_heads=["start", "pattern"])
    model = REINFORCE(
        "RouteFormerPolicy", env, baseline="exponential", policy_kwargs=TINY, seed=0, device="cpu"
    )
    return Planner(backend=SB3PolicyBackend(model, env_kwargs={"solved_heads": ["start", "pattern"]}))


def test_auto_options_by_size() -> None:
    assert auto_decode(AUTO_MODEL_MAX_N) == {"decode": "symmetry", "starts": 4, "refine": "mode_dp"}
    assert auto_decode(AUTO_MODEL_MAX_N + 1) == {
        "decode": "two_stage",
        "refine": "redecode",
        "rounds": "fast",
    }


def test_each_mission_is_planned_as_its_size_recommends(planner: Planner) -> None:
    small = envs.make_missions("paper", 9, 2, seed=1)
    large = envs.make_missions("paper", AUTO_MODEL_MAX_N + 5, 2, seed=2)
    missions = [small[0], large[0], small[1], large[1]]  # interleaved: the order must be kept
    plans = planner.plan(missions, decode="auto")
    for m, p in zip(missions, plans):
        want = planner.plan(m, **auto_decode(m.n_areas))
        assert p.order.tolist() == want.order.tolist() and p.cost == pytest.approx(want.cost, rel=1e-12)
        assert (
            p.info["auto"] == auto_decode(m.n_areas) and p.info["decode"] == auto_decode(m.n_areas)["decode"]
        )
    one = planner.plan(large[1], decode="auto")
    assert one.cost == pytest.approx(plans[3].cost, rel=1e-12)


def test_a_solver_planner_plans_auto_as_greedy() -> None:
    m = envs.make_missions("paper", 12, 1, seed=3)[0]
    solver = Planner(method="two_stage")
    assert solver.plan(m, decode="auto").order.tolist() == solver.plan(m).order.tolist()
    refined = solver.plan(m, decode="auto", refine="local_search")
    assert refined.cost == pytest.approx(solver.plan(m, refine="local_search").cost, rel=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "named"),
    [
        ({"refine": "mode_dp"}, "refine"),
        ({"starts": 2}, "starts"),
        ({"rounds": 3}, "rounds"),
        ({"samples": 4}, "samples"),
    ],
)
def test_options_auto_sets_itself_are_refused(planner: Planner, kwargs: dict, named: str) -> None:
    m = envs.make_missions("paper", 8, 1, seed=4)[0]
    with pytest.raises(
        ValueError, match=rf"decode='auto' chooses its own options; do not give \['{named}'\]"
    ):
        planner.plan(m, decode="auto", **kwargs)
