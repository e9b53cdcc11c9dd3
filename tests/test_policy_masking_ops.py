"""Masks applied with ``where`` give the same values and gradients as ``masked_fill`` (the maths
is unchanged), and equal-size batches decode the known number of steps."""

from __future__ import annotations

import torch as th

from envs import make_missions
from rf_sb3.policy import EpisodePlayer, RouteFormerPolicy
from rf_sb3.policy.attention_ops import _dot, attention
from rf_sb3.policy.observation import action_space, observation_space
from rf_sb3.policy.state import DecodeState

th.set_num_threads(1)
SMALL = {"embed_dim": 32, "n_layers": 2, "n_attention_heads": 4, "mode_dim": 16}


def test_attention_equals_masked_fill_reference_with_gradients() -> None:
    g = th.Generator().manual_seed(0)
    q = th.randn(3, 4, 8, generator=g, requires_grad=True)
    k = th.randn(3, 4, 6, 8, generator=g, requires_grad=True)
    v = th.randn(3, 4, 6, 8, generator=g, requires_grad=True)
    mask = th.rand(3, 1, 6, generator=g) > 0.4
    mask[1] = False  # a row without any valid key (a finished mission)
    got = attention(q, k, v, mask)
    ref_attn = th.softmax(_dot(k, q).masked_fill(~mask, -1e9), dim=-1)
    ref = (ref_attn.unsqueeze(-1) * v).sum(-2)
    assert th.equal(got, ref)
    w = th.randn(got.shape, generator=g)
    grads = th.autograd.grad((got * w).sum(), (q, k, v))
    ref_grads = th.autograd.grad((ref * w).sum(), (q, k, v))
    for a, b in zip(grads, ref_grads):
        assert th.equal(a, b)


def test_head_log_probs_equal_masked_fill_reference_with_gradients() -> None:
    th.manual_seed(0)
    policy = RouteFormerPolicy(observation_space(6), action_space(6), lambda _: 1e-3, **SMALL)
    player = EpisodePlayer(policy)
    missions = make_missions("paper", 6, 3, seed=4)
    obs = player.observe(missions)
    th.manual_seed(1)
    ep = player.play(obs)  # sampled, with gradients
    enc = policy.encode(obs)
    state = DecodeState.from_obs(obs)
    # two steps in, so some areas are masked
    for t in range(2):
        state = state.advance(enc.mission, ep.actions[:, t])
    dist = policy.decode_step(enc, state, allow_empty=True)
    params = [p for p in policy.parameters() if p.requires_grad]
    a = ep.actions[:, 2]
    prefixes = ((), (a[:, 0],), (a[:, 0], a[:, 1]))
    for h, prefix in enumerate(prefixes):
        got = dist.head_log_probs(h, prefix)
        logits = dist.decoders[h].logits(enc, state, prefix)
        ref = th.log_softmax(logits.masked_fill(~dist.head_mask(h, prefix), -1e9), dim=-1)
        assert th.equal(got, ref)
        pick = a[:, h : h + 1]
        g1 = th.autograd.grad(got.gather(-1, pick).sum(), params, retain_graph=True, allow_unused=True)
        g2 = th.autograd.grad(ref.gather(-1, pick).sum(), params, retain_graph=True, allow_unused=True)
        for x, y in zip(g1, g2):
            assert (x is None and y is None) or th.equal(x, y)


def test_equal_size_batch_decodes_exactly_n_steps() -> None:
    th.manual_seed(0)
    policy = RouteFormerPolicy(observation_space(8), action_space(8), lambda _: 1e-3, **SMALL)
    player = EpisodePlayer(policy)
    for missions in (make_missions("paper", 8, 3, seed=1), make_missions("paper", 5, 3, seed=1)):
        with th.no_grad():
            ep = player.play(missions, deterministic=True)
        n = missions[0].n_areas
        assert ep.actions.shape[1] == n and bool(ep.live.all())
        for row in range(3):  # every area exactly once
            assert sorted(ep.actions[row, :, 0].tolist()) == list(range(n))
