"""The area head's local candidate view (``policy_kwargs["candidate_areas"]``): the selection
agrees with a sort; a view that holds every area is the plain policy exactly; a narrow one only
ever chooses among the ``k`` areas nearest to the drone (checked from the mission's own geometry);
it trains, saves as a weights-only file and loads; bad values are named."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch as th

import envs
from rf_sb3.policy import EpisodePlayer, RouteFormerPolicy
from rf_sb3.policy.candidate_view import CandidateAreaDecoder, nearest_candidates
from rf_sb3.policy.observation import action_space, observation_space

TINY = dict(embed_dim=16, n_attention_heads=2, n_layers=2, mode_dim=8)
N = 8


def _policy(**kwargs) -> RouteFormerPolicy:
    th.manual_seed(0)
    return RouteFormerPolicy(observation_space(N), action_space(N), lambda _: 1e-3, **TINY, **kwargs)


def test_nearest_candidates_agree_with_a_sort() -> None:
    rng = np.random.default_rng(0)
    legs = rng.random((50, 12))
    valid = rng.random((50, 12)) < 0.6
    for k in (1, 3, 5, 12, 20):
        got = nearest_candidates(th.as_tensor(valid), th.as_tensor(legs), k).numpy()
        for b in range(50):
            idx = np.flatnonzero(valid[b])
            keep = idx[np.argsort(legs[b, idx])[:k]]
            want = np.zeros(12, dtype=bool)
            want[keep] = True
            assert np.array_equal(got[b], want), (k, b)


def test_a_view_of_every_area_is_the_plain_policy() -> None:
    missions = envs.make_missions("paper", N, 3, seed=1) + envs.make_missions("paper", 5, 2, seed=2)
    plain, viewed = _policy(), _policy(candidate_areas=N - 1)
    viewed.load_state_dict(plain.state_dict())
    assert isinstance(viewed.decoders["area"], CandidateAreaDecoder)
    a, b = EpisodePlayer(plain).greedy(missions), EpisodePlayer(viewed).greedy(missions)
    for x, y in zip(a, b):
        assert th.equal(x.actions, y.actions)
        assert th.allclose(x.step_log_probs, y.step_log_probs, atol=1e-5)


@pytest.mark.parametrize("k", [1, 2])
def test_a_narrow_view_only_chooses_among_the_k_nearest(k: int) -> None:
    missions = envs.make_missions("paper", N, 6, seed=3) * 4
    player = EpisodePlayer(_policy(candidate_areas=k))
    exits = player.observe(missions)["exits"].numpy().astype(np.float64)  # (B, N, K, P, 2)
    acts = th.cat([ep.actions for ep in player.sample(missions, generator_seed=5)]).numpy()
    for b, m in enumerate(missions):
        seen = {int(acts[b, 0, 0])}
        for t in range(1, m.n_areas):
            here = exits[(b, *acts[b, t - 1])]
            left = [j for j in range(m.n_areas) if j not in seen]
            legs = {j: min(np.linalg.norm(c - here) for c in m.polygon(j)) for j in left}
            kth = sorted(legs.values())[min(k, len(left)) - 1]
            chosen = int(acts[b, t, 0])
            assert chosen in legs and legs[chosen] <= kth + 1e-6, (b, t)
            seen.add(chosen)


def test_trains_saves_weights_only_and_loads(tmp_path: Path) -> None:
    from rf_sb3.algos.imitation import Imitation
    from rf_sb3.models.loading import load_model
    from rf_sb3.models.weights import export_checkpoint

    env = envs.CoverageRoutingVecEnv(8, n_areas=N, seed=0)
    kwargs = {**TINY, "candidate_areas": 3, "distance_bias": 0.5}
    model = Imitation("RouteFormerPolicy", env, policy_kwargs=kwargs, n_workers=0, eval_freq=0,
                      val_missions=0, seed=0, device="cpu")  # fmt: skip
    before = model.policy.decoders["area"].W_Q1.weight.detach().clone()
    model.learn(8 * N * 2)
    assert not th.equal(before, model.policy.decoders["area"].W_Q1.weight)  # gradients reach it
    model.save(tmp_path / "m.zip")
    export_checkpoint(tmp_path / "m.zip", tmp_path / "w.zip", trusted=True)
    back = load_model(tmp_path / "w.zip")
    area = back.policy.decoders["area"]
    assert isinstance(area, CandidateAreaDecoder) and area.candidates == 3
    missions = envs.make_missions("paper", N, 2, seed=4)
    want = EpisodePlayer(model.policy).greedy(missions)
    got = EpisodePlayer(back.policy).greedy(missions)
    assert all(th.equal(x.actions, y.actions) for x, y in zip(want, got))


@pytest.mark.parametrize("bad", [0, -2, 2.5, True, "5"])
def test_bad_candidate_areas_are_named(bad) -> None:
    with pytest.raises(ValueError, match="candidate_areas must be None or a positive integer"):
        _policy(candidate_areas=bad)
