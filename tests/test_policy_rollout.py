"""Whole-episode decoding on one encoding vs the real env: observations, dynamics, costs, log-probs."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from _env_helpers import small_policy as make_policy

from envs import CoverageRoutingEnv, CoverageRoutingVecEnv, make_missions, make_plan, plan_cost
from rf_sb3.policy import DecodeState, reset_observation, to_tensors, tour_cost
from rf_sb3.policy.observation import action_space, observation_space
from rf_sb3.policy.player import rollout

th.set_num_threads(1)


def test_spaces_and_reset_observation_match_the_env() -> None:
    env = CoverageRoutingEnv(n_areas=5, max_areas=8, fixed_heads={"pattern": 2})
    assert env.observation_space == observation_space(8) and env.action_space == action_space(8)
    missions = make_missions("polygons", 5, 3, seed=1)
    stacked = reset_observation(missions, max_areas=8, fixed_heads={"pattern": 2})
    for b, m in enumerate(missions):
        obs, _ = env.reset(options={"mission": m})
        for key, value in obs.items():
            assert np.array_equal(value, stacked[key][b]), key


@pytest.mark.parametrize("cost_model", ["transit", "mission", "tsp"])
def test_torch_rollout_follows_the_env_step_by_step(cost_model: str) -> None:
    """Step the env with the decoded actions: every observation matches the torch-side state, the
    env's per-step log-probability equals the rollout's, and the costs agree with ``plan_cost``."""
    missions = make_missions("paper", 5, 2, seed=2) + make_missions("large", 4, 1, seed=2)
    kwargs = {"n_areas": 5, "max_areas": 6, "cost_model": cost_model}
    policy = make_policy(6)
    obs0 = to_tensors(reset_observation(missions, max_areas=6, cost_model=cost_model))
    with th.no_grad():
        roll = rollout(policy, obs0, deterministic=False)
        costs = tour_cost(roll.encoding.mission, roll.actions, roll.live, cost_model)
    env = CoverageRoutingEnv(**kwargs)
    for b, m in enumerate(missions):
        obs, _ = env.reset(options={"mission": m})
        total = 0.0
        n = m.n_areas
        assert int(roll.live[b].sum()) == n
        for t in range(n):
            tobs = to_tensors({k: v[None] for k, v in obs.items()})
            with th.no_grad():
                _, lp, _ = policy.evaluate_actions(tobs, roll.actions[b : b + 1, t])
            assert lp.item() == pytest.approx(roll.step_log_probs[b, t].item(), abs=1e-4)
            obs, reward, term, _, info = env.step(roll.actions[b, t].numpy())
            total += reward
        assert term
        plan = info["plan"]
        a = roll.actions[b, :n].numpy()
        assert np.array_equal(plan.order, a[:, 0]) and np.array_equal(plan.corners, a[:, 1])
        assert costs[b].item() == pytest.approx(plan_cost(m, plan, cost_model), rel=1e-5)
        assert -total == pytest.approx(plan.cost, rel=1e-9)


def test_teacher_forced_episode_log_prob_from_a_stored_encoding() -> None:
    """REINFORCE's use: sample with gradients, then recompute the same log-probabilities from the
    stored encoding and actions; ``Encoding.index`` repeats rows without re-encoding."""
    policy = make_policy(7)
    policy.set_training_mode(True)
    missions = make_missions("paper", 7, 3, seed=3) + make_missions("paper", 5, 1, seed=3)
    obs = to_tensors(reset_observation(missions, max_areas=7))
    roll = rollout(policy, obs, deterministic=False, with_entropy=True)
    assert roll.log_prob.requires_grad
    replay = rollout(policy, obs, actions=roll.actions, encoding=roll.encoding)
    assert th.allclose(roll.log_prob, replay.log_prob, atol=1e-5)
    roll.log_prob.sum().backward()
    assert policy.encoder.node_embed.weight.grad is not None  # gradients reach the encoder
    assert (roll.entropy[~roll.live] == 0).all() and (roll.entropy[roll.live] >= 0).all()
    rows = th.arange(4).repeat_interleave(2)
    with th.no_grad():
        twice = rollout(
            policy,
            {k: v[rows] for k, v in obs.items()},
            actions=roll.actions[rows],
            encoding=roll.encoding.index(rows),
        )
    assert th.allclose(twice.log_prob, roll.log_prob.detach()[rows], atol=1e-5)
    with pytest.raises(ValueError, match="not finished"):
        rollout(policy, obs, actions=roll.actions[:, :3], encoding=roll.encoding)


def test_greedy_rollout_is_deterministic_and_valid() -> None:
    policy = make_policy(10)
    missions = make_missions("dense", 9, 4, seed=4)
    obs = to_tensors(reset_observation(missions, max_areas=10))
    with th.no_grad():
        r1 = rollout(policy, obs, deterministic=True)
        r2 = rollout(policy, obs, deterministic=True)
    assert th.equal(r1.actions, r2.actions)
    for b, m in enumerate(missions):
        a = r1.actions[b, : m.n_areas].numpy()
        make_plan(m, a[:, 0], a[:, 1], a[:, 2])  # raises on an invalid plan


def test_decode_state_rejects_an_invalid_area() -> None:
    policy = make_policy(5)
    obs = to_tensors(reset_observation(make_missions("paper", 4, 1, seed=5), max_areas=5))
    state = DecodeState.from_obs(obs)
    enc = policy.encode(obs)
    state = state.advance(enc.mission, th.tensor([[2, 0, 0]]))
    with pytest.raises(ValueError, match="head 'area': action 2"):
        state.advance(enc.mission, th.tensor([[2, 0, 0]]))
    with pytest.raises(ValueError, match="head 'area': action 4"):
        state.advance(enc.mission, th.tensor([[4, 0, 0]]))  # padded


def test_vec_env_observations_feed_the_policy() -> None:
    venv = CoverageRoutingVecEnv(4, n_areas=6, seed=0)
    policy = make_policy(6)
    obs = venv.reset()
    for _ in range(6):
        with th.no_grad():
            actions, _, _ = policy(policy.obs_to_tensor(obs)[0], action_masks=venv.action_masks())
        obs, _, dones, infos = venv.step(actions.numpy())
    assert dones.all() and all("plan" in i for i in infos)


@pytest.mark.skipif(not th.cuda.is_available(), reason="no CUDA device")
def test_cuda_rollout_matches_cpu() -> None:
    policy = make_policy(8)
    obs = to_tensors(reset_observation(make_missions("paper", 8, 4, seed=6)))
    with th.no_grad():
        cpu = rollout(policy, obs, deterministic=True)
        policy.to("cuda")
        gpu = rollout(
            policy, to_tensors(reset_observation(make_missions("paper", 8, 4, seed=6)), "cuda"), True
        )
    assert th.equal(cpu.actions, gpu.actions.cpu())
    assert th.allclose(cpu.log_prob, gpu.log_prob.cpu(), atol=1e-4)


def test_with_max_areas_keeps_weights_and_decisions() -> None:
    policy = make_policy(6, norm="batch")
    bigger = policy.with_max_areas(11)
    assert bigger.action_space == action_space(11) and not bigger.training
    missions = make_missions("paper", 6, 3, seed=7)
    with th.no_grad():
        a = rollout(policy, to_tensors(reset_observation(missions, max_areas=6)), deterministic=True)
        b = rollout(bigger, to_tensors(reset_observation(missions, max_areas=11)), deterministic=True)
    assert th.equal(a.actions, b.actions) and th.allclose(a.log_prob, b.log_prob, atol=1e-5)
