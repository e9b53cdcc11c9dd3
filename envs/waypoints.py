"""Coverage paths as waypoints: one area in one mode (:func:`coverage_waypoints`, the numpy
reference of the rules in :mod:`envs.geometry`), many at once (:func:`coverage_paths`) and a whole
plan (:func:`plan_waypoints`)."""

from __future__ import annotations

import numpy as np

from envs.geometry import (
    _EPS,
    LAWNMOWER_H,
    LAWNMOWER_V,
    N_PATTERNS,
    SPIRAL,
    _clip_line,
    _lane_counts,
    _spiral_rings,
    check_counts,
)


def coverage_waypoints(
    polygon: np.ndarray, corner: int, pattern: int, sweep_width: float = 0.01
) -> np.ndarray:
    """The coverage path of one area flown in one mode, entry to exit.

    :param polygon: ``(K, 2)`` convex counter-clockwise polygon
    :param corner: entry corner index ``k``
    :param pattern: pattern index ``z``
    :param sweep_width: sensor footprint ``w``
    :return: ``(W, 2)`` waypoints; the first is corner ``k``, the last the mode's exit point
    """
    polygon = np.asarray(polygon, dtype=np.float64)
    k_corners = polygon.shape[0]
    if not 0 <= corner < k_corners:
        raise ValueError(f"entry corner {corner} out of range [0, {k_corners})")
    if pattern not in (LAWNMOWER_V, LAWNMOWER_H, SPIRAL):
        raise ValueError(f"pattern {pattern} out of range [0, {N_PATTERNS})")
    entry = polygon[corner]
    center = polygon.mean(axis=0)
    if pattern == SPIRAL:
        rings = int(_spiral_rings(polygon, sweep_width))
        scale = 1.0 - np.arange(rings) / rings  # ring r: 1 - r / R
        ccw = np.roll(polygon, -corner, axis=0)  # corners k, k + 1, ... counter-clockwise
        ring_pts = (center + scale[:, None, None] * (ccw - center)).reshape(-1, 2)
        # ring 0 begins at the entry corner itself, which is the path's first point
        return np.concatenate([entry[None], ring_pts[1:], center[None]], axis=0)
    axis = 0 if pattern == LAWNMOWER_V else 1
    other = 1 - axis
    m = int(_lane_counts(polygon, axis, sweep_width))
    lo_ext, hi_ext = polygon[:, axis].min(), polygon[:, axis].max()
    pos = lo_ext + (np.arange(m) + 0.5) * (hi_ext - lo_ext) / m
    lo, hi = _clip_line(polygon, axis, pos)
    if entry[axis] > center[axis] + _EPS:
        pos, lo, hi = pos[::-1], lo[::-1], hi[::-1]
    up = entry[other] <= center[other] + _EPS
    flown_up = (np.arange(m) % 2 == 0) == up  # lanes alternate, the first one away from the entry
    ends = np.where(flown_up[:, None], np.stack([lo, hi], axis=1), np.stack([hi, lo], axis=1))
    pts = np.empty((2 * m + 1, 2))
    pts[0] = entry
    pts[1:, axis] = np.repeat(pos, 2)
    pts[1:, other] = ends.reshape(-1)
    return pts


def plan_waypoints(
    corners: np.ndarray,
    order: np.ndarray,
    entry_corners: np.ndarray,
    patterns: np.ndarray,
    sweep_width: float,
    counts: np.ndarray | None = None,
) -> np.ndarray:
    """A whole plan's flight path at once: :func:`coverage_waypoints` of every visited area, in
    order, closed back to the first entry (the same points, computed for all areas together).

    :param corners: ``(N, K, 2)`` the mission's polygons
    :param order: ``(n,)`` visited areas in order
    :param entry_corners: ``(n,)`` entry corner of each visited area
    :param patterns: ``(n,)`` pattern of each visited area
    :param sweep_width: sensor footprint ``w``
    :param counts: ``(N,)`` corners of each area (padded polygons, ``envs.geometry``), or ``None``
    :return: ``(W, 2)`` waypoints
    """
    order = np.asarray(order, dtype=np.int64)
    if order.shape[0] == 0:
        raise ValueError("plan_waypoints needs at least one visited area")
    visited = None if counts is None else np.asarray(counts)[order]
    flat, _ = coverage_paths(
        np.asarray(corners, dtype=np.float64)[order], entry_corners, patterns, sweep_width, counts=visited
    )
    return np.concatenate([flat, flat[:1]], axis=0)


