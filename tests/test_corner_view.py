"""Areas with more corners than a model reads: the corner view (envs.corner_view) and the learned
planner on triangles, hexagons, octagons and rectangles together."""

from __future__ import annotations

import numpy as np
import pytest
from test_mixed_shapes import reference_cost

from envs import Mission, make_missions, plan_cost
from envs.corner_view import corner_view, spread_corners
from envs.geometry import signed_areas
from rf_sb3.planner import Planner


def regular(cx: float, cy: float, r: float, k: int, turn: float = 0.0) -> np.ndarray:
    a = turn + 2 * np.pi * np.arange(k) / k
    return np.stack([cx + r * np.cos(a), cy + r * np.sin(a)], axis=1)


def mixed_mission(n_side: int = 4, seed: int = 0) -> Mission:
    """``n_side``² areas on a jittered grid: triangles, rectangles, hexagons and octagons."""
    rng = np.random.default_rng(seed)
    polys = []
    step = 1.0 / n_side
    for i in range(n_side):
        for j in range(n_side):
            cx, cy = (i + 0.5) * step, (j + 0.5) * step
            cx, cy = cx + rng.uniform(-0.1, 0.1) * step, cy + rng.uniform(-0.1, 0.1) * step
            r = step * rng.uniform(0.2, 0.35)
            k = (3, 4, 6, 8)[(i + j) % 4]
            if k == 4:
                polys.append(
                    np.array([[cx - r, cy - r], [cx + r, cy - r], [cx + r, cy + r], [cx - r, cy + r]])
                )
            else:
                polys.append(regular(cx, cy, r, k, turn=rng.uniform(0, np.pi)))
    return Mission.from_polygons(polys)


def test_spread_corners_keeps_small_areas_and_spreads_large_ones():
    assert spread_corners(regular(0, 0, 1, 3), 4).tolist() == [0, 1, 2]
    assert spread_corners(regular(0, 0, 1, 4), 4).tolist() == [0, 1, 2, 3]
    octagon = regular(0, 0, 1, 8)
    taken = spread_corners(octagon, 4)
    assert len(set(taken.tolist())) == 4 and np.all(np.diff(taken) > 0)
    # spread over the outline: every corner of the octagon is next to (or is) a chosen one
    gaps = np.diff(np.r_[taken, taken[0] + 8])
    assert gaps.max() <= 3


def test_corner_view_reads_real_corners_in_order():
    m = mixed_mission()
    view, index = corner_view(m, 4)
    assert view.n_areas == m.n_areas and view.n_corners == 4
    counts = m.corner_counts
    assert view.corner_counts.tolist() == np.minimum(counts, 4).tolist()
    for i in range(m.n_areas):
        real = m.polygon(i)
        np.testing.assert_array_equal(view.corners[i], m.corners[i, index[i]])
        assert np.all(index[i] < counts[i])
        seen = view.polygon(i)
        assert signed_areas(seen) > 0  # counter-clockwise, convex part of the area
        if counts[i] <= 4:
            np.testing.assert_array_equal(seen, real)
    # a mission within k corners is its own view
    quads = make_missions("paper", 5, 1, seed=0)[0]
    same, idx = corner_view(quads, 4)
    assert same is quads and idx.tolist() == [[0, 1, 2, 3]] * 5
    with pytest.raises(ValueError, match="k >= 3"):
        corner_view(m, 2)


@pytest.fixture(scope="module")
def planner() -> Planner:
    return Planner.load()


def test_shipped_model_plans_hexagons_and_octagons_with_every_corner(planner):
    """The K = 4 model plans areas of 3, 4, 6 and 8 corners; the modes are solved over every real
    corner (entries beyond the 4 it read are used), and the cost is the independent one."""
    used_beyond = False
    for seed in range(3):
        m = mixed_mission(seed=seed)
        for options in ({}, {"decode": "symmetry", "starts": 2}):
            plan = planner.plan(m, **options)
            assert sorted(plan.order.tolist()) == list(range(m.n_areas))
            assert np.all(plan.corners < m.corner_counts[plan.order])
            ref = reference_cost(m, plan.order, plan.corners, plan.patterns, "transit")
            assert plan.cost == pytest.approx(ref, rel=1e-9)
            assert plan_cost(m, plan) == pytest.approx(ref, rel=1e-9)
            used_beyond |= bool(np.any(plan.corners >= 4))
    assert used_beyond


def test_learned_plan_on_mixed_shapes_is_close_to_the_solver(planner):
    m = mixed_mission(n_side=4, seed=5)
    learned = planner.plan(m, decode="symmetry", starts=4, refine="mode_dp")
    solver = Planner(method="local_search", seed=0).plan(m)
    assert learned.cost <= 1.10 * solver.cost  # measured: a few percent above local_search


def test_entries_of_a_model_without_solved_heads_map_back_to_real_corners():
    """A model that decides entry corners itself: its choice among the 4 corners it read is the
    real corner those 4 came from."""
    from envs.vec_env import CoverageRoutingVecEnv
    from rf_sb3.algos.reinforce import REINFORCE
    from rf_sb3.policy_backend import SB3PolicyBackend

    env = CoverageRoutingVecEnv(4, n_areas=16, seed=0)
    model = REINFORCE(
        "RouteFormerPolicy",
        env,
        baseline="none",
        policy_kwargs={"n_layers": 1, "embed_dim": 16, "n_attention_heads": 2},
        seed=0,
    )
    backend = SB3PolicyBackend(model)
    m = mixed_mission(seed=1)
    (greedy,) = backend.rollout([m], deterministic=True)
    _, index = corner_view(m, 4)
    view_choice = greedy.corners  # real indices
    assert greedy.cost is None  # the episode priced the view, not the mission
    assert all(int(k) in index[int(i)].tolist() for i, k in zip(greedy.order, view_choice))
    plan = Planner(backend=backend).plan(m)
    ref = reference_cost(m, plan.order, plan.corners, plan.patterns, "transit")
    assert plan.cost == pytest.approx(ref, rel=1e-9)
