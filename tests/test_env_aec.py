"""CoverageRoutingAEC: PettingZoo API test and equality with the sequential env."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from pettingzoo.test import api_test

from envs import CoverageRoutingAEC, CoverageRoutingEnv, make_missions, plan_cost


@pytest.mark.parametrize(
    "kwargs",
    [
        {"n_areas": 5},
        {"n_areas": 3, "max_areas": 6, "cost_model": "mission"},
        {"n_areas": 4, "cost_model": "tsp"},
        {"n_areas": 4, "fixed_heads": {"pattern": 2}},
    ],
)
def test_api_test(kwargs: dict) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # naming and space-size recommendations
        api_test(CoverageRoutingAEC(**kwargs), num_cycles=40)


def test_pettingzoo_style_factory() -> None:
    from envs import aec_env

    assert aec_env.raw_env is CoverageRoutingAEC
    wrapped = aec_env.env(n_areas=3)
    assert wrapped.unwrapped.__class__ is CoverageRoutingAEC
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        api_test(wrapped, num_cycles=20)


def test_agents_follow_the_heads() -> None:
    assert CoverageRoutingAEC(n_areas=3).possible_agents == ["area", "start", "pattern"]
    assert CoverageRoutingAEC(n_areas=3, cost_model="tsp").possible_agents == ["area"]
    assert CoverageRoutingAEC(n_areas=3, fixed_heads={"start": 1}).possible_agents == ["area", "pattern"]
    with pytest.raises(ValueError, match="mode must be 'sequential'"):
        CoverageRoutingAEC(n_areas=3, action_mode="joint")


def test_same_dynamics_as_sequential_env_and_shared_reward() -> None:
    m = make_missions("paper", 4, 1, seed=5)[0]
    aec = CoverageRoutingAEC(n_areas=4, max_areas=5, cost_model="mission")
    env = CoverageRoutingEnv(n_areas=4, max_areas=5, action_mode="sequential", cost_model="mission")
    aec.reset(options={"mission": m})
    obs, _ = env.reset(options={"mission": m})
    rng = np.random.default_rng(2)
    returns = dict.fromkeys(aec.possible_agents, 0.0)
    single_return = 0.0
    for agent in aec.agent_iter():
        o, reward, term, trunc, info = aec.last()
        returns[agent] += reward
        if term or trunc:
            plan = info["plan"]
            aec.step(None)
            continue
        assert agent == env.batch.names[int(np.argmax(obs["head"]))]
        n = aec.action_space(agent).n
        np.testing.assert_array_equal(o["action_mask"], obs["action_mask"][:n])
        for key, value in o["observation"].items():
            np.testing.assert_array_equal(value, obs[key])
        action = int(rng.choice(np.flatnonzero(o["action_mask"])))
        obs, r, *_ = env.step(action)
        single_return += r
        aec.step(action)
    assert not aec.agents
    for agent, ret in returns.items():
        assert ret == pytest.approx(single_return, rel=1e-12), agent
    assert single_return == pytest.approx(-plan_cost(m, plan, "mission"), rel=1e-12)


def test_invalid_action_raises_and_changes_nothing() -> None:
    aec = CoverageRoutingAEC(n_areas=3, max_areas=4)
    aec.reset(seed=0)
    before = aec.observe("area")
    with pytest.raises(ValueError, match="head 'area': index 3 is a padded area"):
        aec.step(3)
    assert aec.agent_selection == "area"
    np.testing.assert_array_equal(aec.observe("area")["action_mask"], before["action_mask"])
    aec.step(0)
    assert aec.agent_selection == "start"
    assert not aec.observe("area")["action_mask"].any()  # not its turn
