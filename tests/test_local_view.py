"""Local-view decoding (``rf_sb3.local_view``, ``Planner.plan(decode="local_view")``) and its
imitation labels (``rf_sb3.algos.local_view_labels``, ``Imitation(local_view=True)``)."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

import envs
from envs import Mission
from envs.mode_dp import mode_dp
from envs.vec_env import CoverageRoutingVecEnv
from rf_sb3 import Planner, symmetry
from rf_sb3.algos.imitation import Imitation
from rf_sb3.algos.labels import SolverLabels
from rf_sb3.algos.local_view_labels import view_samples
from rf_sb3.local_view import LocalViewDecoder, view_areas
from rf_sb3.policy.state import DecodeState
from rf_sb3.solvers import make_problem

POLICY_KWARGS = {"n_layers": 1, "embed_dim": 16, "n_attention_heads": 2, "mode_dim": 8}


@pytest.fixture(scope="module")
def backend():
    return Planner.load().backend


def nearest(centres: np.ndarray, current: int, unvisited: np.ndarray, k: int) -> set[int]:
    d = np.linalg.norm(centres[unvisited] - centres[current], axis=1)
    return {int(a) for a in unvisited[np.argsort(d, kind="stable")[:k]]}


def test_a_view_is_start_current_and_the_nearest_unvisited():
    m = envs.make_missions("paper", 15, 1, seed=4)[0]
    unvisited = np.array([1, 2, 4, 6, 7, 8, 9, 11, 13, 14])
    got = view_areas(m.centers, 5, 3, unvisited, 4)
    assert list(got[:2]) == [5, 3] and len(got) == 6
    assert set(got[2:]) == nearest(m.centers, 3, unvisited, 4)
    d = np.linalg.norm(m.centers[got[2:]] - m.centers[3], axis=1)
    assert np.all(np.diff(d) >= 0)  # nearest first
    first = view_areas(m.centers, 5, 5, unvisited, 20)  # the first step: no separate current area
    assert first[0] == 5 and sorted(first[1:]) == sorted(unvisited)


def test_every_step_of_the_tour_picks_within_its_view(backend):
    m = envs.make_missions("paper", 14, 1, seed=9)[0]
    k = 3
    order = LocalViewDecoder(backend, view_areas=k).orders([m])[0]
    assert sorted(order) == list(range(14)) and order[0] == 0
    for t in range(1, 14 - k - 1):  # until the last view, which holds every unvisited area
        unvisited = order[t + 1 :]
        assert int(order[t + 1]) in nearest(m.centers, int(order[t]), unvisited, k), t


def test_a_view_holding_the_whole_mission_is_the_models_own_tour(backend):
    # a mission already spanning [0.05, 0.95]^2: the view's scaling is the identity, so the
    # decode is one model tour with area 0 forced first
    m = envs.make_missions("paper", 12, 1, seed=2)[0]
    flat = m.corners.reshape(-1, 2)
    lo, hi = flat.min(0), flat.max(0)
    scale = 0.9 / (hi - lo).max()
    m = Mission((m.corners - lo) * scale + 0.05, sweep_width=m.sweep_width * scale)
    order = LocalViewDecoder(backend, view_areas=18).orders([m])[0]
    assert order[0] == 0
    assert np.array_equal(order[1:], backend.forced_orders([m], 1)[0])


def test_next_areas_is_the_first_free_visit_of_forced_orders(backend):
    subs = envs.make_missions("paper", 10, 5, seed=3)
    assert np.array_equal(backend.next_areas(subs, 2), [o[0] for o in backend.forced_orders(subs, 2)])
    with pytest.raises(ValueError, match="mission 0 has 2 areas"):
        backend.next_areas(envs.make_missions("paper", 2, 1, seed=3), 2)


def test_first_areas_are_checked(backend):
    m = envs.make_missions("paper", 6, 2, seed=3)
    assert [o[0] for o in LocalViewDecoder(backend).orders(m, first_areas=[4, 1])] == [4, 1]
    with pytest.raises(ValueError, match="mission 1: first area 6"):
        LocalViewDecoder(backend).orders(m, first_areas=[0, 6])
    with pytest.raises(ValueError, match="view_areas must be an integer >= 1"):
        LocalViewDecoder(backend, view_areas=0)


def test_the_planner_decodes_large_missions_with_local_views():
    planner = Planner.load()
    missions = envs.make_missions("paper", 45, 2, seed=6) + envs.make_missions("paper", 7, 1, seed=6)
    plans = planner.plan(missions, decode="local_view")
    for m, p in zip(missions, plans):
        assert sorted(p.order) == list(range(m.n_areas)) and p.info["decode"] == "local_view"
        cost, _ = mode_dp(make_problem(m, "transit").D, p.order)
        assert p.cost == pytest.approx(cost, rel=1e-9)  # the exact modes of its order
    assert planner.backend._players == {} or max(planner.backend._players) <= 20  # views, never n = 45


def test_view_samples_teach_the_experts_next_visits():
    source = SolverLabels(n_areas=16, batch_size=3, seed=1)
    labels = source.batch_at(0)
    got = view_samples(labels, 0.01, view=5, views=4, steps=3, rng=np.random.default_rng(0))
    assert 0 < len(got) <= 12 and got.actions.shape == (len(got), 5, 3)
    assert (got.actions[:, :2, 0] == [0, 1]).all() and got.live[:, :2].all()
    assert not got.labelled[:, :2].any() and got.labelled[:, 2].all()  # every kept view labels a step
    missions = labels.missions(0.01)
    # rebuild each sample from its tour: its areas, scaled, and the expert's next visits in it
    rng = np.random.default_rng(0)
    i = 0
    for r, m in enumerate(missions):
        order = labels.order[r]
        for t in np.sort(rng.choice(np.arange(1, 15), size=4, replace=False)):
            areas = view_areas(m.centers, int(order[0]), int(order[t]), order[t + 1 :], 5)
            if int(order[t + 1]) not in areas[2:]:
                continue
            sub, acts, lab = got.missions[i], got.actions[i], got.labelled[i]
            assert sub.n_areas == len(areas)
            nxt = areas[acts[lab][:, 0]]
            assert np.array_equal(nxt, order[t + 1 : t + 1 + len(nxt)])  # the expert's own next visits
            assert np.array_equal(acts[lab][:, 1], labels.entry[r, t + 1 : t + 1 + len(nxt)])
            i += 1
    assert i == len(got)
    plain = view_samples(labels, 0.01, 5, 4, 3, np.random.default_rng(0), expert_modes=False)
    assert (plain.actions[..., 1:] == 0).all()
    with pytest.raises(ValueError, match="views and steps must be >= 1"):
        view_samples(labels, 0.01, 5, 0, 3, np.random.default_rng(0))


def make_algo(**kwargs) -> Imitation:
    env = CoverageRoutingVecEnv(3, n_areas=8, max_areas=8, seed=0, solved_heads=("start", "pattern"))
    return Imitation("RouteFormerPolicy", env, n_workers=0, eval_freq=0, policy_kwargs=POLICY_KWARGS,
                     seed=3, device="cpu", local_view=True, **kwargs)  # fmt: skip


def test_local_view_imitation_scores_views_as_the_decoder_decides_them():
    algo = make_algo(mission_sizes=[12], val_missions=2)
    labels = algo._next_labels()
    samples = view_samples(labels, 0.01, algo.view_areas, 4, 2, np.random.default_rng(1), expert_modes=False)
    algo.policy.set_training_mode(False)
    with th.no_grad():
        step_lp = algo.teacher_forced_views(samples)
        obs = algo.player.observe(samples.missions)
        enc = algo.policy.encode(obs)
        state = DecodeState.from_obs(obs)
        actions = th.as_tensor(samples.actions)
        for t in range(2 + 1):  # the sequential decoder's log-probability of each given step
            if t >= 2:
                lp = algo.policy.decode_step(enc, state).log_prob(actions[:, t])
                live = th.as_tensor(samples.live[:, t])
                assert th.allclose(step_lp[:, t][live], lp[live], atol=1e-5)
            state = state.advance(enc.mission, actions[:, t], check=False)


def test_local_view_imitation_learns_missions_larger_than_its_policy():
    algo = make_algo(mission_sizes=[12, 16], val_missions=4, views_per_mission=4, view_steps=2)
    assert sorted(m.n_areas for m in algo.val_missions) == [12, 12, 16, 16]
    labels = algo._next_labels()
    fixed = view_samples(labels, 0.01, algo.view_areas, 4, 2, np.random.default_rng(1), expert_modes=False)
    lab = th.as_tensor(fixed.labelled)

    def nll() -> float:
        with th.no_grad():
            return float(-(algo.teacher_forced_views(fixed) * lab).sum() / lab.sum())

    before = nll()
    algo.learn(3 * 4 * 2 * 25)  # about 24 decisions an update
    assert algo._n_updates >= 20
    assert nll() < before  # the expert's next visits became likelier
    costs = algo.greedy_costs(algo.val_missions)
    assert costs.shape == (4,) and np.isfinite(costs).all()
    with pytest.raises(ValueError, match="mission_sizes: 16 areas exceed"):
        Imitation("RouteFormerPolicy", CoverageRoutingVecEnv(3, n_areas=8, max_areas=8, seed=0),
                  mission_sizes=[16], n_workers=0, eval_freq=0, policy_kwargs=POLICY_KWARGS, device="cpu")  # fmt: skip
    with pytest.raises(ValueError, match="view_steps must be an integer >= 1"):
        make_algo(view_steps=0)


def test_the_zoo_config_builds_a_local_view_model():
    from rf_sb3.train_config import build_model, load_config

    config = load_config("zoo_configs/imitation_local_view.yml")
    tiny = {**config, "n_envs": 2, "n_workers": 0, "val_missions": 0, "policy_kwargs": POLICY_KWARGS}
    tiny["mission_sizes"] = [10, 30]  # larger than the env's max_areas: the policy sees views only
    model, _ = build_model("imitation", tiny, {"n_areas": 8, "max_areas": 8})
    assert isinstance(model, Imitation) and model.local_view and model.view_areas == 6
    assert (model.views_per_mission, model.view_steps) == (16, 4)


def test_the_symmetric_local_view_keeps_the_cheapest_of_eight_tours():
    planner = Planner.load()
    missions = envs.make_missions("paper", 30, 2, seed=8)
    one = planner.plan(missions, decode="local_view")
    eight = planner.plan(missions, decode="local_view_symmetry")
    for m, a, b in zip(missions, one, eight):
        assert b.cost <= a.cost + 1e-12  # the identity's tour is one of the eight
        assert b.info["candidates"] == 8 and b.info["transform"] in symmetry.TRANSFORMS
        seen = symmetry.transform_mission(m, b.info["transform"])
        order = LocalViewDecoder(planner.backend).orders([seen])[0]
        assert np.array_equal(order, b.order)  # the winning symmetry's tour, area indices kept
