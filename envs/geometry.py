"""Coverage-pattern geometry: entry points, exit points, coverage lengths and waypoints.

Every function here is vectorised over any leading batch shape, so a batched env can compute the
modes of thousands of missions in a few numpy calls. Conventions (``DESIGN.md`` §1):

* an area is a convex polygon ``C`` of shape ``(K, 2)``, counter-clockwise, corner 0 the
  bottom-left-most (smallest y, then smallest x); its center ``p`` is the mean of its corners;
* a *mode* is ``(k, z)``: enter at corner ``k``, cover with pattern ``z``;
* patterns: ``0 = lawnmower_v``, ``1 = lawnmower_h``, ``2 = spiral``.

Exact rules (they hold for squares and for any convex polygon):

**Lawnmower** (``lawnmower_v`` sweeps lanes parallel to the y-axis across x; ``lawnmower_h`` is the
same with the axes swapped). Let ``[a, b]`` be the polygon's extent along the sweep axis and
``m = max(1, ceil((b - a) / w))``. Lane ``i`` is the line at the strip center
``a + (i + 1/2)(b - a)/m`` clipped to the polygon, so every point of the polygon is within
``w / 2`` of a lane along the sweep axis. Lanes are flown away from the start corner: in
increasing sweep coordinate if the start corner lies at or before the center along that axis,
otherwise decreasing. The first lane is flown away from the start corner's side along the lane
axis (upwards if the start corner is at or below the center), then lanes alternate. The path is:
start corner → start of the first lane → first lane → straight connection → ... → end of the
last lane, which is the **exit**. For an axis-aligned square the exit lies on the far side, at the
start corner's lane coordinate if ``m`` is even and at the opposite one if ``m`` is odd.

**Spiral**: an inward spiral of ``R = max(1, ceil(d / w))`` rings, ``d`` the largest distance from
the center to an edge line. Ring ``r`` is the polygon scaled about the center by
``1 - r / R``; the path starts at ring 0's corner ``k``, visits the ring's corners
counter-clockwise up to corner ``k - 1``, steps to ring ``r + 1``'s corner ``k`` and ends at the
center ``p``, which is the **exit**.

Coverage length ``ℓ`` is the length of that path (entry to exit).
"""

from __future__ import annotations

import numpy as np

PATTERN_NAMES: tuple[str, ...] = ("lawnmower_v", "lawnmower_h", "spiral")
N_PATTERNS: int = len(PATTERN_NAMES)
LAWNMOWER_V, LAWNMOWER_H, SPIRAL = 0, 1, 2

_EPS = 1e-12


def polygon_centers(corners: np.ndarray) -> np.ndarray:
    """Mean of the corners.

    :param corners: ``(..., K, 2)``
    :return: ``(..., 2)``
    """
    return corners.mean(axis=-2)


def signed_areas(corners: np.ndarray) -> np.ndarray:
    """Shoelace signed area (positive for counter-clockwise polygons).

    :param corners: ``(..., K, 2)``
    :return: ``(...)``
    """
    x, y = corners[..., 0], corners[..., 1]
    return 0.5 * (x * np.roll(y, -1, axis=-1) - np.roll(x, -1, axis=-1) * y).sum(axis=-1)


def turn_cross(corners: np.ndarray) -> np.ndarray:
    """Cross product at every corner of consecutive edges (``> 0``: a left turn).

    :param corners: ``(..., K, 2)``
    :return: ``(..., K)``; entry ``k`` is the turn at corner ``k + 1``.
    """
    e = np.roll(corners, -1, axis=-2) - corners
    e_next = np.roll(e, -1, axis=-2)
    return e[..., 0] * e_next[..., 1] - e[..., 1] * e_next[..., 0]


