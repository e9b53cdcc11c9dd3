"""RouteFormerPolicy under sb3-contrib MaskablePPO: batch 1, save/load, learning end to end and for real."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from sb3_contrib import MaskablePPO
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor

from envs import CoverageRoutingEnv, CoverageRoutingVecEnv, make_missions
from rf_sb3.policy import RouteFormerPolicy, reset_observation, to_tensors, tour_cost
from rf_sb3.policy.observation import action_space, observation_space
from rf_sb3.policy.player import rollout

th.set_num_threads(1)
SMALL = {"embed_dim": 32, "n_layers": 2, "n_attention_heads": 4, "mode_dim": 16}


def test_batch_size_one_in_eval_mode() -> None:
    env = CoverageRoutingEnv(n_areas=6, max_areas=8)
    model = MaskablePPO(RouteFormerPolicy, env, policy_kwargs={**SMALL, "norm": "batch"}, n_steps=16, seed=0)
    obs, _ = env.reset(seed=1)
    done = False
    while not done:
        action, _ = model.predict(obs, deterministic=True)  # no action_masks: the observation's are used
        assert action.shape == (3,)
        obs, _, done, _, _ = env.step(action)
    with th.no_grad():
        values = model.policy.predict_values(model.policy.obs_to_tensor(obs)[0])
    assert values.shape == (1, 1)


def test_plain_sb3_evaluation_never_produces_an_invalid_action() -> None:
    env = Monitor(CoverageRoutingEnv(n_areas=5, invalid_action="raise"))
    model = MaskablePPO(RouteFormerPolicy, env, policy_kwargs=SMALL, n_steps=16, seed=0)
    mean, _ = evaluate_policy(model, env, n_eval_episodes=4, deterministic=False)
    assert mean < 0


@pytest.mark.parametrize("norm", ["layer", "batch"])
def test_save_load_round_trip_gives_identical_outputs(tmp_path, norm: str) -> None:
    venv = CoverageRoutingVecEnv(4, n_areas=6, seed=0)
    kwargs = {**SMALL, "norm": norm, "knn": 3, "aggregation": "max", "tanh_clip": 7.0}
    model = MaskablePPO(
        RouteFormerPolicy, venv, policy_kwargs=kwargs, n_steps=8, batch_size=16, n_epochs=1, seed=0
    )
    model.learn(32)  # moves weights and running statistics away from their initial values
    model.save(tmp_path / "model.zip")
    model.policy.save(str(tmp_path / "policy.pt"))
    loaded = MaskablePPO.load(tmp_path / "model.zip", env=venv)
    policy_only = RouteFormerPolicy.load(str(tmp_path / "policy.pt"))
    for p in (loaded.policy, policy_only):
        assert (p.norm, p.knn, p.aggregation, p.tanh_clip, p.embed_dim) == (norm, 3, "max", 7.0, 32)
    obs = to_tensors(reset_observation(make_missions("paper", 6, 5, seed=2)))
    outs = []
    for p in (model.policy, loaded.policy, policy_only):
        p.set_training_mode(False)
        with th.no_grad():
            r = rollout(p, obs, deterministic=True, with_entropy=True)
            outs.append((r.actions, r.log_prob, r.entropy, p.predict_values(obs)))
    for other in outs[1:]:
        for x, y in zip(outs[0], other):
            assert th.equal(x, y)


def test_maskable_ppo_learns_end_to_end_single_env() -> None:
    env = CoverageRoutingEnv(n_areas=5, max_areas=7)
    model = MaskablePPO(
        RouteFormerPolicy, env, policy_kwargs=SMALL, n_steps=32, batch_size=16, n_epochs=2, seed=0
    )
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(64)
    assert model.num_timesteps >= 64
    assert any(not th.equal(a, b) for a, b in zip(before, model.policy.parameters()))


def test_maskable_ppo_learns_end_to_end_batched_vec_env() -> None:
    venv = CoverageRoutingVecEnv(16, n_areas=6, max_areas=8, regime="large", seed=0)
    model = MaskablePPO(
        RouteFormerPolicy, venv, policy_kwargs=SMALL, n_steps=8, batch_size=64, n_epochs=1, seed=0
    )
    model.learn(256)
    assert model.num_timesteps >= 256
    assert np.isfinite(model.logger.name_to_value["train/entropy_loss"])


def test_bad_spaces_raise_clear_errors() -> None:
    with pytest.raises(ValueError, match="Dict observation"):
        RouteFormerPolicy(spaces.Box(0, 1, (3,)), action_space(5), lambda _: 1e-3)
    seq = CoverageRoutingEnv(n_areas=5, action_mode="sequential")
    with pytest.raises(ValueError, match="sequential mode"):
        RouteFormerPolicy(seq.observation_space, seq.action_space, lambda _: 1e-3)
    with pytest.raises(ValueError, match="MultiDiscrete"):
        RouteFormerPolicy(observation_space(5), spaces.Discrete(5), lambda _: 1e-3)
    with pytest.raises(ValueError, match="needs 14"):
        RouteFormerPolicy(observation_space(5), spaces.MultiDiscrete([5, 4, 3, 2]), lambda _: 1e-3)


def _greedy_cost(policy: RouteFormerPolicy, obs: dict) -> float:
    policy.set_training_mode(False)
    with th.no_grad():
        r = rollout(policy, obs, deterministic=True)
        return float(tour_cost(r.encoding.mission, r.actions, r.live).mean())


@pytest.mark.slow
def test_tiny_maskable_ppo_run_improves_the_greedy_cost() -> None:
    """n = 6, 8192 env steps: the greedy cost on 200 fixed missions must drop by at least 5 %."""
    obs = to_tensors(reset_observation(make_missions("paper", 6, 200, seed=123)))
    venv = CoverageRoutingVecEnv(16, n_areas=6, seed=0)
    model = MaskablePPO(
        RouteFormerPolicy,
        venv,
        policy_kwargs=SMALL,
        n_steps=32,
        batch_size=128,
        n_epochs=4,
        learning_rate=1e-3,
        gamma=1.0,
        gae_lambda=1.0,
        seed=0,
    )
    before = _greedy_cost(model.policy, obs)
    model.learn(8192)
    after = _greedy_cost(model.policy, obs)
    assert after < 0.95 * before, (before, after)
