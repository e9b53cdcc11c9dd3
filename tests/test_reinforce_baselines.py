"""Baselines on their own: the narrow BaselineContext is all they need (no REINFORCE, no env)."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

from envs import make_missions
from rf_sb3.algos.baselines import Baseline, RolloutBaseline, SimpleContext, make_baseline
from rf_sb3.policy import EpisodePlayer, RouteFormerPolicy
from rf_sb3.policy.observation import action_space, observation_space

th.set_num_threads(1)
SMALL = {"embed_dim": 16, "n_layers": 1, "n_attention_heads": 2, "mode_dim": 8}


def make_context(n: int = 6, seed: int = 0) -> SimpleContext:
    th.manual_seed(seed)
    policy = RouteFormerPolicy(observation_space(n), action_space(n), lambda _: 1e-3, **SMALL)
    rng = np.random.default_rng(seed)
    draws = iter(range(10**6))

    def draw(count: int) -> list:
        return make_missions("paper", int(rng.integers(4, n + 1)), count, seed=next(draws))

    return SimpleContext(policy, EpisodePlayer(policy), draw)


def test_base_class_hooks_are_no_ops() -> None:
    ctx = make_context()
    bl = make_baseline("none")
    bl.setup(ctx)
    missions = ctx.draw_missions(3)
    costs = th.tensor([1.0, 2.0, 3.0])
    assert bl.first_areas(3, 6) is None
    assert th.equal(bl.values(missions, ctx.player.observe(missions), costs), th.zeros(3))
    assert bl.update(costs) == {} and bl.epoch_end() == {}
    bl.reset_to_policy()
    assert isinstance(make_baseline("exponential"), Baseline) and make_baseline(
        "rollout", n_eval=4
    ).kwargs == {"n_eval": 4}


def test_rollout_baseline_values_are_the_frozen_greedy_costs() -> None:
    ctx = make_context()
    bl = make_baseline("rollout", n_eval=8, warmup_epochs=0)
    assert isinstance(bl, RolloutBaseline)
    bl.setup(ctx)
    assert bl.policy is not ctx.policy and not any(p.requires_grad for p in bl.policy.parameters())
    missions = make_missions("paper", 5, 4, seed=1) + make_missions("paper", 6, 2, seed=2)  # mixed sizes
    obs = ctx.player.observe(missions)
    values = bl.values(missions, obs, th.zeros(6))
    np.testing.assert_allclose(values.numpy(), bl.player.greedy_costs(missions), rtol=1e-6)
    # the frozen copy does not follow the trained policy until it is replaced or reset
    with th.no_grad():
        for p in ctx.policy.parameters():
            p.add_(0.05)
    assert not all(th.equal(a, b) for a, b in zip(bl.policy.parameters(), ctx.policy.parameters()))
    bl.reset_to_policy()
    assert all(th.equal(a, b) for a, b in zip(bl.policy.parameters(), ctx.policy.parameters()))


def test_rollout_epoch_end_replaces_only_a_significantly_better_candidate(monkeypatch) -> None:
    ctx = make_context()
    bl = make_baseline("rollout", n_eval=16, warmup_epochs=0)
    bl.setup(ctx)
    bl._ensure_eval_set()
    first_set = bl.eval_missions
    assert len(first_set) == 16 and bl.eval_costs.shape == (16,)
    monkeypatch.setattr(ctx.player, "greedy_costs", lambda missions: bl.eval_costs.copy())  # no better
    assert bl.epoch_end()["baseline/replaced"] == 0.0 and bl.eval_missions is first_set
    monkeypatch.setattr(ctx.player, "greedy_costs", lambda missions: bl.eval_costs - 0.5)  # clearly better
    logs = bl.epoch_end()
    assert logs["baseline/replaced"] == 1.0 and bl.replacements == 1 and bl.eval_missions is not first_set


def test_warmup_then_rollout_and_shared_and_critic() -> None:
    ctx = make_context()
    missions = ctx.draw_missions(4)
    obs = ctx.player.observe(missions)
    costs = th.tensor([4.0, 2.0, 3.0, 5.0])
    warm = make_baseline("rollout", n_eval=4, warmup_epochs=1)
    warm.setup(ctx)
    assert th.allclose(warm.values(missions, obs, costs), th.full((4,), 3.5))  # first batch: its mean
    shared = make_baseline("shared", n_rollouts=2)
    assert shared.first_areas(2, 5).tolist() == [0, 1, 0, 1]
    assert shared.values(missions, obs, costs).tolist() == [3.0, 3.0, 4.0, 4.0]
    critic = make_baseline("critic", learning_rate=1e-2)
    critic.setup(ctx)
    with pytest.raises(RuntimeError, match="needs the values"):
        critic.update(costs)
    assert critic.values(missions, obs, costs).shape == (4,)
    assert critic.update(costs)["train/critic_loss"] > 0


def test_reinforce_builds_its_baseline_once_and_plays_any_sizes(monkeypatch) -> None:
    import rf_sb3.algos.reinforce as reinforce_module
    from envs.vec_env import CoverageRoutingVecEnv
    from rf_sb3 import REINFORCE

    calls = []
    real = reinforce_module.make_baseline
    monkeypatch.setattr(reinforce_module, "make_baseline", lambda *a, **k: calls.append(a) or real(*a, **k))
    env = CoverageRoutingVecEnv(8, n_areas=6, seed=0)
    algo = REINFORCE(
        "RouteFormerPolicy", env, baseline="rollout", baseline_kwargs={"n_eval": 8}, policy_kwargs=SMALL
    )
    assert len(calls) == 1
    assert algo.baseline.ctx is algo and algo.baseline.ctx.policy is algo.policy
    missions = make_missions("paper", 4, 3, seed=0) + make_missions("paper", 6, 2, seed=1)
    costs = algo.greedy_costs(algo.policy, missions)
    assert costs.shape == (5,) and np.all(costs > 0)
    np.testing.assert_allclose(costs, EpisodePlayer(algo.policy).greedy_costs(missions), rtol=1e-6)
