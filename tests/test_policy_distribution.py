"""The autoregressive action distribution: log-probabilities, normalization, validity, entropy, masks."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch as th

from envs import make_missions
from rf_sb3.policy import DecodeState, RouteFormerPolicy, reset_observation, to_tensors
from rf_sb3.policy.observation import action_space, observation_space

th.set_num_threads(1)
N, K, P = 7, 4, 3
SMALL = {"embed_dim": 32, "n_layers": 2, "n_attention_heads": 4, "mode_dim": 16}


def make_policy(n: int = N, seed: int = 0, **kwargs) -> RouteFormerPolicy:
    th.manual_seed(seed)
    policy = RouteFormerPolicy(observation_space(n), action_space(n), lambda _: 1e-3, **{**SMALL, **kwargs})
    policy.set_training_mode(False)
    return policy


def mid_episode_obs(obs: dict[str, th.Tensor], state: DecodeState) -> dict[str, th.Tensor]:
    """The observation dict of a decoding state (as the env would give it)."""
    out = dict(obs)
    n = state.visited.shape[1]
    out["visited"] = state.visited.float()
    out["first_area"] = state.first[:, None].float()
    out["last_area"] = state.last[:, None].float()
    out["current"] = state.current
    out["step"] = state.step[:, None].float()
    out["action_mask"] = th.cat([state.area_valid.float(), obs["action_mask"][:, n:]], dim=1)
    return out


def random_states(policy: RouteFormerPolicy, seed: int = 0, count: int = 6, fixed_heads=None) -> list[dict]:
    """Observations at steps 0, 1, ... of random episodes, padded missions of 4..7 areas included."""
    rng = np.random.default_rng(seed)
    missions = [
        make_missions("paper", int(rng.integers(4, N + 1)), 1, seed=seed * 100 + i)[0] for i in range(count)
    ]
    obs = to_tensors(reset_observation(missions, max_areas=N, fixed_heads=fixed_heads))
    enc = policy.encode(obs)
    state = DecodeState.from_obs(obs)
    out = [obs]
    gen = th.Generator().manual_seed(seed)
    for _ in range(3):
        valid = state.area_valid.float() + 1e-9
        area = th.multinomial(valid, 1, generator=gen)[:, 0]
        actions = th.stack(
            [area, th.randint(0, K, area.shape, generator=gen), th.randint(0, P, area.shape, generator=gen)],
            1,
        )
        state = state.advance(enc.mission, actions)
        out.append(mid_episode_obs(obs, state))
    return out


def all_joint_log_probs(policy: RouteFormerPolicy, obs: dict, masks=None) -> th.Tensor:
    """``(B, N, K, P)`` joint log-probabilities from teacher-forced ``log_prob`` of every action."""
    dist = policy.get_distribution(obs, masks)
    bsz = obs["corners"].shape[0]
    out = th.empty(bsz, N, K, P)
    for j, k, z in itertools.product(range(N), range(K), range(P)):
        out[:, j, k, z] = dist.log_prob(th.tensor([[j, k, z]] * bsz))
    return out


@pytest.mark.parametrize("norm", ["layer", "batch", "none"])
def test_forward_log_prob_equals_evaluate_actions(norm: str) -> None:
    policy = make_policy(norm=norm)
    for obs in random_states(policy, seed=1):
        with th.no_grad():
            actions, values, log_prob = policy(obs)
            values2, log_prob2, entropy = policy.evaluate_actions(obs, actions.float())
        assert th.allclose(log_prob, log_prob2, atol=1e-5)
        assert th.allclose(values, values2)
        assert values.shape == (actions.shape[0], 1) and entropy.shape == (actions.shape[0],)


def test_each_head_sums_to_one_over_valid_choices() -> None:
    policy = make_policy()
    for obs in random_states(policy, seed=2):
        with th.no_grad():
            dist = policy.get_distribution(obs)
            actions = dist.sample()
            prefixes = [(), (actions[:, 0],), (actions[:, 0], actions[:, 1])]
            for h, prefix in enumerate(prefixes):
                p = dist.head_log_probs(h, prefix).exp()
                mask = dist.head_mask(h, prefix)
                assert th.allclose((p * mask).sum(-1), th.ones(len(p)), atol=1e-6)
                assert float(p[~mask].sum()) == 0.0


def _check_valid(obs: dict, actions: th.Tensor, ext: np.ndarray | None) -> None:
    n = obs["visited"].shape[1]
    for b, (j, k, z) in enumerate(actions.tolist()):
        assert obs["action_mask"][b, j] == 1, "area not valid"
        assert obs["corner_mask"][b, j, k] == 1, "corner not valid for that area"
        assert obs["pattern_mask"][b, j, k, z] == 1, "pattern not valid for that area and corner"
        if ext is not None:
            assert ext[b, j] and ext[b, n + k] and ext[b, n + K + z], "external action_masks violated"


@pytest.mark.parametrize("with_masks", [False, True])
def test_sampled_and_greedy_actions_are_valid(with_masks: bool) -> None:
    policy = make_policy()
    rng = np.random.default_rng(3)
    fixed = [None, {"pattern": 2}, {"start": 1}]
    for seed in range(4):
        for obs in random_states(policy, seed=seed, fixed_heads=fixed[seed % 3]):
            ext = None
            if with_masks:
                ext = obs["action_mask"].numpy().astype(bool).copy()
                n = N
                for b in range(ext.shape[0]):  # drop random choices, keep at least one of each
                    for lo, hi in ((0, n), (n, n + K), (n + K, n + K + P)):
                        valid = np.flatnonzero(ext[b, lo:hi])
                        drop = valid[rng.random(valid.size) < 0.5][: max(0, valid.size - 1)]
                        ext[b, lo + drop] = False
            with th.no_grad():
                for _ in range(5):
                    _check_valid(obs, policy(obs, action_masks=ext)[0], ext)
                _check_valid(obs, policy(obs, deterministic=True, action_masks=ext)[0], ext)
                _check_valid(obs, policy._predict(obs, deterministic=False, action_masks=ext), ext)


def test_entropy_is_the_exact_joint_entropy() -> None:
    policy = make_policy()
    for obs in random_states(policy, seed=4)[:2]:
        with th.no_grad():
            lp = all_joint_log_probs(policy, obs).reshape(obs["corners"].shape[0], -1)
            p = lp.exp()
            assert th.allclose(p.sum(-1), th.ones(len(p)), atol=1e-5)  # a proper joint distribution
            brute = -(p * lp).sum(-1)
            ent = policy.get_distribution(obs).entropy()
        assert th.allclose(ent, brute, atol=1e-4)


def test_fixed_head_is_deterministic_and_free() -> None:
    policy = make_policy()
    obs = random_states(policy, seed=5, fixed_heads={"pattern": 1})[1]
    with th.no_grad():
        dist = policy.get_distribution(obs)
        actions = dist.sample()
        per_head = dist.log_prob_per_head(actions)
    assert (actions[:, 2] == 1).all()
    assert th.equal(per_head[:, 2], th.zeros(len(actions)))
    assert dist.encoding.fixed["pattern"] and not dist.encoding.fixed["start"]
    assert "pattern" not in dist.encoding.cache  # the head's network is not evaluated


def test_masks_leaving_nothing_raise_naming_the_head() -> None:
    policy = make_policy()
    obs = random_states(policy, seed=6)[0]
    ext = obs["action_mask"].numpy().astype(bool).copy()
    ext[:, N : N + K] = False
    with pytest.raises(ValueError, match="head 'start'"):
        policy(obs, action_masks=ext)
    with pytest.raises(ValueError, match="action_masks must have shape"):
        policy(obs, action_masks=ext[:, :-1])


def test_float_buffer_actions_and_log_prob_per_head() -> None:
    policy = make_policy()
    obs = random_states(policy, seed=7)[2]
    with th.no_grad():
        dist = policy.get_distribution(obs)
        a = dist.mode()
        per_head = dist.log_prob_per_head(a.float())
        assert th.allclose(per_head.sum(1), dist.log_prob(a.clone()), atol=1e-6)
        with pytest.raises(ValueError, match="one per head"):
            dist.log_prob(a[:, :2])
