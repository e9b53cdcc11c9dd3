"""The area head's distance- and size-aware bias (``policy_kwargs["distance_bias"]``): off is the
default policy exactly; on, the logits move by the bias computed here independently; fixed or
learned, it trains, saves, loads and warm-starts."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch as th

import envs
from rf_sb3.policy import EpisodePlayer, RouteFormerPolicy
from rf_sb3.policy.distance_bias import DistanceBiasedAreaDecoder
from rf_sb3.policy.observation import action_space, observation_space
from rf_sb3.policy.state import DecodeState

TINY = dict(embed_dim=16, n_attention_heads=2, n_layers=2, mode_dim=8)
N = 7


def _policy(**kwargs) -> RouteFormerPolicy:
    th.manual_seed(0)
    return RouteFormerPolicy(observation_space(N), action_space(N), lambda _: 1e-3, **TINY, **kwargs)


def test_off_by_default_and_zero_is_the_default_decoder() -> None:
    plain, zero = _policy(), _policy(distance_bias=0.0)
    assert type(plain.decoders["area"]) is type(zero.decoders["area"])
    assert not isinstance(plain.decoders["area"], DistanceBiasedAreaDecoder)
    assert list(plain.state_dict()) == list(zero.state_dict())


def test_logits_move_by_minus_alpha_log2_n_times_the_shortest_leg() -> None:
    missions = envs.make_missions("paper", N, 2, seed=1) + envs.make_missions("paper", 5, 1, seed=2)
    plain, biased = _policy(), _policy(distance_bias=1.5)
    biased.load_state_dict(plain.state_dict())  # same weights: the bias is the only difference
    player = EpisodePlayer(plain)
    obs = player.observe(missions)
    with th.no_grad():
        enc_p, enc_b = plain.encode(obs), biased.encode(obs)
        state = DecodeState.from_obs(obs)
        first = plain.decode_step(enc_p, state).get_actions(deterministic=True)
        before = biased.decoders["area"].logits(enc_b, state, ()) - plain.decoders["area"].logits(
            enc_p, state, ()
        )
        assert th.allclose(before, th.zeros_like(before))  # no bias before the first visit
        state = state.advance(enc_p.mission, first)
        got = biased.decoders["area"].logits(enc_b, state, ()) - plain.decoders["area"].logits(
            enc_p, state, ()
        )
    for b, m in enumerate(missions):
        cur = state.current[b].numpy().astype(np.float64)
        for j in range(m.n_areas):
            leg = min(np.linalg.norm(c - cur) for c in m.polygon(j))
            assert float(got[b, j]) == pytest.approx(-1.5 * np.log2(m.n_areas) * leg, rel=1e-4, abs=1e-5)


@pytest.mark.parametrize("learned", [False, True])
def test_trains_saves_loads_and_warm_starts(learned: bool, tmp_path: Path) -> None:
    from rf_sb3.algos.imitation import Imitation

    env = envs.CoverageRoutingVecEnv(8, n_areas=N, seed=0)
    kwargs = {**TINY, "distance_bias": 0.5, "learn_distance_bias": learned}
    model = Imitation("RouteFormerPolicy", env, policy_kwargs=kwargs, n_workers=0, eval_freq=0,
                      val_missions=0, seed=0, device="cpu")  # fmt: skip
    alpha0 = model.policy.decoders["area"].distance_alpha.detach().item()
    model.learn(8 * N * 3)
    alpha = model.policy.decoders["area"].distance_alpha.detach().item()
    assert (alpha != alpha0) == learned  # a learned alpha moves, a fixed one does not
    model.save(tmp_path / "m.zip")
    back = Imitation.load(tmp_path / "m.zip", device="cpu")
    assert back.policy.decoders["area"].distance_alpha.detach().item() == pytest.approx(alpha)
    plans = EpisodePlayer(back.policy).greedy(envs.make_missions("paper", N, 2, seed=3))
    assert plans[0].actions.shape[1] == N
    # the plain tiny model starts a biased one (a learned alpha keeps its initial value)
    plain = Imitation("RouteFormerPolicy", env, policy_kwargs=TINY, n_workers=0, eval_freq=0, val_missions=0,
                      seed=1, device="cpu")  # fmt: skip
    plain.save(tmp_path / "plain.zip")
    warm = Imitation("RouteFormerPolicy", env, policy_kwargs=kwargs, n_workers=0, eval_freq=0, val_missions=0,
                     seed=2, device="cpu", init_from=tmp_path / "plain.zip")  # fmt: skip
    assert th.equal(warm.policy.decoders["area"].W_Q1.weight, plain.policy.decoders["area"].W_Q1.weight)
    assert warm.policy.decoders["area"].distance_alpha.detach().item() == pytest.approx(0.5)


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"distance_bias": "big"}, "distance_bias must be a number"),
    ({"distance_bias": float("nan")}, "distance_bias must be finite"),
    ({"learn_distance_bias": True}, "learn_distance_bias needs a nonzero distance_bias"),
])  # fmt: skip
def test_bad_options_are_named(kwargs, message) -> None:
    with pytest.raises(ValueError, match=message):
        _policy(**kwargs)
