"""REINFORCE's mixed-size training (``mission_sizes``): size views that share the policy's tensors."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

from envs import Mission, make_corners
from envs.vec_env import CoverageRoutingVecEnv
from rf_sb3.algos.reinforce import REINFORCE
from rf_sb3.policy.player import EpisodePlayer

POLICY_KWARGS = {"n_layers": 1, "embed_dim": 16, "n_attention_heads": 2}


def make_algo(sizes=(4, 6, 8), baseline="shared", num_envs=8, **kwargs) -> REINFORCE:
    env = CoverageRoutingVecEnv(num_envs, n_areas=8, max_areas=8, seed=0)
    baseline_kwargs = {"n_rollouts": 2} if baseline == "shared" else {}
    return REINFORCE(
        "RouteFormerPolicy",
        env,
        baseline=baseline,
        baseline_kwargs=baseline_kwargs,
        mission_sizes=None if sizes is None else list(sizes),
        epoch_size=64,
        policy_kwargs=POLICY_KWARGS,
        seed=3,
        **kwargs,
    )


def missions(n: int, count: int, seed: int) -> list[Mission]:
    corners = make_corners("paper", n, count, np.random.default_rng(seed))
    return [Mission(c, validate=False) for c in corners]


def test_shared_view_holds_the_same_tensors_and_plays_like_a_copy():
    algo = make_algo()
    view = algo.policy.with_max_areas(5, share_parameters=True)
    own = dict(algo.policy.named_parameters())
    for name, p in view.named_parameters():
        assert p is own[name], name
    assert view.optimizer is algo.policy.optimizer
    copy = algo.policy.with_max_areas(5)
    assert all(p is not own[name] for name, p in copy.named_parameters())
    batch = missions(5, 6, seed=1)
    shared_costs = EpisodePlayer(view).greedy_costs(batch)
    np.testing.assert_allclose(shared_costs, EpisodePlayer(copy).greedy_costs(batch), rtol=1e-6)
    # a change of the trained policy's tensors is seen by the view, not by the copy
    with th.no_grad():
        for p in algo.policy.parameters():
            p.add_(0.3 * th.randn_like(p))
    changed = EpisodePlayer(view).greedy_costs(batch)
    np.testing.assert_allclose(
        changed, EpisodePlayer(algo.policy.with_max_areas(5)).greedy_costs(batch), rtol=1e-6
    )
    np.testing.assert_allclose(EpisodePlayer(copy).greedy_costs(batch), shared_costs, rtol=1e-6)


def test_gradients_of_a_view_reach_the_trained_policy():
    algo = make_algo()
    view = algo.policy_for_size(4)
    assert view is not algo.policy and algo.policy_for_size(4) is view  # cached
    assert algo.policy_for_size(8) is algo.policy
    algo.policy.zero_grad()
    ep = EpisodePlayer(view).play(missions(4, 3, seed=2))
    ep.log_prob.sum().backward()
    grads = [p.grad for p in algo.policy.parameters() if p.requires_grad]
    assert any(g is not None and bool(g.abs().sum() > 0) for g in grads)


def test_updates_draw_their_size_from_the_weights_and_change_the_weights():
    algo = make_algo(sizes=(4, 8), mission_size_weights=[3.0, 1.0])
    draws = [algo.draw_size() for _ in range(400)]
    assert set(draws) == {4, 8}
    assert 0.65 < draws.count(4) / len(draws) < 0.85
    before = [p.detach().clone() for p in algo.policy.parameters()]
    algo.learn(total_timesteps=200)
    sizes_played = {int(ep["l"]) for ep in algo.ep_info_buffer}
    assert sizes_played == {4, 8}  # episodes of both sizes were played (l = areas decided)
    assert any(not th.equal(b, p) for b, p in zip(before, algo.policy.parameters()))


def test_one_size_equal_to_the_env_trains_exactly_as_without_mission_sizes():
    a = make_algo(sizes=(8,))
    a.learn(total_timesteps=100)
    b = make_algo(sizes=None)  # built after a learned: each starts from the same seeded RNG states
    b.learn(total_timesteps=100)
    for pa, pb in zip(a.policy.parameters(), b.policy.parameters()):
        th.testing.assert_close(pa, pb)


def test_validation_missions_are_spread_over_the_sizes_and_graded_by_size():
    algo = make_algo(sizes=(4, 6, 8), val_missions=7)
    assert [m.n_areas for m in algo.val_missions] == [4, 4, 4, 6, 6, 8, 8]
    costs = algo.greedy_costs(algo.policy, algo.val_missions)
    padded = EpisodePlayer(algo.policy).greedy_costs(algo.val_missions)  # all padded to 8
    np.testing.assert_allclose(costs, padded, rtol=1e-5)


def test_exponential_and_critic_baselines_mix_sizes():
    for baseline in ("exponential", "critic"):
        algo = make_algo(sizes=(4, 8), baseline=baseline)
        algo.learn(total_timesteps=150)
        assert {int(ep["l"]) for ep in algo.ep_info_buffer} <= {4, 8}


def test_saved_and_loaded_model_keeps_its_sizes(tmp_path):
    algo = make_algo(sizes=(4, 6), mission_size_weights=[1, 2])
    algo.learn(total_timesteps=60)
    algo.save(tmp_path / "m.zip")
    loaded = REINFORCE.load(tmp_path / "m.zip", env=CoverageRoutingVecEnv(8, n_areas=8, max_areas=8, seed=0))
    assert loaded.mission_sizes == [4, 6]
    np.testing.assert_allclose(loaded.mission_size_weights, [1 / 3, 2 / 3])
    loaded.learn(total_timesteps=60, reset_num_timesteps=False)
    assert loaded.policy_for_size(4).encoder is not None


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"mission_sizes": [4, 9]}, "exceed the env's max_areas=8"),
        ({"mission_sizes": [4, 1]}, r"mission_sizes\[1\] = 1"),
        ({"mission_sizes": [4, 2.5]}, r"mission_sizes\[1\] = 2.5"),
        ({"mission_sizes": []}, "mission_sizes is empty"),
        ({"mission_sizes": [4, 6], "mission_size_weights": [1]}, "1 entries for 2 mission_sizes"),
        ({"mission_sizes": [4, 6], "mission_size_weights": [1, -1]}, r"mission_size_weights\[1\] = -1"),
        ({"mission_sizes": [4, 6], "mission_size_weights": [0, 0]}, "at least one must be > 0"),
        ({"mission_size_weights": [1.0]}, "mission_size_weights needs mission_sizes"),
        ({"mission_sizes": [1 + 1, 6], "baseline_kwargs": {"n_rollouts": 4}}, "fewer than the shared"),
        ({"mission_sizes": [4, 6], "baseline": "rollout", "baseline_kwargs": {}}, "baseline 'rollout'"),
    ],
)
def test_bad_mission_sizes_are_named(kwargs, message):
    env = CoverageRoutingVecEnv(8, n_areas=8, max_areas=8, seed=0)
    options = {"baseline": "shared", "baseline_kwargs": {"n_rollouts": 2}, **kwargs}
    with pytest.raises(ValueError, match=message):
        REINFORCE("RouteFormerPolicy", env, policy_kwargs=POLICY_KWARGS, seed=0, **options)
