"""The episode player against the numpy env (the reference), for every head configuration and cost model."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

from envs import CoverageRoutingEnv, make_missions, make_plan, plan_cost
from rf_sb3.policy import DecodeState, EpisodePlayer, RouteFormerPolicy, to_tensors
from rf_sb3.policy.observation import action_space, observation_space

th.set_num_threads(1)
SMALL = {"embed_dim": 32, "n_layers": 2, "n_attention_heads": 4, "mode_dim": 16}
N_MAX = 7

#: (env keyword arguments, player keyword arguments): learned heads under each cost model, a
#: fixed pattern head, TSP mode (areas as points, start and pattern fixed to 0) and solved heads
CONFIGS = {
    "learned-transit": ({"cost_model": "transit"}, {"cost_model": "transit"}),
    "learned-mission": ({"cost_model": "mission"}, {"cost_model": "mission"}),
    "fixed-pattern-mission": (
        {"cost_model": "mission", "fixed_heads": {"pattern": 2}},
        {"cost_model": "mission", "fixed_heads": {"pattern": 2}},
    ),
    "tsp-mode": ({"cost_model": "tsp"}, {"cost_model": "tsp"}),
    # solved heads (the mode DP at episode end): both, and the pattern given a learned corner
    "solved-start-pattern-mission": (
        {"cost_model": "mission", "solved_heads": ("start", "pattern")},
        {"cost_model": "mission", "solved_heads": ("start", "pattern")},
    ),
    "solved-pattern-transit": (
        {"cost_model": "transit", "solved_heads": ("pattern",)},
        {"cost_model": "transit", "solved_heads": ("pattern",)},
    ),
}


def make_policy(n: int = N_MAX, seed: int = 0, **kwargs) -> RouteFormerPolicy:
    th.manual_seed(seed)
    policy = RouteFormerPolicy(observation_space(n), action_space(n), lambda _: 1e-3, **{**SMALL, **kwargs})
    policy.set_training_mode(False)
    return policy


def mixed_missions() -> list:
    """Missions of different sizes in one batch (padding), from two regimes."""
    return (
        make_missions("paper", 5, 2, seed=2)
        + make_missions("large", 7, 1, seed=2)
        + make_missions("polygons", 3, 1, seed=2)
    )


def _state_matches_obs(state: DecodeState, obs: dict, row: int) -> None:
    n = obs["visited"].shape[0]
    assert np.array_equal(state.visited[row].numpy(), obs["visited"] > 0.5)
    assert int(state.first[row]) == round(float(obs["first_area"][0]))
    assert int(state.last[row]) == round(float(obs["last_area"][0]))
    assert int(state.step[row]) == round(float(obs["step"][0]))
    assert np.allclose(state.current[row].numpy(), obs["current"], atol=1e-6)
    assert np.array_equal(state.area_valid[row].numpy(), obs["action_mask"][:n] > 0.5)


@pytest.mark.parametrize("name", list(CONFIGS))
@pytest.mark.parametrize("deterministic", [False, True])
def test_player_follows_the_env_step_by_step(name: str, deterministic: bool) -> None:
    """Step the env with the player's actions: the torch-side state equals every env observation,
    each step's log-probability equals the SB3 path's on the env observation (with the env's own
    action mask), and the costs equal the env's return and ``plan_cost``."""
    env_kwargs, player_kwargs = CONFIGS[name]
    missions = mixed_missions()
    policy = make_policy()
    player = EpisodePlayer(policy, **player_kwargs)
    obs0 = player.observe(missions)
    with th.no_grad():
        ep = player.play(obs0, deterministic=deterministic)
    state = DecodeState.from_obs(obs0)
    cost_model = player.cost_model
    for b, m in enumerate(missions):
        env = CoverageRoutingEnv(n_areas=m.n_areas, max_areas=N_MAX, **env_kwargs)
        obs, _ = env.reset(options={"mission": m})
        for key in obs:  # the player's reset observation is the env's
            assert np.array_equal(obs0[key][b].numpy(), obs[key].astype(np.float32)), key
        assert int(ep.n_steps[b]) == m.n_areas
        total = 0.0
        row_state = state.index(th.tensor([b]))
        for t in range(m.n_areas):
            _state_matches_obs(row_state, obs, 0)
            tobs = to_tensors({k: v[None] for k, v in obs.items()})
            a = ep.actions[b : b + 1, t]
            with th.no_grad():
                dist = policy.get_distribution(tobs, action_masks=env.action_masks()[None])
                lp = dist.log_prob(a)
                if deterministic:
                    assert th.equal(dist.mode(), a)
            assert lp.item() == pytest.approx(ep.step_log_probs[b, t].item(), abs=1e-4)
            obs, reward, term, _, info = env.step(a[0].numpy())
            total += reward
            row_state = row_state.advance(player.policy.encode(tobs).mission, a)
        assert term and not bool(ep.live[b, m.n_areas :].any())
        plan = info["plan"]
        order, corners, patterns = ep.decisions(b)
        assert np.array_equal(plan.order, order) and np.array_equal(plan.corners, corners)
        assert np.array_equal(plan.patterns, patterns)
        assert ep.costs[b].item() == pytest.approx(plan_cost(m, plan, cost_model), rel=1e-5)
        assert -total == pytest.approx(ep.costs[b].item(), rel=1e-5)


