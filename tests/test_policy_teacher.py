"""All steps' log-probabilities in one pass (``rf_sb3.policy.teacher``) against the step-by-step loop."""

from __future__ import annotations

import pytest
import torch as th

import rf_sb3.policy.player as player_module
from envs import make_missions
from rf_sb3.policy import DecodeState, EpisodePlayer, RouteFormerPolicy
from rf_sb3.policy.observation import action_space, observation_space
from rf_sb3.policy.teacher import episode_log_probs, step_states

SMALL = {"embed_dim": 32, "n_layers": 2, "n_attention_heads": 4, "mode_dim": 16, "norm": "layer"}


def make_policy(n: int, seed: int = 0) -> RouteFormerPolicy:
    th.manual_seed(seed)
    return RouteFormerPolicy(observation_space(n), action_space(n), lambda _: 1e-3, **SMALL)


def mixed_missions() -> list:
    return make_missions("paper", 5, 2, seed=2) + make_missions("large", 7, 2, seed=2)


def played_episode() -> tuple:
    """A seed-7 policy, its player, the observation of :func:`mixed_missions`, its encoding and the
    greedy episode played on it (no gradients)."""
    policy = make_policy(7)
    player = EpisodePlayer(policy)
    obs = player.observe(mixed_missions())
    with th.no_grad():
        enc = policy.encode(obs)
        ep = player.play(obs, encoding=enc)
    return policy, player, obs, enc, ep


def grads(policy: RouteFormerPolicy) -> dict[str, th.Tensor]:
    return {n: p.grad.clone() for n, p in policy.named_parameters() if p.grad is not None}


@pytest.mark.parametrize("cost_model", ["transit", "mission", "tsp"])
@pytest.mark.parametrize("forced", [False, True])
def test_training_episode_log_probs_and_gradients_equal_the_step_by_step_loop(
    monkeypatch: pytest.MonkeyPatch, cost_model: str, forced: bool
) -> None:
    """Sampled with grad enabled (REINFORCE's episode), padded missions of two sizes, every cost
    model (TSP: start and pattern fixed), with and without forced first areas (POMO)."""
    policy = make_policy(7)
    player = EpisodePlayer(policy, cost_model=cost_model)
    obs = player.observe(mixed_missions())
    first = th.tensor([1, 0, 4, 6]) if forced else None
    results = []
    for batched in (True, False):
        if not batched:
            monkeypatch.setattr(player_module, "batched_log_probs_apply", lambda policy: False)
        policy.zero_grad()
        th.manual_seed(7)
        ep = player.play(obs, first_areas=first)
        (ep.costs.detach() * ep.log_prob).mean().backward()
        results.append((ep, grads(policy)))
    (fast, g_fast), (slow, g_slow) = results
    assert th.equal(fast.actions, slow.actions) and th.equal(fast.live, slow.live)
    assert th.allclose(fast.step_log_probs, slow.step_log_probs, atol=1e-5, rtol=1e-5)
    assert th.equal(fast.costs, slow.costs)
    if forced:
        assert th.equal(fast.actions[:, 0, 0], first)
    assert g_fast.keys() == g_slow.keys()
    for name, g in g_slow.items():  # float rounding only: relative to the gradient's norm
        assert float((g_fast[name] - g).norm()) <= 1e-4 * float(g.norm()) + 1e-6, name


def test_step_states_equal_the_states_the_loop_visits() -> None:
    _, _, obs, enc, ep = played_episode()
    with th.no_grad():
        states = step_states(enc, DecodeState.from_obs(obs), ep.actions, ep.live)
        state = DecodeState.from_obs(obs)
        for t in range(ep.actions.shape[1]):
            live = ep.live[:, t]
            for field in ("visited", "first", "last", "current", "step", "area_valid"):
                got, want = getattr(states, field)[:, t], getattr(state, field)
                assert th.equal(got[live], want[live]), (field, t)
            state = state.advance(enc.mission, ep.actions[:, t])


def test_log_probs_of_given_actions_equal_teacher_forcing() -> None:
    policy, player, obs, enc, ep = played_episode()
    with th.no_grad():
        forced = player.play(obs, actions=ep.actions, encoding=enc)  # the step-by-step teacher forcing
        batched = episode_log_probs(policy, enc, DecodeState.from_obs(obs), ep.actions, ep.live)
    assert th.allclose(batched, forced.step_log_probs, atol=1e-5, rtol=1e-5)
    assert th.equal(batched[~ep.live], th.zeros_like(batched[~ep.live]))
