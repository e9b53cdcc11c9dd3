"""The env reused by SB3 algorithms: a short learn() each (behaviour, not learning quality)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from sb3_contrib import MaskablePPO
from stable_baselines3 import A2C, DQN, PPO

from envs import CoverageRoutingEnv, CoverageRoutingVecEnv

torch.set_num_threads(1)
TINY = {"net_arch": [16]}


def test_maskable_ppo_single_env() -> None:
    env = CoverageRoutingEnv(n_areas=4)  # raise mode: a masked sample outside the masks would fail
    model = MaskablePPO(
        "MultiInputPolicy", env, n_steps=16, batch_size=16, n_epochs=1, policy_kwargs=TINY, seed=0
    )
    model.learn(32)
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, action_masks=env.action_masks(), deterministic=True)
    assert env.action_masks()[action[0]]


def test_maskable_ppo_batched_vec_env() -> None:
    vec = CoverageRoutingVecEnv(8, n_areas=4, max_areas=5, seed=0)
    model = MaskablePPO(
        "MultiInputPolicy", vec, n_steps=8, batch_size=32, n_epochs=1, policy_kwargs=TINY, seed=0
    )
    model.learn(128)
    assert model.num_timesteps >= 128


@pytest.mark.parametrize("algo", [PPO, A2C])
def test_unmasked_joint_algorithms(algo) -> None:
    env = CoverageRoutingEnv(n_areas=4, invalid_action="penalize")
    kwargs = {"n_steps": 8, "policy_kwargs": TINY, "seed": 0}
    if algo is PPO:
        kwargs.update(batch_size=8, n_epochs=1)
    model = algo("MultiInputPolicy", env, **kwargs)
    model.learn(32)
    assert model.num_timesteps >= 32


def test_dqn_sequential() -> None:
    env = CoverageRoutingEnv(n_areas=4, action_mode="sequential", invalid_action="penalize")
    model = DQN(
        "MultiInputPolicy",
        env,
        learning_starts=8,
        buffer_size=64,
        batch_size=8,
        train_freq=4,
        policy_kwargs=TINY,
        seed=0,
    )
    model.learn(48)
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    assert 0 <= int(action) < env.action_space.n
    assert np.isfinite(model.q_net(model.policy.obs_to_tensor(obs)[0]).detach().numpy()).all()
