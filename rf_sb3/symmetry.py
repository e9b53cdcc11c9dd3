"""The 8 symmetries of the unit square (the dihedral group D4) acting on missions and plans.

A transform ``g(p) = A p + b`` maps the unit square onto itself. :func:`transform_mission`
applies it to every corner and rebuilds the mission with :meth:`Mission.from_polygons`, which
restores the corner convention (counter-clockwise, corner 0 bottom-left-most), so corner indices
change. :func:`map_decisions_back` maps a plan of the transformed mission back *by geometry*:

* the order is unchanged (areas keep their index);
* the entry corner is the original corner at ``g⁻¹`` of the chosen transformed corner;
* ``lawnmower_v`` and ``lawnmower_h`` swap when ``g`` swaps the axes (90° and 270° rotations,
  the two diagonal reflections); the spiral stays a spiral.

For axis-aligned rectangles the mapped plan flies exactly the mirrored path, so its cost in the
original mission equals the transformed plan's cost. For general quadrilaterals it can differ (a
reflection turns the counter-clockwise spiral clockwise, and lawnmower ties at the center
resolve differently), which is why callers re-evaluate mapped plans with ``plan_cost``.
"""

from __future__ import annotations

import numpy as np

from envs import Mission
from envs.geometry import pad_polygons
from envs.mission import canonical_corner_order

#: name → (A, b) with g(p) = A @ p + b
TRANSFORMS: dict[str, tuple[np.ndarray, np.ndarray]] = {
    "identity": (np.array([[1.0, 0.0], [0.0, 1.0]]), np.array([0.0, 0.0])),
    "rot90": (np.array([[0.0, -1.0], [1.0, 0.0]]), np.array([1.0, 0.0])),
    "rot180": (np.array([[-1.0, 0.0], [0.0, -1.0]]), np.array([1.0, 1.0])),
    "rot270": (np.array([[0.0, 1.0], [-1.0, 0.0]]), np.array([0.0, 1.0])),
    "flip_x": (np.array([[-1.0, 0.0], [0.0, 1.0]]), np.array([1.0, 0.0])),
    "flip_y": (np.array([[1.0, 0.0], [0.0, -1.0]]), np.array([0.0, 1.0])),
    "transpose": (np.array([[0.0, 1.0], [1.0, 0.0]]), np.array([0.0, 0.0])),
    "anti_transpose": (np.array([[0.0, -1.0], [-1.0, 0.0]]), np.array([1.0, 1.0])),
}


def _get(name: str) -> tuple[np.ndarray, np.ndarray]:
    if name not in TRANSFORMS:
        raise ValueError(f"unknown transform {name!r}; choose one of {list(TRANSFORMS)}")
    return TRANSFORMS[name]


def apply(name: str, points: np.ndarray) -> np.ndarray:
    """``g(points)`` for ``(..., 2)`` points."""
    a, b = _get(name)
    return np.clip(np.asarray(points, dtype=np.float64) @ a.T + b, 0.0, 1.0)


def invert(name: str, points: np.ndarray) -> np.ndarray:
    """``g⁻¹(points)`` for ``(..., 2)`` points (``A`` is orthogonal: ``A⁻¹ = Aᵀ``)."""
    a, b = _get(name)
    return (np.asarray(points, dtype=np.float64) - b) @ a


def swaps_axes(name: str) -> bool:
    """Whether the transform exchanges the x and y directions (so the two lawnmowers swap)."""
    a, _ = _get(name)
    return a[0, 0] == 0.0


def mirrored_patterns(name: str, patterns: np.ndarray) -> np.ndarray:
    """``patterns`` as flown through ``g``: ``lawnmower_v`` (0) and ``lawnmower_h`` (1) swapped when
    ``g`` swaps the axes, the spiral kept (a copy; its own inverse, so it maps either way)."""
    patterns = np.asarray(patterns, dtype=np.int64)
    if not swaps_axes(name):
        return patterns.copy()
    return np.where(patterns == 0, 1, np.where(patterns == 1, 0, patterns))


def canonical_corners(corners: np.ndarray) -> np.ndarray:
    """Every polygon of ``(n, K, 2)`` convex ``corners`` put into the mission convention at once:
    counter-clockwise, corner 0 the bottom-left-most (``envs.mission.canonical_corner_order``,
    vectorized)."""
    x, y = corners[..., 0], corners[..., 1]
    signed = 0.5 * (x * np.roll(y, -1, axis=1) - np.roll(x, -1, axis=1) * y).sum(axis=1)
    out = np.where((signed < 0)[:, None, None], corners[:, ::-1], corners)
    first = np.lexsort((out[..., 0], out[..., 1]), axis=-1)[:, 0]
    k = corners.shape[1]
    idx = (first[:, None] + np.arange(k)[None, :]) % k
    return np.take_along_axis(out, idx[..., None], axis=1)


def transform_mission(mission: Mission, name: str) -> Mission:
    """The mission seen through ``g``: corners transformed and put back into the convention.

    The image of a valid mission under a symmetry of the square is valid (convexity, disjointness
    and the unit square are preserved), so it is built without re-running the checks; the result
    equals ``Mission.from_polygons(apply(name, mission.corners))``.
    """
    if name == "identity":
        return mission
    if mission.padded:  # areas of different corner counts: each on its real corners, padded again
        polygons = [canonical_corner_order(apply(name, p)) for p in mission.polygons()]
        corners, counts = pad_polygons(polygons)
        return Mission(corners, sweep_width=mission.sweep_width, validate=False, corner_counts=counts)
    corners = canonical_corners(apply(name, mission.corners))
    return Mission(corners, sweep_width=mission.sweep_width, validate=False)


def map_decisions_back(
    mission: Mission,
    transformed: Mission,
    name: str,
    order: np.ndarray,
    corners: np.ndarray,
    patterns: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Decisions made on ``transformed`` (= ``transform_mission(mission, name)``) for ``mission``.

    :return: ``(order, corners, patterns)`` of the original mission, visiting order unchanged
    """
    order = np.asarray(order, dtype=np.int64)
    corners = np.asarray(corners, dtype=np.int64)
    patterns = np.asarray(patterns, dtype=np.int64)
    if name == "identity":
        return order, corners, patterns
    chosen = transformed.corners[order, corners]  # (n, 2) in the transformed frame
    back = invert(name, chosen)
    dist = np.linalg.norm(mission.corners[order] - back[:, None, :], axis=-1)  # (n, K)
    dist = np.where(mission.corner_mask[order], dist, np.inf)  # never a padded corner slot
    new_corners = dist.argmin(axis=1).astype(np.int64)
    return order, new_corners, mirrored_patterns(name, patterns)
