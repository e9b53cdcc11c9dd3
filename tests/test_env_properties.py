"""Property tests (hypothesis): masked random episodes over random configurations."""

from __future__ import annotations

import numpy as np
from _env_helpers import batch_masked_actions, rollout
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from envs import CoverageRoutingEnv, CoverageRoutingVecEnv, coverage_waypoints, make_plan


def _independent_cost(mission, plan, cost_model: str) -> float:
    """The plan's cost from the waypoints of its coverage paths (neither the env's nor plan_cost's arrays)."""
    total = 0.0
    paths = []
    for i, k, z in zip(plan.order, plan.corners, plan.patterns):
        if cost_model == "tsp":
            c = mission.centers[i]
            paths.append(np.stack([c, c]))
        else:
            paths.append(coverage_waypoints(mission.corners[i], int(k), int(z), mission.sweep_width))
    for t, path in enumerate(paths):
        nxt = paths[(t + 1) % len(paths)]
        total += float(np.linalg.norm(nxt[0] - path[-1]))
        if cost_model == "mission":
            total += float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
    return total


configs = st.fixed_dictionaries(
    {
        "n_areas": st.integers(1, 7),
        "pad": st.integers(0, 3),
        "regime": st.sampled_from(["paper", "large", "dense", "polygons"]),
        "mode": st.sampled_from(["joint", "sequential"]),
        "cost_model": st.sampled_from(["transit", "mission", "tsp"]),
        "fixed": st.sampled_from([None, {"pattern": 0}, {"start": 2}, {"start": 1, "pattern": 2}]),
        "seed": st.integers(0, 2**31 - 1),
    }
)


def _env(cfg: dict) -> CoverageRoutingEnv:
    fixed = None if cfg["cost_model"] == "tsp" else cfg["fixed"]
    return CoverageRoutingEnv(
        n_areas=cfg["n_areas"],
        max_areas=cfg["n_areas"] + cfg["pad"],
        regime=cfg["regime"] if cfg["n_areas"] <= 5 or cfg["regime"] != "large" else "paper",
        action_mode=cfg["mode"],
        cost_model=cfg["cost_model"],
        fixed_heads=fixed,
    )


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(cfg=configs)
def test_masked_episodes_visit_every_area_once_and_return_minus_cost(cfg: dict) -> None:
    env = _env(cfg)
    _, ret, info = rollout(env, np.random.default_rng(cfg["seed"]), seed=cfg["seed"])
    plan, mission = info["plan"], info["mission"]
    assert sorted(plan.order.tolist()) == list(range(cfg["n_areas"]))
    for name, value in env.config.fixed_heads.items():
        assert (getattr(plan, {"start": "corners", "pattern": "patterns"}[name]) == value).all()
    independent = _independent_cost(mission, plan, env.cost_model)
    assert np.isclose(ret, -independent, rtol=1e-9, atol=1e-12)
    assert np.isclose(plan.cost, independent, rtol=1e-9, atol=1e-12)
    assert np.isclose(
        make_plan(mission, plan.order, plan.corners, plan.patterns, env.cost_model).cost, plan.cost
    )


@settings(max_examples=20, deadline=None)
@given(cfg=configs)
def test_seeds_reproduce_missions_and_episodes(cfg: dict) -> None:
    runs = [rollout(_env(cfg), np.random.default_rng(cfg["seed"]), seed=cfg["seed"]) for _ in range(2)]
    (obs_a, ret_a, info_a), (obs_b, ret_b, info_b) = runs
    assert ret_a == ret_b and len(obs_a) == len(obs_b)
    for a, b in zip(obs_a, obs_b):
        for key in a:
            np.testing.assert_array_equal(a[key], b[key])
    np.testing.assert_array_equal(info_a["mission"].corners, info_b["mission"].corners)


@settings(max_examples=10, deadline=None)
@given(cfg=configs, num=st.integers(1, 5))
def test_vec_returns_minus_plan_costs(cfg: dict, num: int) -> None:
    env = _env(cfg)
    vec = CoverageRoutingVecEnv(num, seed=cfg["seed"], **env.config.kwargs())
    obs, rng = vec.reset(), np.random.default_rng(cfg["seed"])
    returns, done_any = np.zeros(num), np.zeros(num, dtype=bool)
    while not done_any.all():
        obs, rewards, dones, infos = vec.step(batch_masked_actions(obs, cfg["mode"], rng))
        returns += np.where(done_any, 0.0, rewards)
        for i in np.flatnonzero(dones & ~done_any):
            info = infos[i]
            assert sorted(info["plan"].order.tolist()) == list(range(cfg["n_areas"]))
            assert np.isclose(
                returns[i], -_independent_cost(info["mission"], info["plan"], env.cost_model), rtol=1e-9
            )
        done_any |= dones
