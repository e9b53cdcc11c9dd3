"""A mission seen through at most ``k`` corners per area: how a model with ``K = k`` corner slots reads
areas with more corners.

A policy's encoder embeds a fixed number ``K`` of corner slots per area (the shipped models:
``K = 4``). Areas with fewer corners are padded and masked (:meth:`Mission.with_corners`); an area
with more corners is *read* through ``k`` of its own corners, spread over its outline by
farthest-point sampling (the corner farthest from the area's center first, then each time the
corner farthest from those already taken), kept in their counter-clockwise order. Those ``k``
corners span a convex polygon inside the area, so the view is a valid mission of ``k``-corner
areas that the policy decodes as it would any other.

The view only decides what the policy reads: the plan it gives (the visiting order, and entry
corners mapped back through the index this module returns) is a plan of the real mission, and
its modes are re-solved on the real geometry, over every corner, wherever the mode DP runs (the
solved heads, ``refine="mode_dp"``).
"""

from __future__ import annotations

import numpy as np

from envs.mission import Mission


def spread_corners(polygon: np.ndarray, k: int) -> np.ndarray:
    """Indices of ``k`` corners of ``polygon`` spread over its outline (farthest-point sampling
    from the corner farthest from the corners' mean), in increasing (counter-clockwise) order.

    :param polygon: ``(K_i, 2)`` the corners of one convex area
    :param k: corners wanted (``all`` of them when ``K_i <= k``)
    :return: ``(min(k, K_i),)`` int64, increasing
    """
    polygon = np.asarray(polygon, dtype=np.float64)
    m = len(polygon)
    if m <= k:
        return np.arange(m, dtype=np.int64)
    first = int(np.argmax(np.linalg.norm(polygon - polygon.mean(0), axis=1)))
    chosen = [first]
    gap = np.linalg.norm(polygon - polygon[first], axis=1)
    for _ in range(k - 1):
        nxt = int(np.argmax(gap))
        chosen.append(nxt)
        gap = np.minimum(gap, np.linalg.norm(polygon - polygon[nxt], axis=1))
    return np.sort(np.asarray(chosen, dtype=np.int64))


def corner_view(mission: Mission, k: int) -> tuple[Mission, np.ndarray]:
    """``mission`` with every area of more than ``k`` corners read through ``k`` of them.

    :param mission: a mission of ``K = mission.n_corners`` corner slots
    :param k: the corner slots of the reader (a policy's ``K``), at least 3
    :return: the view (``K = min(k, mission.n_corners)`` slots; ``mission`` itself when no area has
        more than ``k`` corners) and ``(n, K)`` int64: the real corner index of each view slot
        (a padded slot repeats the area's last real one)
    :raises ValueError: for ``k < 3``
    """
    k = int(k)
    if k < 3:
        raise ValueError(f"a corner view needs k >= 3 corners per area, got {k}")
    counts = mission.corner_counts
    if mission.n_corners <= k:
        slots = np.arange(mission.n_corners)[None, :]
        return mission, np.minimum(slots, counts[:, None] - 1).astype(np.int64)
    index = np.empty((mission.n_areas, k), dtype=np.int64)
    view_counts = np.empty(mission.n_areas, dtype=np.int64)
    for i, polygon in enumerate(mission.polygons()):
        taken = spread_corners(polygon, k)
        view_counts[i] = len(taken)
        index[i, : len(taken)] = taken
        index[i, len(taken) :] = taken[-1]
    corners = mission.corners[np.arange(mission.n_areas)[:, None], index]
    padded = bool((view_counts < k).any())
    view = Mission(
        corners,
        sweep_width=mission.sweep_width,
        validate=False,
        corner_counts=view_counts if padded else None,
    )
    return view, index
