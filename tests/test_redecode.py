"""Segment re-decoding (``refine="redecode"``) and cluster decoding (``decode="clusters"``) with a tiny
untrained model: valid tours, exact costs, never worse than their initial order; the pieces checked
against brute force."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import envs
from rf_sb3.decompose import cluster_orders, kmeans
from rf_sb3.planner import Planner
from rf_sb3.policy_backend import SB3PolicyBackend
from rf_sb3.redecode import SegmentRedecoder, decode_with_forced_visits, path_costs, window_mission
from rf_sb3.solvers import make_problem

TINY = dict(embed_dim=16, n_attention_heads=2, n_layers=2, mode_dim=8)


@pytest.fixture(scope="module", params=[(), ("start", "pattern")], ids=["learned_heads", "solved_heads"])
def backend(request) -> SB3PolicyBackend:
    from rf_sb3 import REINFORCE

    solved = list(request.param)
    env = envs.CoverageRoutingVecEnv(4, n_areas=8, seed=0, solved_heads=solved)
    model = REINFORCE(
        "RouteFormerPolicy", env, baseline="exponential", policy_kwargs=TINY, seed=0, device="cpu"
    )
    return SB3PolicyBackend(model, env_kwargs={"solved_heads": solved})


def test_window_mission_scales_every_cost_by_one_factor() -> None:
    m = envs.make_missions("paper", 12, 1, seed=3)[0]
    areas = np.array([4, 1, 7, 9, 0])
    sub = window_mission(m, areas)
    flat = sub.corners.reshape(-1, 2)
    assert flat.min() == pytest.approx(0.05) and flat.max() == pytest.approx(0.95)
    scale = sub.sweep_width / m.sweep_width
    D_sub = make_problem(sub).D
    D = make_problem(m).D[np.ix_(areas, range(12), areas, range(12))]
    np.testing.assert_allclose(D_sub, D * scale, rtol=1e-9, atol=1e-12)


def test_path_costs_is_the_brute_force_minimum_over_modes() -> None:
    rng = np.random.default_rng(0)
    n, M = 6, 3
    D = rng.random((n, M, n, M))
    inners = np.array([[2, 3, 4], [4, 2, 3], [3, 4, 2]])
    for before_mode, after_mode in ((1, 2), (None, 0), (None, None)):
        got = path_costs(D, 0, before_mode, inners, 5, after_mode)
        for q, inner in enumerate(inners):
            best = np.inf
            bms = range(M) if before_mode is None else [before_mode]
            ams = range(M) if after_mode is None else [after_mode]
            for bm, am, *ms in itertools.product(bms, ams, *[range(M)] * 3):
                seq = [(0, bm), *zip(inner, ms), (5, am)]
                best = min(best, sum(D[i, a, j, b] for (i, a), (j, b) in itertools.pairwise(seq)))
            assert got[q] == pytest.approx(best)


def test_forced_visits_decode_every_free_area_once(backend) -> None:
    subs = envs.make_missions("paper", 6, 3, seed=1) + envs.make_missions("paper", 4, 1, seed=2)
    for n_forced, transforms in ((2, 1), (2, 8), (0, 1)):
        orders = decode_with_forced_visits(backend, subs, n_forced=n_forced, transforms=transforms)
        assert len(orders) == len(subs) * transforms
        for r, order in enumerate(orders):
            n = subs[r // transforms].n_areas
            assert sorted(order.tolist()) == list(range(n_forced, n))


def test_improve_is_never_worse_and_prices_its_tour_exactly(backend) -> None:
    missions = envs.make_missions("paper", 15, 2, seed=4) + envs.make_missions("paper", 5, 1, seed=5)
    initial_orders = [np.random.default_rng(b).permutation(m.n_areas) for b, m in enumerate(missions)]
    redecoder = SegmentRedecoder(backend, window=4, transforms=8)
    results = redecoder.improve(missions, initial_orders, rounds=6, seed=0)
    again = redecoder.improve(missions, initial_orders, rounds=6, seed=0)
    improved = 0
    for m, res, res2 in zip(missions, results, again):
        assert sorted(res.order.tolist()) == list(range(m.n_areas))
        assert res.cost <= res.initial_cost + 1e-12
        improved += res.cost < res.initial_cost - 1e-9
        assert np.array_equal(res.order, res2.order)  # seeded
        p = envs.N_PATTERNS
        plan = envs.make_plan(m, res.order, res.modes // p, res.modes % p)
        assert plan.cost == pytest.approx(res.cost, rel=1e-12)
    assert improved >= 1  # random initial tours of 15 areas are far from any local optimum
    zero = redecoder.improve(missions, initial_orders, rounds=0)
    assert all(np.array_equal(z.order, s) and z.cost == z.initial_cost for z, s in zip(zero, initial_orders))


def test_improve_names_bad_input(backend) -> None:
    m = envs.make_missions("paper", 6, 1, seed=0)[0]
    redecoder = SegmentRedecoder(backend)
    with pytest.raises(ValueError, match="mission 0: the initial order is not a permutation of its 6 areas"):
        redecoder.improve([m], [np.array([0, 1, 2, 3, 4, 4])])
    with pytest.raises(ValueError, match="rounds must be"):
        redecoder.improve([m], [np.arange(6)], rounds=-1)
    with pytest.raises(ValueError, match="window must be"):
        SegmentRedecoder(backend, window=1)
    with pytest.raises(ValueError, match="transforms must be one of"):
        SegmentRedecoder(backend, transforms=3)


def test_kmeans_gives_k_nonempty_deterministic_clusters() -> None:
    pts = np.random.default_rng(0).random((40, 2))
    for k in (1, 3, 7, 40):
        labels = kmeans(pts, k, seed=2)
        assert sorted(set(labels.tolist())) == list(range(k))
        assert np.array_equal(labels, kmeans(pts, k, seed=2))
    with pytest.raises(ValueError, match="k must be in"):
        kmeans(pts, 41)


def test_cluster_orders_are_tours(backend) -> None:
    missions = envs.make_missions("paper", 30, 2, seed=6) + envs.make_missions("paper", 5, 1, seed=7)
    Ds = [make_problem(m).D for m in missions]
    for size in (4, 7):
        for m, order in zip(missions, cluster_orders(backend, missions, Ds, cluster_size=size, transforms=8)):
            assert sorted(order.tolist()) == list(range(m.n_areas))


def test_planner_cluster_decode_and_redecode(backend) -> None:
    planner = Planner(backend=backend)
    missions = envs.make_missions("paper", 40, 1, seed=8) + envs.make_missions("paper", 7, 1, seed=9)
    base = planner.plan(missions, decode="greedy", refine="mode_dp")
    for kwargs in (
        dict(decode="clusters"),
        dict(decode="clusters", refine="redecode", rounds=3),
        dict(decode="greedy", refine="redecode", rounds=3),
        dict(decode="symmetry", starts=2, refine="redecode", rounds=2),
    ):
        plans = planner.plan(missions, **kwargs)
        for m, p, b in zip(missions, plans, base):
            assert sorted(p.order.tolist()) == list(range(m.n_areas))
            assert p.cost == pytest.approx(envs.plan_cost(m, p, "transit"), rel=1e-12)
            if kwargs.get("decode") == "greedy":
                assert p.cost <= b.cost + 1e-12  # the re-decoded greedy tour is never worse
        if kwargs.get("refine") == "redecode":
            assert all(p.info["rounds"] == kwargs["rounds"] for p in plans if "rounds" in p.info)


def test_planner_refuses_bad_combinations(backend) -> None:
    m = envs.make_missions("paper", 6, 1, seed=0)[0]
    planner = Planner(backend=backend)
    with pytest.raises(ValueError, match="rounds= is the number of rounds of refine='redecode'"):
        planner.plan(m, rounds=2)
    with pytest.raises(ValueError, match="starts > 1 needs decode='greedy' or 'symmetry'"):
        planner.plan(m, decode="clusters", starts=2)
    with pytest.raises(ValueError, match="rounds must be a non-negative integer"):
        planner.plan(m, refine="redecode", rounds=1.5)
    with pytest.raises(ValueError, match="refine='redecode' needs a model"):
        Planner(method="two_stage").plan(m, refine="redecode")


def test_best_of_several_clusterings_is_never_worse(backend) -> None:
    from envs.mode_dp import mode_dp
    from rf_sb3.decompose import best_cluster_orders

    missions = envs.make_missions("paper", 30, 2, seed=10)
    Ds = [make_problem(m).D for m in missions]
    one = best_cluster_orders(backend, missions, Ds, cluster_size=6, constructions=1)
    three = best_cluster_orders(backend, missions, Ds, cluster_size=6, constructions=3)
    for D, a, b, m in zip(Ds, one, three, missions):
        assert sorted(b.tolist()) == list(range(m.n_areas))
        assert mode_dp(D, b)[0] <= mode_dp(D, a)[0] + 1e-12
    with pytest.raises(ValueError, match="constructions must be a positive integer"):
        best_cluster_orders(backend, missions, Ds, constructions=0)


def test_triangles_beside_squares_are_re_decoded_on_their_real_corners(backend) -> None:
    squares = envs.make_missions("paper", 14, 1, seed=11)[0]
    polygons = [c[:3] if i % 3 == 0 else c for i, c in enumerate(squares.corners)]  # every third a triangle
    mission = envs.Mission.from_polygons(polygons)
    assert mission.padded
    sub = window_mission(mission, np.array([0, 1, 2, 3]))
    assert sub.corner_counts.tolist() == [3, 4, 4, 3]
    res = SegmentRedecoder(backend, window=4).improve([mission], [np.arange(14)], rounds=4)[0]
    p = envs.N_PATTERNS
    plan = envs.make_plan(mission, res.order, res.modes // p, res.modes % p)  # refuses a padded corner
    assert plan.cost == pytest.approx(res.cost, rel=1e-12) and res.cost <= res.initial_cost + 1e-12
    planned = Planner(backend=backend).plan(mission, decode="clusters", refine="redecode", rounds=2)
    assert planned.cost == pytest.approx(envs.plan_cost(mission, planned), rel=1e-12)


def test_fast_rounds_follow_the_size_and_bad_rounds_are_named():
    from rf_sb3.redecode import check_rounds, fast_rounds, rounds_for

    assert [fast_rounds(n) for n in (10, 50, 51, 100, 200)] == [2, 2, 3, 4, 8]
    assert (
        rounds_for(100, "fast", 18) == 4 and rounds_for(100, None, 18) == 50 and rounds_for(100, 3, 18) == 3
    )
    for bad in (-1, 1.5, True, "slow"):
        with pytest.raises(ValueError, match="non-negative integer, 'fast' or None"):
            check_rounds(bad)


def test_planner_takes_fast_rounds():
    from rf_sb3 import Planner

    m = envs.make_missions("paper", 30, 1, seed=11)[0]
    plan = Planner.load().plan(m, decode="two_stage", refine="redecode", rounds="fast")
    start = Planner(method="two_stage").plan(m)
    assert plan.cost <= start.cost + 1e-12  # never worse than the tour it re-decodes
    assert plan.info.get("rounds", 0) <= 2  # fast_rounds(30) (absent when nothing improved)
