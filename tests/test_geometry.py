"""Pattern geometry: exits and lengths vs hand-computed squares, waypoints, batch invariance."""

from __future__ import annotations

import numpy as np
import pytest

from envs import REGIMES, coverage_waypoints, make_corners, mode_points
from envs.geometry import LAWNMOWER_H, LAWNMOWER_V, SPIRAL, exits_and_lengths

W = 0.01


def square(x0: float, y0: float, side: float) -> np.ndarray:
    return np.array([[x0, y0], [x0 + side, y0], [x0 + side, y0 + side], [x0, y0 + side]])


def path_length(points: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())


# side, lanes m = ceil(side / w): 0.035 -> 4 lanes (even), 0.025 -> 3 lanes (odd)
@pytest.mark.parametrize(("side", "m"), [(0.035, 4), (0.025, 3)])
def test_lawnmower_square_hand_computed(side: float, m: int) -> None:
    x0, y0 = 0.1, 0.2
    c = square(x0, y0, side)
    entries, exits, lengths = mode_points(c, W)
    s = side / m  # lane spacing
    # every entry corner: hop s/2 to the first lane, m lanes of length `side`, m-1 connections of s
    expected_len = s / 2 + m * side + (m - 1) * s
    np.testing.assert_allclose(lengths[:, LAWNMOWER_V], expected_len, rtol=1e-12)
    np.testing.assert_allclose(lengths[:, LAWNMOWER_H], expected_len, rtol=1e-12)
    np.testing.assert_array_equal(entries[:, 0], c)
    even = m % 2 == 0
    x_far, x_near = x0 + (m - 0.5) * s, x0 + 0.5 * s
    y_far, y_near = y0 + (m - 0.5) * s, y0 + 0.5 * s
    # lawnmower_v from corner 0 (bottom-left): lanes swept to the right, exit on the right side,
    # at the bottom (the entry corner's y) when m is even, at the top when m is odd
    np.testing.assert_allclose(exits[0, LAWNMOWER_V], [x_far, y0 if even else y0 + side], atol=1e-15)
    # from corner 2 (top-right): swept to the left, exit on the left side
    np.testing.assert_allclose(exits[2, LAWNMOWER_V], [x_near, y0 + side if even else y0], atol=1e-15)
    # lawnmower_h from corner 1 (bottom-right): lanes swept upwards, first lane flown to the left
    np.testing.assert_allclose(exits[1, LAWNMOWER_H], [x0 + side if even else x0, y_far], atol=1e-15)
    # from corner 3 (top-left): swept downwards
    np.testing.assert_allclose(exits[3, LAWNMOWER_H], [x0 if even else x0 + side, y_near], atol=1e-15)
    # spiral: exit at the center for every corner
    np.testing.assert_allclose(exits[:, SPIRAL], np.tile(c.mean(axis=0), (4, 1)), atol=1e-15)


def test_spiral_square_hand_computed() -> None:
    side, h = 0.035, 0.0175  # R = ceil(h / w) = 2 rings, scales 1 and 1/2
    c = square(0.3, 0.3, side)
    _, _, lengths = mode_points(c, W)
    rings = (1 + 0.5) * 3 * side  # each ring flies 3 of its 4 edges
    # ring 0 corner 3 -> ring 1 corner 0: |0.5 u0 - u3| = h sqrt(2.5); ring 1 corner 3 -> center: h/sqrt(2)
    steps = h * np.sqrt(2.5) + h * np.sqrt(0.5)
    np.testing.assert_allclose(lengths[:, SPIRAL], rings + steps, rtol=1e-12)


def test_single_lane_when_narrower_than_sweep() -> None:
    c = square(0.5, 0.5, 0.006)  # narrower than w: one lane through the middle
    _, exits, lengths = mode_points(c, W)
    np.testing.assert_allclose(exits[0, LAWNMOWER_V], [0.503, 0.506], atol=1e-15)
    np.testing.assert_allclose(lengths[0, LAWNMOWER_V], 0.003 + 0.006, rtol=1e-12)