def _clip_line(corners: np.ndarray, axis: int, coord: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Intersect the lines ``{q : q[axis] = coord}`` with convex polygons.

    :param corners: ``(..., K, 2)``
    :param axis: 0 for vertical lines ``x = coord``, 1 for horizontal lines ``y = coord``
    :param coord: ``(..., L)`` line positions, strictly inside each polygon's extent
    :return: ``lo, hi`` of shape ``(..., L)``: the clipped segment's range along the other axis
    """
    other = 1 - axis
    a = corners[..., None, :, :]  # (..., 1, K, 2)
    b = np.roll(corners, -1, axis=-2)[..., None, :, :]
    c = coord[..., :, None]  # (..., L, 1)
    a_ax, b_ax = a[..., axis], b[..., axis]
    lo_ax, hi_ax = np.minimum(a_ax, b_ax), np.maximum(a_ax, b_ax)
    crosses = (c >= lo_ax) & (c <= hi_ax) & (hi_ax - lo_ax > _EPS)
    t = np.where(crosses, (c - a_ax) / np.where(hi_ax - lo_ax > _EPS, b_ax - a_ax, 1.0), 0.0)
    val = a[..., other] + t * (b[..., other] - a[..., other])
    lo = np.where(crosses, val, np.inf).min(axis=-1)
    hi = np.where(crosses, val, -np.inf).max(axis=-1)
    return lo, hi


def _lane_counts(corners: np.ndarray, axis: int, sweep_width: float) -> np.ndarray:
    extent = corners[..., axis].max(axis=-1) - corners[..., axis].min(axis=-1)
    return np.maximum(1, np.ceil(extent / sweep_width - 1e-9)).astype(np.int64)


def _lawnmower(
    corners: np.ndarray, axis: int, sweep_width: float, with_length: bool
) -> tuple[np.ndarray, np.ndarray | None]:
    """Exit points and lengths of one lawnmower family for every start corner.

    :param corners: ``(..., K, 2)``
    :param axis: sweep axis (0: lanes parallel to y, ``lawnmower_v``; 1: ``lawnmower_h``)
    :return: exits ``(..., K, 2)`` and lengths ``(..., K)`` (``None`` unless ``with_length``)
    """
    other = 1 - axis
    center = corners.mean(axis=-2)  # (..., 2)
    lo_ext = corners[..., axis].min(axis=-1)
    hi_ext = corners[..., axis].max(axis=-1)
    m = _lane_counts(corners, axis, sweep_width)  # (...)
    spacing = (hi_ext - lo_ext) / m
    start = corners  # (..., K, 2) each corner as a start
    forward = start[..., axis] <= center[..., None, axis] + _EPS  # (..., K) sweep increasing
    up_first = start[..., other] <= center[..., None, other] + _EPS  # (..., K)
    m_k = m[..., None]
    # The last lane in flight order is the outermost lane on the far side: (m - 1) or 0.
    ends = lo_ext[..., None] + (np.stack([np.zeros_like(m), m - 1], axis=-1) + 0.5) * spacing[..., None]
    end_lo, end_hi = _clip_line(corners, axis, ends)  # (..., 2)
    side = forward.astype(np.int64)
    last_lo = np.take_along_axis(end_lo, side, axis=-1)
    last_hi = np.take_along_axis(end_hi, side, axis=-1)
    last_pos = np.take_along_axis(ends, side, axis=-1)
    last_up = up_first ^ (m_k % 2 == 0)  # lane directions alternate
    exits = np.empty(start.shape, dtype=np.float64)
    exits[..., axis] = last_pos
    exits[..., other] = np.where(last_up, last_hi, last_lo)
    if not with_length:
        return exits, None

    m_max = int(m.max()) if m.size else 1
    idx = np.arange(m_max)
    # Lane positions in increasing sweep coordinate, padded beyond m with the last lane.
    lane_i = np.minimum(idx, m[..., None] - 1)
    pos = lo_ext[..., None] + (lane_i + 0.5) * spacing[..., None]  # (..., L)
    lane_lo, lane_hi = _clip_line(corners, axis, pos)  # (..., L)

    # Lane j in flight order is lane index j (forward) or m-1-j (backward); its direction is
    # up when up_first == (j even). Length: hop to the first lane, lanes, connections.
    j = idx  # (L,)
    valid = j < m_k[..., None]  # (..., K, L)
    flight_lane = np.where(forward[..., None], j, m_k[..., None] - 1 - j)
    flight_lane = np.clip(flight_lane, 0, m_max - 1)
    lo_f = np.take_along_axis(np.broadcast_to(lane_lo[..., None, :], valid.shape), flight_lane, axis=-1)
    hi_f = np.take_along_axis(np.broadcast_to(lane_hi[..., None, :], valid.shape), flight_lane, axis=-1)
    pos_f = np.take_along_axis(np.broadcast_to(pos[..., None, :], valid.shape), flight_lane, axis=-1)
    up = up_first[..., None] == (j % 2 == 0)
    begin = np.where(up, lo_f, hi_f)
    end = np.where(up, hi_f, lo_f)
    lane_len = np.where(valid, hi_f - lo_f, 0.0).sum(axis=-1)
    # connection from end of lane j to begin of lane j+1
    d_pos = np.diff(pos_f, axis=-1)
    d_oth = begin[..., 1:] - end[..., :-1]
    conn_valid = valid[..., 1:]
    conn = np.where(conn_valid, np.hypot(d_pos, d_oth), 0.0).sum(axis=-1)
    first_begin = np.empty(start.shape, dtype=np.float64)
    first_begin[..., axis] = pos_f[..., 0]
    first_begin[..., other] = begin[..., 0]
    hop = np.linalg.norm(first_begin - start, axis=-1)
    return exits, hop + lane_len + conn


def _spiral_rings(corners: np.ndarray, sweep_width: float) -> np.ndarray:
    center = corners.mean(axis=-2)
    a = corners
    b = np.roll(corners, -1, axis=-2)
    e = b - a
    cross = e[..., 0] * (center[..., None, 1] - a[..., 1]) - e[..., 1] * (center[..., None, 0] - a[..., 0])
    dist = np.abs(cross) / np.maximum(np.linalg.norm(e, axis=-1), _EPS)
    return np.maximum(1, np.ceil(dist.max(axis=-1) / sweep_width - 1e-9)).astype(np.int64)


def _spiral_lengths(corners: np.ndarray, sweep_width: float) -> np.ndarray:
    """Spiral coverage length for every start corner: ``(..., K)``."""
    center = corners.mean(axis=-2)
    rings = _spiral_rings(corners, sweep_width)  # (...)
    r_max = int(rings.max()) if rings.size else 1
    edge = np.linalg.norm(np.roll(corners, -1, axis=-2) - corners, axis=-1)  # edge k: k -> k+1
    perimeter = edge.sum(axis=-1)
    closing = np.roll(edge, 1, axis=-1)  # edge k-1 -> k, not flown on each ring
    r = np.arange(r_max)
    R = rings[..., None]
    scale = np.where(r < R, 1.0 - r / R, 0.0)  # (..., r_max)
    ring_sum = scale.sum(axis=-1)  # (...)
    ring_len = ring_sum[..., None] * (perimeter[..., None] - closing)  # (..., K)
    u = corners - center[..., None, :]  # corner k relative to center
    v = np.roll(u, 1, axis=-2)  # corner k-1
    s_now = scale[..., None, :]  # (..., 1, r_max)
    s_next = np.where(r + 1 < R, 1.0 - (r + 1) / R, 0.0)[..., None, :]  # 0 -> step to center
    step = (s_next[..., None] * u[..., :, None, :]) - (s_now[..., None] * v[..., :, None, :])
    step_len = np.where((r < R)[..., None, :], np.linalg.norm(step, axis=-1), 0.0).sum(axis=-1)
    return ring_len + step_len


def mode_points(
    corners: np.ndarray, sweep_width: float = 0.01, with_length: bool = True
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Entry points, exit points and coverage lengths of every mode.

    :param corners: ``(..., K, 2)`` convex counter-clockwise polygons
    :param sweep_width: sensor footprint ``w``
    :param with_length: also compute the coverage lengths (not needed by the transit cost model)
    :return: ``entries (..., K, P, 2)``, ``exits (..., K, P, 2)``, ``lengths (..., K, P)`` or ``None``
    """
    if sweep_width <= 0 or not np.isfinite(sweep_width):
        raise ValueError(f"sweep_width must be a positive finite number, got {sweep_width!r}")
    corners = np.asarray(corners, dtype=np.float64)
    ex_v, len_v = _lawnmower(corners, 0, sweep_width, with_length)
    ex_h, len_h = _lawnmower(corners, 1, sweep_width, with_length)
    center = corners.mean(axis=-2)
    ex_s = np.broadcast_to(center[..., None, :], corners.shape)
    exits = np.stack([ex_v, ex_h, ex_s], axis=-2)
    entries = np.broadcast_to(corners[..., :, None, :], exits.shape).copy()
    lengths = None
    if with_length:
        lengths = np.stack([len_v, len_h, _spiral_lengths(corners, sweep_width)], axis=-1)
    return entries, exits, lengths


def coverage_waypoints(polygon: np.ndarray, corner: int, pattern: int, sweep_width: float = 0.01) -> np.ndarray:
    """The coverage path of one area flown in one mode, entry to exit.

    :param polygon: ``(K, 2)`` convex counter-clockwise polygon
    :param corner: start corner index ``k``
    :param pattern: pattern index ``z``
    :param sweep_width: sensor footprint ``w``
    :return: ``(W, 2)`` waypoints; the first is corner ``k``, the last the mode's exit point
    """
    polygon = np.asarray(polygon, dtype=np.float64)
    k_corners = polygon.shape[0]
    if not 0 <= corner < k_corners:
        raise ValueError(f"start corner {corner} out of range [0, {k_corners})")
    if pattern not in (LAWNMOWER_V, LAWNMOWER_H, SPIRAL):
        raise ValueError(f"pattern {pattern} out of range [0, {N_PATTERNS})")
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
    axis = 0 if pattern == LAWNMOWER_V else 1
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
