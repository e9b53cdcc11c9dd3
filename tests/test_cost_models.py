"""One cost definition: a cost model registered in one place prices env rewards, plans, the solvers'
tensor and the policy's torch cost alike."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from _env_helpers import batch_masked_actions

from envs import (
    CoverageRoutingEnv,
    CoverageRoutingVecEnv,
    make_missions,
    make_plan,
    mode_cost_tensor,
    plan_cost,
)
from envs.costs import COST_MODELS, PENALTY_KEY, CostModel, mode_costs, mode_geometry, register_cost_model
from rf_sb3.policy import reset_observation, to_tensors, tour_cost
from rf_sb3.policy.state import MissionTensors

th.set_num_threads(1)
TURN_COST = 0.002  # per lane of a lawnmower, per ring pair of a spiral


def turn_penalty(corners: np.ndarray, widths: np.ndarray) -> np.ndarray:
    """Test-only: a turn at the end of every lane, ``(A, K, 2), (A,) -> (A, K, P)``."""
    extent = corners.max(axis=1) - corners.min(axis=1)  # (A, 2)
    lanes = np.maximum(1.0, np.ceil(extent / widths[:, None] - 1e-9))  # vertical lanes span x
    turns = np.stack([lanes[:, 0], lanes[:, 1], np.ceil(lanes.min(axis=1) / 2)], axis=1)  # (A, P)
    return np.broadcast_to(TURN_COST * turns[:, None, :], (*corners.shape[:-1], 3)).copy()


@pytest.fixture
def turns():
    """The one place the test cost model is defined."""
    model = register_cost_model(CostModel("turns", pays_coverage=True, penalty=turn_penalty))
    yield model
    COST_MODELS.pop("turns")


def _episodes(env: CoverageRoutingVecEnv, count: int, seed: int) -> list[tuple[float, object, object]]:
    """``(return, plan, mission)`` of ``count`` finished episodes with masked random actions."""
    rng = np.random.default_rng(seed)
    obs, returns, out = env.reset(), np.zeros(env.num_envs), []
    while len(out) < count:
        obs, rewards, dones, infos = env.step(batch_masked_actions(obs, env.config.action_mode, rng))
        returns += rewards
        for i in np.flatnonzero(dones):
            out.append((returns[i], infos[i]["plan"], infos[i]["mission"]))
            returns[i] = 0.0
    return out


def test_builtin_models_are_data() -> None:
    assert list(COST_MODELS)[:3] == ["transit", "mission", "tsp"]
    m = make_missions("paper", 5, 1, seed=1)[0]
    assert mode_costs(m, "transit") is None and mode_costs(m, "tsp") is None
    assert mode_costs(m, "mission") is mode_geometry(m, "mission")[2]  # the coverage lengths themselves


@pytest.mark.parametrize("mode", ["joint", "sequential"])
def test_a_registered_cost_model_prices_everything_alike(turns, mode: str) -> None:
    env = CoverageRoutingVecEnv(4, n_areas=5, max_areas=6, cost_model="turns", action_mode=mode, seed=0)
    assert PENALTY_KEY in env.observation_space.spaces
    episodes = _episodes(env, 6, seed=1)
    for ret, plan, mission in episodes:
        assert plan.cost_model == "turns"
        assert ret == pytest.approx(-plan.cost, rel=1e-12)  # the env's rewards
        assert plan_cost(mission, plan) == pytest.approx(plan.cost, rel=1e-12)  # its own model
        penalty = turn_penalty(mission.corners, np.full(mission.n_areas, mission.sweep_width))
        paid = penalty[plan.order, plan.corners, plan.patterns].sum()
        assert plan.cost == pytest.approx(plan.transit + plan.coverage + paid, rel=1e-12)
        assert plan.cost > plan_cost(mission, plan, "mission")
        d = mode_cost_tensor(mission, "turns")  # the solvers' tensor
        modes = plan.modes
        tour = sum(
            d[a, x, b, y]
            for a, x, b, y in zip(plan.order, modes, np.roll(plan.order, -1), np.roll(modes, -1))
        )
        assert tour == pytest.approx(plan.cost, rel=1e-12)


def test_torch_cost_follows_a_registered_model(turns) -> None:
    missions = make_missions("paper", 5, 3, seed=2)
    rng = np.random.default_rng(3)
    plans = [
        make_plan(m, rng.permutation(5), rng.integers(0, 4, 5), rng.integers(0, 3, 5), "turns")
        for m in missions
    ]
    obs = to_tensors(reset_observation(missions, 6, cost_model="turns"))
    tensors = MissionTensors.from_obs(obs)
    actions = th.zeros((3, 6, 3), dtype=th.long)
    live = th.zeros((3, 6), dtype=th.bool)
    for b, p in enumerate(plans):
        actions[b, :5] = th.as_tensor(np.stack([p.order, p.corners, p.patterns], axis=1))
        live[b, :5] = True
    costs = tour_cost(tensors, actions, live, "turns")
    np.testing.assert_allclose(costs.numpy(), [p.cost for p in plans], rtol=1e-5)
    assert (costs > tour_cost(tensors, actions, live, "mission")).all()


def test_single_env_reward_with_a_registered_model(turns) -> None:
    m = make_missions("paper", 3, 1, seed=4)[0]
    env = CoverageRoutingEnv(n_areas=3, cost_model="turns")
    obs, _ = env.reset(options={"mission": m})
    penalty = turn_penalty(m.corners, np.full(3, m.sweep_width))
    np.testing.assert_array_equal(obs[PENALTY_KEY], penalty.astype(np.float32))
    _, reward, *_ = env.step([1, 2, 0])
    assert reward == -(mode_geometry(m)[2][1, 2, 0] + penalty[1, 2, 0])  # first area: no leg


def test_registry_rejects_bad_models(turns) -> None:
    with pytest.raises(ValueError, match="'turns' is already registered"):
        register_cost_model(CostModel("turns"))
    with pytest.raises(ValueError, match="areas as points have no per-mode cost"):
        register_cost_model(CostModel("points_paying", points=True, pays_coverage=True))
    with pytest.raises(
        ValueError, match=r"unknown cost_model 'nope'; choose one of \['transit', 'mission', 'tsp', 'turns'\]"
    ):
        CoverageRoutingEnv(cost_model="nope")


def test_a_bad_penalty_is_named_and_changes_nothing() -> None:
    register_cost_model(CostModel("broken", penalty=lambda corners, widths: np.zeros(3)))
    try:
        env = CoverageRoutingEnv(n_areas=3, cost_model="broken")
        with pytest.raises(
            ValueError, match=r"cost model 'broken': penalty must be finite with shape \(3, 4, 3\)"
        ):
            env.reset(seed=0)
        assert not env.batch.state.area_mask.any()  # nothing was loaded
    finally:
        COST_MODELS.pop("broken")


def test_a_played_mission_keeps_its_geometry_for_plan_cost() -> None:
    from envs.geometry import mode_points

    m = make_missions("large", 6, 1, seed=7)[0]
    assert "_mode_cache" not in vars(m)
    CoverageRoutingVecEnv(2, n_areas=6, max_areas=8, seed=0).batch.load_missions(np.array([1]), [m])
    assert "modes" in vars(m)["_mode_cache"]  # cached by the env's batched load
    cached = mode_geometry(m)
    assert cached is vars(m)["_mode_cache"]["modes"]  # not recomputed
    for got, want in zip(cached, mode_points(m.corners, m.sweep_width)):
        np.testing.assert_array_equal(got, want)  # bit for bit
        assert not got.flags.writeable


@pytest.mark.parametrize("method", ["nearest", "two_stage", "mode_dp", "local_search", "exact"])
def test_solvers_take_a_registered_cost_model(turns, method: str) -> None:
    from rf_sb3.solvers import solve

    mission = make_missions("paper", 6, 1, seed=4)[0]
    plan = solve(mission, method, cost_model="turns", seed=0)
    assert plan.cost_model == "turns"
    assert plan.cost == pytest.approx(plan_cost(mission, plan))  # priced by the same definition
    transit = solve(mission, method, cost_model="transit", seed=0)
    assert plan.cost > plan_cost(mission, transit, "transit")  # the turns are paid on top