def _spiral_paths(
    poly: np.ndarray, entry_corners: np.ndarray, entry: np.ndarray, center: np.ndarray, width: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Spiral paths of ``S`` polygons, padded: ``(S, R K + 1, 2)`` points and ``(S,)`` lengths."""
    n, k_corners = poly.shape[:2]
    rings = _spiral_rings(poly, width)  # (S,)
    scale = 1.0 - np.arange(rings.max())[None] / rings[:, None]  # (S, R): ring r at 1 - r / R
    ccw = poly[np.arange(n)[:, None], (entry_corners[:, None] + np.arange(k_corners)) % k_corners]
    ring_pts = center[:, None, None] + scale[..., None, None] * (ccw[:, None] - center[:, None, None])
    ring_pts = ring_pts.reshape(n, -1, 2)  # (S, R K, 2), padded rings at the end
    used = rings * k_corners  # ring 0 begins at the entry corner, the path's first point
    path = np.empty((n, ring_pts.shape[1] + 1, 2))
    path[:, 0] = entry
    path[:, 1:-1] = ring_pts[:, 1:]
    path[np.arange(n), used] = center  # the exit, right after the last real ring point
    return path, used + 1


def _lawnmower_paths(
    poly: np.ndarray, axis: int, entry: np.ndarray, center: np.ndarray, width: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Lawnmower paths (lanes across ``axis``) of ``L`` polygons, padded: ``(L, 2 M + 1, 2)``
    points and ``(L,)`` lengths."""
    other = 1 - axis
    m = _lane_counts(poly, axis, width)  # (L,)
    lo_ext, hi_ext = poly[..., axis].min(axis=-1), poly[..., axis].max(axis=-1)
    lane = np.arange(m.max())[None]  # (1, M); lanes at or beyond m are padding
    pos = lo_ext[:, None] + (lane + 0.5) * (hi_ext - lo_ext)[:, None] / m[:, None]
    lo, hi = _clip_line(poly, axis, pos)
    flip = entry[:, axis] > center[:, axis] + _EPS  # lanes flown in decreasing sweep coordinate
    src = np.where(flip[:, None], m[:, None] - 1 - lane, lane).clip(0)
    pos, lo, hi = (np.take_along_axis(x, src, axis=1) for x in (pos, lo, hi))
    up = entry[:, other] <= center[:, other] + _EPS
    flown_up = (lane % 2 == 0) == up[:, None]
    ends = np.where(flown_up[..., None], np.stack([lo, hi], -1), np.stack([hi, lo], -1))
    path = np.empty((poly.shape[0], 2 * lane.shape[1] + 1, 2))
    path[:, 0] = entry
    path[:, 1:, axis] = np.repeat(pos, 2, axis=1)
    path[:, 1:, other] = ends.reshape(poly.shape[0], -1)
    return path, 2 * m + 1


def coverage_paths(
    polygons: np.ndarray,
    entry_corners: np.ndarray,
    patterns: np.ndarray,
    sweep_width: float | np.ndarray,
    counts: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`coverage_waypoints` of many (polygon, mode) pairs at once, concatenated.

    :param polygons: ``(A, K, 2)`` convex counter-clockwise polygons
    :param entry_corners: ``(A,)`` entry corner of each
    :param patterns: ``(A,)`` pattern of each
    :param sweep_width: ``w``, a float or ``(A,)`` (one per polygon)
    :param counts: ``(A,)`` corners of each polygon (the first ``counts[a]`` are real, the rest
        padding: ``envs.geometry``), or ``None`` (all ``K``); an entry corner must be a real one
    :return: ``(sum(lengths), 2)`` the paths one after the other, and ``lengths`` ``(A,)``
    """
    poly = np.asarray(polygons, dtype=np.float64)
    checked = check_counts(counts, poly.shape[:1], poly.shape[1]) if poly.ndim == 3 else None
    if checked is not None:
        return _coverage_paths_padded(poly, entry_corners, patterns, sweep_width, checked)
    return _coverage_paths(poly, entry_corners, patterns, sweep_width)


def _coverage_paths_padded(
    poly: np.ndarray,
    entry_corners: np.ndarray,
    patterns: np.ndarray,
    sweep_width: float | np.ndarray,
    counts: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`coverage_paths` of padded polygons: each group of equal corner count on its real corners."""
    entry_corners = np.asarray(entry_corners, dtype=np.int64)
    patterns = np.asarray(patterns, dtype=np.int64)
    n = poly.shape[0]
    width = np.broadcast_to(np.asarray(sweep_width, dtype=np.float64), (n,))
    if entry_corners.shape != (n,) or np.any((entry_corners < 0) | (entry_corners >= counts)):
        bad = (
            int(np.flatnonzero((entry_corners < 0) | (entry_corners >= counts))[0])
            if entry_corners.shape == (n,)
            else 0
        )
        raise ValueError(f"entry corner of polygon {bad} out of range [0, {counts[bad]})")
    paths: list[np.ndarray] = [np.empty((0, 2))] * n
    lengths = np.zeros(n, dtype=np.int64)
    for c in np.unique(counts):
        idx = np.flatnonzero(counts == c)
        flat, length = _coverage_paths(poly[idx, :c], entry_corners[idx], patterns[idx], width[idx])
        lengths[idx] = length
        for a, piece in zip(idx, np.split(flat, np.cumsum(length)[:-1])):
            paths[a] = piece
    return np.concatenate(paths, axis=0), lengths


def _coverage_paths(
    poly: np.ndarray, entry_corners: np.ndarray, patterns: np.ndarray, sweep_width: float | np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`coverage_paths` of polygons that use all their ``K`` corners."""
    entry_corners = np.asarray(entry_corners, dtype=np.int64)
    patterns = np.asarray(patterns, dtype=np.int64)
    n, k_corners = poly.shape[:2]
    width = np.broadcast_to(np.asarray(sweep_width, dtype=np.float64), (n,))
    if np.any((entry_corners < 0) | (entry_corners >= k_corners)):
        raise ValueError(f"entry corner out of range [0, {k_corners})")
    if np.any((patterns < 0) | (patterns >= N_PATTERNS)):
        raise ValueError(f"pattern out of range [0, {N_PATTERNS})")
    entry = poly[np.arange(n), entry_corners]  # (A, 2)
    center = poly.mean(axis=1)  # (A, 2)
    groups: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # (polygons, padded paths, lengths)
    spiral = np.flatnonzero(patterns == SPIRAL)
    if spiral.size:
        groups.append(
            (
                spiral,
                *_spiral_paths(
                    poly[spiral], entry_corners[spiral], entry[spiral], center[spiral], width[spiral]
                ),
            )
        )
    for pattern, axis in ((LAWNMOWER_V, 0), (LAWNMOWER_H, 1)):
        idx = np.flatnonzero(patterns == pattern)
        if idx.size:
            groups.append((idx, *_lawnmower_paths(poly[idx], axis, entry[idx], center[idx], width[idx])))
    lengths = np.zeros(n, dtype=np.int64)
    for idx, _, length in groups:
        lengths[idx] = length
    offsets = np.concatenate([[0], np.cumsum(lengths)])
    out = np.empty((offsets[-1], 2))
    for idx, path, length in groups:
        keep = np.arange(path.shape[1])[None] < length[:, None]
        out[(offsets[idx][:, None] + np.arange(path.shape[1])[None])[keep]] = path[keep]
    return out, lengths
