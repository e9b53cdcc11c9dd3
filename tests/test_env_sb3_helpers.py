"""The env with SB3's own helpers: make_vec_env, render modes, VecNormalize, MultiInputPolicy algorithms."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from gymnasium import spaces
from sb3_contrib import MaskablePPO
from stable_baselines3 import A2C, DQN, PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecNormalize

import envs
from envs import ENV_ID, CoverageRoutingAEC, CoverageRoutingEnv, CoverageRoutingVecEnv, plan_cost

torch.set_num_threads(1)
TINY = {"net_arch": [16]}
MASK_KEYS = ("area_mask", "visited", "action_mask", "corner_mask", "pattern_mask")


def _check_plan(plan: envs.Plan, mission: envs.Mission) -> None:
    assert sorted(int(i) for i in plan.order) == list(range(mission.n_areas))
    assert abs(plan_cost(mission, plan) - plan.cost) < 1e-9


class PlanCollector(BaseCallback):
    """Keeps the (plan, mission) of every episode finished during learn()."""

    def __init__(self) -> None:
        super().__init__()
        self.plans: list[tuple[envs.Plan, envs.Mission]] = []

    def _on_step(self) -> bool:
        for info in self.locals["infos"]:
            if "plan" in info:
                self.plans.append((info["plan"], info["mission"]))
        return True


def test_make_vec_env_renders_rgb_frames_of_the_plan_so_far() -> None:
    vec = make_vec_env(ENV_ID, n_envs=4, seed=0, env_kwargs={"n_areas": 3})
    assert vec.render_mode == "rgb_array"
    vec.reset()
    before = vec.get_images()
    assert len(before) == 4 and all(f.shape == (480, 480, 3) and f.dtype == np.uint8 for f in before)
    masks = np.stack(vec.env_method("action_masks"))
    actions = np.stack([np.array([np.flatnonzero(m[:3])[0], 0, 0]) for m in masks])
    vec.step(actions)
    after = vec.get_images()
    assert all(np.abs(a.astype(int) - b).sum() > 0 for a, b in zip(after, before))  # a visit was drawn
    tiled = vec.render()
    assert tiled.ndim == 3 and tiled.shape[2] == 3 and tiled.shape[0] >= 480


def test_render_modes_of_every_env_view() -> None:
    env = CoverageRoutingEnv(n_areas=3, render_mode="human")  # non-interactive backend: drawn, not shown
    env.reset(seed=0)
    done = False
    while not done:
        m = env.action_masks()
        _, _, done, _, _ = env.step(np.array([np.flatnonzero(m[:3])[0], 0, 0]))
    assert env.render() is None
    env.close()
    vec = CoverageRoutingVecEnv(2, n_areas=3, render_mode="rgb_array", seed=0)
    vec.reset()
    assert [f.shape for f in vec.get_images()] == [(480, 480, 3)] * 2
    aec = CoverageRoutingAEC(n_areas=3, render_mode="rgb_array")
    aec.reset(seed=0)
    assert aec.render().shape == (480, 480, 3)
    with pytest.raises(ValueError, match="render_mode must be None or 'rgb_array'"):
        CoverageRoutingVecEnv(2, render_mode="human")
    assert CoverageRoutingEnv(n_areas=3).render() is None


def test_masks_are_multibinary_and_vecnormalize_leaves_them_alone() -> None:
    # raise mode: one action outside the masks would fail (the registered default only penalizes)
    vec = make_vec_env(ENV_ID, n_envs=2, seed=0, env_kwargs={"n_areas": 4, "invalid_action": "raise"})
    space = vec.observation_space
    for key in MASK_KEYS:
        assert isinstance(space[key], spaces.MultiBinary), key
    with pytest.raises(ValueError, match="VecNormalize only supports"):
        VecNormalize(vec)  # SB3 names the mask key and points at norm_obs_keys
    keys = envs.normalizable_keys(space)
    assert keys == ["corners", "centers", "exits", "lengths", "current"]
    norm = VecNormalize(vec, norm_obs_keys=keys)
    model = MaskablePPO("MultiInputPolicy", norm, n_steps=16, batch_size=32, n_epochs=1, policy_kwargs=TINY)
    collector = PlanCollector()
    model.learn(64, callback=collector)
    obs = norm.reset()
    raw = norm.get_original_obs()
    for key in MASK_KEYS:
        np.testing.assert_array_equal(obs[key], raw[key])
    assert not np.allclose(obs["corners"], raw["corners"])  # the geometry is normalized
    assert collector.plans
    for plan, mission in collector.plans:
        _check_plan(plan, mission)


@pytest.mark.parametrize(
    ("algo", "env_kwargs", "kwargs"),
    [
        (PPO, {}, {"n_steps": 16, "batch_size": 32, "n_epochs": 1}),  # the registered defaults
        (A2C, {}, {"n_steps": 8}),
        (
            DQN,
            {"action_mode": "sequential"},
            {"learning_starts": 0, "buffer_size": 500, "exploration_fraction": 1.0, "train_freq": 4},
        ),
        # exact masking: in raise mode one action outside the masks would fail
        (MaskablePPO, {"invalid_action": "raise"}, {"n_steps": 16, "batch_size": 32, "n_epochs": 1}),
    ],
    ids=["ppo", "a2c", "dqn-sequential", "maskable_ppo"],
)
def test_sb3_algorithms_with_multi_input_policy_through_make_vec_env(algo, env_kwargs, kwargs) -> None:
    vec = make_vec_env(ENV_ID, n_envs=2, seed=0, env_kwargs={"n_areas": 3, **env_kwargs})
    model = algo("MultiInputPolicy", vec, policy_kwargs=TINY, seed=0, **kwargs)
    collector = PlanCollector()
    model.learn(600, callback=collector)
    assert collector.plans, "no episode finished"
    for plan, mission in collector.plans:
        _check_plan(plan, mission)
    assert len(model.ep_info_buffer) > 0  # make_vec_env's Monitor: rollout/ep_rew_mean is logged


def test_check_env_passes_on_the_registered_id_with_its_defaults() -> None:
    """``check_env(gym.make(ENV_ID))`` steps random actions: it failed in raise mode at the first
    already-visited area; the registered id penalizes and counts them instead."""
    import gymnasium as gym
    from stable_baselines3.common.env_checker import check_env

    env = gym.make(ENV_ID)
    assert env.unwrapped.config.invalid_action == "penalize" and env.unwrapped.config.n_areas == 20
    check_env(env, warn=False)
    env.reset(seed=0)
    _, r, *_, info = env.step(np.array([0, 0, 0]))
    assert info["invalid_actions"] == 0
    _, r, *_, info = env.step(np.array([0, 0, 0]))  # area 0 again
    assert r == -1.0 and info["invalid_actions"] == 1 and "already visited" in info["invalid_action"]
    env.reset(seed=1)
    assert env.step(np.array([0, 0, 0]))[-1]["invalid_actions"] == 0  # counted per episode
    assert CoverageRoutingEnv().config.invalid_action == "raise"  # the class keeps the strict default
