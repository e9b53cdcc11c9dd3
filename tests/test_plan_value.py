"""``Plan`` is a value: equality and hashing over its decisions and cost parts; ``plan_cost`` prices
a plan in its own cost model unless told otherwise."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from envs import CoverageRoutingVecEnv, Plan, make_missions, make_plan, plan_cost


@pytest.fixture
def mission():
    return make_missions("paper", 6, 1, seed=0)[0]


def _decisions(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.permutation(6), rng.integers(0, 4, 6), rng.integers(0, 3, 6)


def test_equal_plans_are_equal_and_hash_equal(mission) -> None:
    a = make_plan(mission, *_decisions(1), cost_model="mission")
    b = make_plan(mission, *(list(x) for x in _decisions(1)), cost_model="mission", info={"by": "me"})
    assert a == b and hash(a) == hash(b)  # arrays compared by value; info is not part of the value
    assert len({a, b}) == 1 and a in [b]
    assert a != make_plan(mission, *_decisions(2), cost_model="mission")
    assert a != make_plan(mission, *_decisions(1), cost_model="transit")  # same decisions, other model
    assert a != dataclasses.replace(a, cost=a.cost + 1e-12)
    assert a != "not a plan"


def test_replace_keeps_the_value(mission) -> None:
    a = make_plan(mission, *_decisions(3))
    b = dataclasses.replace(a, info={"refined": True})
    assert a == b and b.info == {"refined": True} and b.order is a.order


def test_plans_from_the_env_are_values() -> None:
    env = CoverageRoutingVecEnv(2, n_areas=3, seed=0)
    env.reset()
    plans = []
    for _ in range(3):
        area = env.action_masks()[:, :3].argmax(axis=1)  # the first unvisited area, corner 0, pattern 0
        _, _, _, infos = env.step(np.stack([area, 0 * area, 0 * area], axis=1))
        plans += [i["plan"] for i in infos if "plan" in i]
    assert len(plans) == 2
    for p in plans:
        again = Plan(
            np.array(p.order),
            np.array(p.corners),
            np.array(p.patterns),
            p.cost,
            p.transit,
            p.coverage,
            p.cost_model,
        )
        assert p == again and hash(p) == hash(again)


def test_plan_cost_defaults_to_the_plans_cost_model(mission) -> None:
    p = make_plan(mission, *_decisions(4), cost_model="mission")
    assert plan_cost(mission, p) == p.cost  # was re-priced in "transit" before
    assert plan_cost(mission, p, "transit") == p.transit < p.cost
    tsp = make_plan(mission, *_decisions(4), cost_model="tsp")
    assert plan_cost(mission, tsp) == tsp.cost != p.transit

    class Decisions:  # any object with the three fields: "transit"
        order, corners, patterns = _decisions(4)

    assert plan_cost(mission, Decisions()) == p.transit