def test_teacher_forcing_multi_start_and_gradients() -> None:
    """Sampled episodes with gradients; the same log-probabilities from stored actions; a forced
    first area has probability 1 and is obeyed; rows can be repeated without re-encoding."""
    policy = make_policy()
    policy.set_training_mode(True)
    player = EpisodePlayer(policy)
    missions = mixed_missions()
    obs = player.observe(missions)
    ep = player.play(obs, with_entropy=True)
    assert ep.log_prob.requires_grad and ep.costs.shape == (4,)
    replay = player.play(obs, actions=ep.actions, encoding=ep.encoding)
    assert th.allclose(ep.log_prob, replay.log_prob, atol=1e-5)
    ep.log_prob.sum().backward()
    assert policy.encoder.node_embed.weight.grad is not None
    assert (ep.entropy[~ep.live] == 0).all() and (ep.entropy[ep.live] >= 0).all()

    first = th.tensor([4, 1, 6, 2])
    with th.no_grad():
        forced = player.play(obs, first_areas=first)
        free = player.play(obs, actions=forced.actions)
    assert th.equal(forced.actions[:, 0, 0], first)
    # the forced step's log-probability lacks the area head's term, the rest is the same
    area_lp = free.step_log_probs[:, 0] - forced.step_log_probs[:, 0]
    assert (area_lp < 0).all()
    assert th.allclose(forced.step_log_probs[:, 1:], free.step_log_probs[:, 1:], atol=1e-5)
    with pytest.raises(ValueError, match=r"first_areas\[3\] = 5 is not a valid area of batch row 3"):
        player.play(obs, first_areas=th.tensor([0, 0, 0, 5]))  # mission 3 has 3 areas
    with pytest.raises(ValueError, match="not finished"):
        player.play(obs, actions=ep.actions[:, :2])


def test_greedy_costs_any_sizes_in_batches_and_alone() -> None:
    """``greedy_costs`` takes missions of different sizes in any batch size, restores the training
    mode and gives the costs of valid greedy plans."""
    policy = make_policy(norm="layer")  # batch-independent: batches of 1 and 3 give the same plans
    policy.set_training_mode(True)
    missions = mixed_missions() * 2
    costs = EpisodePlayer(policy, batch_size=3).greedy_costs(missions)
    alone = EpisodePlayer(policy, batch_size=1).greedy_costs(missions)
    assert policy.training and costs.shape == (8,) and costs.dtype == np.float64
    np.testing.assert_allclose(costs, alone, rtol=1e-5)
    for m, ep in zip(missions, EpisodePlayer(policy, batch_size=1).greedy(missions)):
        order, corners, patterns = ep.decisions(0)
        assert make_plan(m, order, corners, patterns).cost == pytest.approx(float(ep.costs[0]), rel=1e-5)
    with pytest.raises(ValueError, match="mission 0 has 9 areas; the policy takes at most 7"):
        EpisodePlayer(policy).greedy_costs(make_missions("paper", 9, 1, seed=0))


def test_sample_is_seeded_and_leaves_the_global_rng_alone() -> None:
    policy = make_policy()
    player = EpisodePlayer(policy)
    missions = mixed_missions()
    th.manual_seed(123)
    before = th.get_rng_state()
    a = player.sample(missions, generator_seed=5)[0].actions
    b = player.sample(missions, generator_seed=5)[0].actions
    assert th.equal(a, b) and th.equal(th.get_rng_state(), before)


def test_symmetric_copies() -> None:
    from rf_sb3 import symmetry

    missions = mixed_missions()[:2]
    copies = EpisodePlayer.symmetric(missions)
    assert [name for name, _ in copies] == list(symmetry.TRANSFORMS) * 2
    assert copies[0][1] is missions[0] and copies[8][1] is missions[1]


def test_inference_context_switches_to_eval_mode_and_restores_it() -> None:
    """``EpisodePlayer.inference``: eval mode and inference mode in the block, the training mode
    restored after it (also on an error); a policy in eval mode already is left alone."""
    policy = make_policy()
    player = EpisodePlayer(policy)
    policy.set_training_mode(True)
    with player.inference() as switched:
        assert switched and not policy.training and th.is_inference_mode_enabled()
    assert policy.training and not th.is_inference_mode_enabled()
    with pytest.raises(RuntimeError, match="inside"), player.inference():
        raise RuntimeError("inside")
    assert policy.training
    policy.set_training_mode(False)
    with player.inference() as switched:
        assert not switched and not policy.training
    assert not policy.training