@pytest.mark.parametrize("regime", REGIMES)
def test_waypoints_match_modes(regime: str) -> None:
    corners = make_corners(regime, 6, 3, np.random.default_rng(11))
    _, exits, lengths = mode_points(corners, W)
    for b in range(corners.shape[0]):
        for i in range(corners.shape[1]):
            poly = corners[b, i]
            edges = np.roll(poly, -1, axis=0) - poly
            for k in range(4):
                for z in range(3):
                    wp = coverage_waypoints(poly, k, z, W)
                    np.testing.assert_array_equal(wp[0], poly[k])  # starts at the entry corner
                    np.testing.assert_allclose(wp[-1], exits[b, i, k, z], atol=1e-12)  # ends at the exit
                    np.testing.assert_allclose(path_length(wp), lengths[b, i, k, z], rtol=1e-12)
                    # inside the convex polygon: left of (or on) every edge
                    rel = wp[:, None, :] - poly[None, :, :]
                    cross = edges[None, :, 0] * rel[..., 1] - edges[None, :, 1] * rel[..., 0]
                    assert cross.min() >= -1e-12


def test_batch_is_member_by_member() -> None:
    corners = make_corners("large", 12, 16, np.random.default_rng(2))
    ex, ln = exits_and_lengths(corners, W)
    for b in range(corners.shape[0]):
        ex1, ln1 = exits_and_lengths(corners[b], W)
        np.testing.assert_array_equal(ex1, ex[b])
        np.testing.assert_array_equal(ln1, ln[b])
    ex_only, none = exits_and_lengths(corners, W, with_length=False)
    assert none is None
    np.testing.assert_array_equal(ex_only, ex)


def test_per_polygon_sweep_width() -> None:
    corners = make_corners("paper", 5, 2, np.random.default_rng(3))
    widths = np.array([[0.01], [0.005]])
    _, ln = exits_and_lengths(corners, widths)
    _, ln_a = exits_and_lengths(corners[0], 0.01)
    _, ln_b = exits_and_lengths(corners[1], 0.005)
    np.testing.assert_array_equal(ln[0], ln_a)
    np.testing.assert_array_equal(ln[1], ln_b)


@pytest.mark.parametrize("bad", [0.0, -0.01, np.nan, np.inf])
def test_bad_sweep_width(bad: float) -> None:
    with pytest.raises(ValueError, match="sweep_width"):
        mode_points(square(0.1, 0.1, 0.02), bad)


def test_waypoints_bad_indices() -> None:
    with pytest.raises(ValueError, match="entry corner 4"):
        coverage_waypoints(square(0.1, 0.1, 0.02), 4, 0)
    with pytest.raises(ValueError, match="pattern 3"):
        coverage_waypoints(square(0.1, 0.1, 0.02), 0, 3)


def test_out_arrays() -> None:
    corners = make_corners("paper", 4, 3, np.random.default_rng(4))
    exits, lengths = np.empty((3, 4, 4, 3, 2)), np.empty((3, 4, 4, 3))
    exits_and_lengths(corners, W, out=(exits, lengths))
    ex, ln = exits_and_lengths(corners, W)
    np.testing.assert_array_equal(exits, ex)
    np.testing.assert_array_equal(lengths, ln)
    with pytest.raises(ValueError, match="out arrays"):
        exits_and_lengths(corners, W, out=(exits[:2], lengths))


@pytest.mark.parametrize(
    "poly",
    [
        [[0.1, 0.1], [0.2, 0.1], [0.25, 0.15], [0.2, 0.2], [0.1, 0.2]],  # pentagon
        [[0.5, 0.5], [0.6, 0.52], [0.55, 0.6]],  # triangle
    ],
)
def test_other_corner_counts(poly: list) -> None:
    poly = np.array(poly)
    _, exits, lengths = mode_points(poly, W)
    for k in range(poly.shape[0]):
        for z in range(3):
            wp = coverage_waypoints(poly, k, z, W)
            np.testing.assert_allclose(wp[-1], exits[k, z], atol=1e-12)
            np.testing.assert_allclose(path_length(wp), lengths[k, z], rtol=1e-12)
