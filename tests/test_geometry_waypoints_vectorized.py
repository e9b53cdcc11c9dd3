"""The vectorized ``coverage_waypoints`` gives the per-point loop's path bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from envs import REGIMES, coverage_waypoints, make_corners
from envs.geometry import _EPS, SPIRAL, _clip_line, _lane_counts, _spiral_rings


def loop_waypoints(polygon: np.ndarray, corner: int, pattern: int, sweep_width: float) -> np.ndarray:
    """The path built point by point (the implementation before vectorization)."""
    k_corners = polygon.shape[0]
    start = polygon[corner]
    center = polygon.mean(axis=0)
    if pattern == SPIRAL:
        rings = int(_spiral_rings(polygon, sweep_width))
        pts = [start]
        order = [(corner + q) % k_corners for q in range(k_corners)]
        for r in range(rings):
            s = 1.0 - r / rings
            ring = center + s * (polygon - center)
            pts.extend(ring[order] if r > 0 else ring[order][1:])
        pts.append(center)
        return np.asarray(pts)
    axis = 0 if pattern == 0 else 1
    other = 1 - axis
    m = int(_lane_counts(polygon, axis, sweep_width))
    lo_ext, hi_ext = polygon[:, axis].min(), polygon[:, axis].max()
    pos = lo_ext + (np.arange(m) + 0.5) * (hi_ext - lo_ext) / m
    lo, hi = _clip_line(polygon, axis, pos)
    if start[axis] > center[axis] + _EPS:
        pos, lo, hi = pos[::-1], lo[::-1], hi[::-1]
    up = start[other] <= center[other] + _EPS
    pts = [start]
    for i in range(m):
        a, b = (lo[i], hi[i]) if up else (hi[i], lo[i])
        for v in (a, b):
            q = np.empty(2)
            q[axis], q[other] = pos[i], v
            pts.append(q)
        up = not up
    return np.asarray(pts)


@pytest.mark.parametrize("regime", REGIMES)
@pytest.mark.parametrize("sweep_width", [0.01, 0.05, 1.0])
def test_vectorized_waypoints_equal_loop(regime: str, sweep_width: float) -> None:
    corners = make_corners(regime, 6, 2, np.random.default_rng(3)).reshape(-1, 4, 2)
    for poly in corners:
        for k in range(4):
            for z in range(3):
                got = coverage_waypoints(poly, k, z, sweep_width)
                np.testing.assert_array_equal(got, loop_waypoints(poly, k, z, sweep_width))


def test_vectorized_waypoints_hand_square() -> None:
    # one lane each way and one spiral ring (sweep wider than the square): start, lane ends / ring, center
    sq = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]) * 0.1
    np.testing.assert_allclose(coverage_waypoints(sq, 0, 0, 1.0), [[0, 0], [0.05, 0], [0.05, 0.1]])
    np.testing.assert_allclose(
        coverage_waypoints(sq, 1, 2, 1.0), [[0.1, 0], [0.1, 0.1], [0, 0.1], [0, 0], [0.05, 0.05]]
    )


@pytest.mark.parametrize("regime", REGIMES)
def test_plan_waypoints_equal_per_area_paths(regime: str) -> None:
    from envs import make_missions, make_plan

    rng = np.random.default_rng(7)
    for mission in make_missions(regime, 9, 3, seed=5):
        for patterns in (rng.integers(0, 3, 9), np.full(9, 2), np.zeros(9, int), np.ones(9, int)):
            order, corners = rng.permutation(9), rng.integers(0, 4, 9)
            plan = make_plan(mission, order, corners, patterns)
            parts = [
                loop_waypoints(mission.corners[i], int(k), int(z), mission.sweep_width)
                for i, k, z in zip(order, corners, patterns)
            ]
            expected = np.concatenate([*parts, parts[0][:1]], axis=0)
            np.testing.assert_array_equal(plan.waypoints(mission), expected)


def test_plans_waypoints_equal_each_plans_waypoints() -> None:
    from envs import make_missions, make_plan, plans_waypoints

    rng = np.random.default_rng(11)
    missions = make_missions("paper", 7, 2, seed=1) + make_missions("dense", 4, 2, seed=2)
    plans = [
        make_plan(m, rng.permutation(m.n_areas), rng.integers(0, 4, m.n_areas), rng.integers(0, 3, m.n_areas))
        for m in missions
    ]
    got = plans_waypoints(missions, plans)
    assert len(got) == len(plans)
    for path, plan, mission in zip(got, plans, missions):
        np.testing.assert_array_equal(path, plan.waypoints(mission))
    with pytest.raises(ValueError, match="plans for"):
        plans_waypoints(missions[:1], plans)
