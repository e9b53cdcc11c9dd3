"""Coverage-pattern geometry: entry points, exit points and coverage lengths (waypoints: ``envs.waypoints``).

Every function here is vectorised over any leading batch shape, so a batched env can compute the
modes of thousands of missions at once: :func:`mode_points` / :func:`exits_and_lengths` run one
compiled (numba) pass per polygon, whose result depends on that polygon alone (a batch gives its
members' values bit for bit); :func:`envs.waypoints.coverage_waypoints` is the independent numpy
reference the tests compare them with. Conventions (``docs/problem.md``):

* an area is a convex polygon ``C`` of shape ``(K, 2)``, counter-clockwise, corner 0 the
  bottom-left-most (smallest y, then smallest x); its center ``p`` is the mean of its corners;
* a *mode* is ``(k, z)``: enter at corner ``k``, cover with pattern ``z``;
* patterns: ``0 = lawnmower_v``, ``1 = lawnmower_h``, ``2 = spiral``.

Exact rules (they hold for squares and for any convex polygon):

**Lawnmower** (``lawnmower_v`` sweeps lanes parallel to the y-axis across x; ``lawnmower_h`` is the
same with the axes swapped). Let ``[a, b]`` be the polygon's extent along the sweep axis and
``m = max(1, ceil((b - a) / w))``. Lane ``i`` is the line at the strip center
``a + (i + 1/2)(b - a)/m`` clipped to the polygon, so every point of the polygon is within
``w / 2`` of a lane along the sweep axis. Lanes are flown away from the entry corner: in
increasing sweep coordinate if the entry corner lies at or before the center along that axis,
otherwise decreasing. The first lane is flown away from the entry corner's side along the lane
axis (upwards if the entry corner is at or below the center), then lanes alternate. The path is:
entry corner → start of the first lane → first lane → straight connection → ... → end of the
last lane, which is the **exit**. For an axis-aligned square the exit lies on the far side, at the
entry corner's lane coordinate if ``m`` is even and at the opposite one if ``m`` is odd.

**Spiral**: an inward spiral of ``R = max(1, ceil(d / w))`` rings, ``d`` the largest distance from
the center to an edge line. Ring ``r`` is the polygon scaled about the center by
``1 - r / R``; the path starts at ring 0's corner ``k``, visits the ring's corners
counter-clockwise up to corner ``k - 1``, steps to ring ``r + 1``'s corner ``k`` and ends at the
center ``p``, which is the **exit**.

Coverage length ``l`` is the length of that path (entry to exit).

**Areas with different numbers of corners** share one ``(..., K, 2)`` array, ``K`` the largest
corner count: area ``i``'s ``K_i`` corners come first and its slots ``K_i .. K-1`` repeat its last
corner (:func:`pad_polygons`); ``counts`` ``(...)`` holds every ``K_i`` (``3 <= K_i <= K``). The
rules above apply to the first ``K_i`` corners only (the center is their mean); a padded slot is
not a mode of the area: its values are copies of those of corner ``K_i - 1`` (finite, so that
arrays stay well-defined) and every consumer masks it (``envs.Mission.corner_mask``, the env's
``corner_mask``, ``+inf`` in :func:`envs.costs.mode_cost_tensor`).
"""

from __future__ import annotations

import numba
import numpy as np

PATTERN_NAMES: tuple[str, ...] = ("lawnmower_v", "lawnmower_h", "spiral")
N_PATTERNS: int = len(PATTERN_NAMES)
LAWNMOWER_V, LAWNMOWER_H, SPIRAL = 0, 1, 2

_EPS = 1e-12


def polygon_centers(corners: np.ndarray, counts: np.ndarray | None = None) -> np.ndarray:
    """Mean of the corners (of the first ``counts`` corners of each polygon, when given).

    With ``counts``, the sum runs corner by corner in index order (as :func:`exits_and_lengths`'
    kernel adds them), so both give the same center bit for bit; without padding it is
    ``corners.mean(axis=-2)``.

    :param corners: ``(..., K, 2)``
    :param counts: ``(...)`` corners of each polygon (``None``: all ``K``)
    :return: ``(..., 2)``
    """
    k_corners = corners.shape[-2]
    if counts is None or np.all(np.asarray(counts) == k_corners):
        return corners.mean(axis=-2)
    counts = np.asarray(counts)
    total = np.zeros((*corners.shape[:-2], 2))
    for k in range(k_corners):
        total += np.where((k < counts)[..., None], corners[..., k, :], 0.0)
    return total / counts[..., None]


def check_counts(counts: object, batch: tuple[int, ...], k_corners: int) -> np.ndarray | None:
    """Validate per-polygon corner counts; ``None`` when every polygon uses all ``K`` corners.

    :param counts: ``None`` or an integer array broadcastable to ``batch``
    :param batch: the polygons' batch shape ``corners.shape[:-2]``
    :param k_corners: ``K``, the padded corner count
    :return: ``(*batch,)`` int64 counts, or ``None`` (no padding)
    :raises ValueError: for non-integer counts or counts outside ``[3, K]``
    """
    if counts is None:
        return None
    arr = np.asarray(counts)
    if arr.size and not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"corner counts must be integers, got dtype {arr.dtype}")
    try:
        arr = np.broadcast_to(arr, batch).astype(np.int64)
    except ValueError:
        raise ValueError(f"corner counts of shape {np.shape(counts)} do not fit polygons {batch}") from None
    if np.any((arr < 3) | (arr > k_corners)):
        raise ValueError(f"corner counts must lie in [3, K={k_corners}], got {np.unique(arr).tolist()}")
    return None if np.all(arr == k_corners) else arr


def pad_polygons(polygons: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Stack polygons of any corner counts into one padded array (slots past ``K_i`` repeat the last corner).

    :param polygons: ``n`` arrays of shape ``(K_i, 2)``
    :return: ``corners (n, K, 2)`` with ``K = max K_i`` and ``counts (n,)`` int64
    """
    counts = np.array([len(p) for p in polygons], dtype=np.int64)
    k_corners = int(counts.max()) if counts.size else 0
    corners = np.zeros((len(polygons), k_corners, 2))
    for i, p in enumerate(polygons):
        corners[i, : len(p)] = p
        corners[i, len(p) :] = p[-1]
    return corners, counts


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


def _spiral_rings(corners: np.ndarray, sweep_width: float) -> np.ndarray:
    center = corners.mean(axis=-2)
    a = corners
    b = np.roll(corners, -1, axis=-2)
    e = b - a
    cross = e[..., 0] * (center[..., None, 1] - a[..., 1]) - e[..., 1] * (center[..., None, 0] - a[..., 0])
    dist = np.abs(cross) / np.maximum(np.linalg.norm(e, axis=-1), _EPS)
    return np.maximum(1, np.ceil(dist.max(axis=-1) / sweep_width - 1e-9)).astype(np.int64)


@numba.njit(cache=True, nogil=True)
def _clip_one(poly: np.ndarray, axis: int, c: float) -> tuple[float, float]:  # pragma: no cover - jitted
    """Scalar twin of :func:`_clip_line` (same arithmetic): the line ``q[axis] = c`` clipped to ``poly``."""
    other = 1 - axis
    k_corners = poly.shape[0]
    lo = np.inf
    hi = -np.inf
    for e in range(k_corners):
        f = e + 1 if e + 1 < k_corners else 0
        a_ax = poly[e, axis]
        b_ax = poly[f, axis]
        lo_ax = min(a_ax, b_ax)
        hi_ax = max(a_ax, b_ax)
        if c >= lo_ax and c <= hi_ax and hi_ax - lo_ax > _EPS:
            t = (c - a_ax) / (b_ax - a_ax)
            v = poly[e, other] + t * (poly[f, other] - poly[e, other])
            lo = min(lo, v)
            hi = max(hi, v)
    return lo, hi


@numba.njit(cache=True, nogil=True)
def _modes_kernel(
    corners: np.ndarray,
    widths: np.ndarray,
    counts: np.ndarray,
    with_length: bool,
    exits: np.ndarray,
    lengths: np.ndarray,
) -> None:  # pragma: no cover - jitted
    """Exit points and coverage lengths of every mode of every polygon (the rules in the module doc).

    Polygon ``i`` is its first ``counts[i]`` corners; its padded slots get copies of the values of
    its last corner.

    :param corners: ``(A, K, 2)`` float64 polygons
    :param widths: ``(A,)`` sweep width of each polygon
    :param counts: ``(A,)`` int64 corners of each polygon (``3 <= counts[i] <= K``)
    :param with_length: also fill ``lengths``
    :param exits: ``(A, K, P, 2)`` output
    :param lengths: ``(A, K, P)`` output (untouched unless ``with_length``)
    """
    n_poly, k_pad = corners.shape[0], corners.shape[1]
    cap = 1  # scratch size: the most lanes of any polygon
    for i in range(n_poly):
        k_corners = counts[i]
        for axis in range(2):
            lo_ext = np.inf
            hi_ext = -np.inf
            for k in range(k_corners):
                lo_ext = min(lo_ext, corners[i, k, axis])
                hi_ext = max(hi_ext, corners[i, k, axis])
            cap = max(cap, int(np.ceil((hi_ext - lo_ext) / widths[i] - 1e-9)))
    pos = np.empty(cap)
    lane_lo = np.empty(cap)
    lane_hi = np.empty(cap)
    lane_len = np.empty(cap)
    conn_hi = np.empty(cap)
    conn_lo = np.empty(cap)
    edge = np.empty(k_pad)
    for i in range(n_poly):
        k_corners = counts[i]
        poly = corners[i, :k_corners]
        w = widths[i]
        cx = 0.0
        cy = 0.0
        for k in range(k_corners):
            cx += poly[k, 0]
            cy += poly[k, 1]
        cx /= k_corners
        cy /= k_corners
        center = (cx, cy)
        # axis-aligned rectangle in canonical order (every regime but "polygons")
        rect = (
            k_corners == 4
            and poly[0, 1] == poly[1, 1]
            and poly[1, 0] == poly[2, 0]
            and poly[2, 1] == poly[3, 1]
            and poly[3, 0] == poly[0, 0]
        )
        # ---------------------------------------------------------------- lawnmowers
        for axis in range(2):
            other = 1 - axis
            lo_ext = np.inf
            hi_ext = -np.inf
            for k in range(k_corners):
                lo_ext = min(lo_ext, poly[k, axis])
                hi_ext = max(hi_ext, poly[k, axis])
            m = max(1, int(np.ceil((hi_ext - lo_ext) / w - 1e-9)))
            lo_oth = poly[0, other]  # rectangle: the extent along the lane axis
            hi_oth = poly[2, other]
            spacing = (hi_ext - lo_ext) / m
            for j in range(m):
                pos[j] = lo_ext + (j + 0.5) * spacing
                if rect:  # what _clip_one returns for an axis-aligned rectangle, without the search
                    lane_lo[j] = lo_oth
                    lane_hi[j] = hi_oth
                elif with_length or j == 0 or j == m - 1:  # exits need only the outer lanes
                    lane_lo[j], lane_hi[j] = _clip_one(poly, axis, pos[j])
            if with_length:
                # per lane and per gap between lanes j, j+1 (along the tops or the bottoms); hypot is
                # symmetric, so the same values serve both flight directions
                for j in range(m):
                    lane_len[j] = lane_hi[j] - lane_lo[j]
                    if j + 1 < m and rect:  # hypot(d, 0) == |d| exactly: the same values, cheaper
                        conn_hi[j] = abs(pos[j + 1] - pos[j])
                        conn_lo[j] = conn_hi[j]
                    elif j + 1 < m:
                        conn_hi[j] = np.hypot(pos[j + 1] - pos[j], lane_hi[j + 1] - lane_hi[j])
                        conn_lo[j] = np.hypot(pos[j + 1] - pos[j], lane_lo[j + 1] - lane_lo[j])
            for k in range(k_corners):
                s_ax = poly[k, axis]
                s_ot = poly[k, other]
                forward = s_ax <= center[axis] + _EPS
                up_first = s_ot <= center[other] + _EPS
                last = m - 1 if forward else 0
                last_up = up_first ^ (m % 2 == 0)
                exits[i, k, axis, axis] = pos[last]
                exits[i, k, axis, other] = lane_hi[last] if last_up else lane_lo[last]
                if not with_length:
                    continue
                # flight order: lane j is lane index j (forward) or m-1-j, flown up iff up_first == (j even)
                first = 0 if forward else m - 1
                begin = lane_lo[first] if up_first else lane_hi[first]
                if axis == 0:
                    dx, dy = pos[first] - poly[k, 0], begin - poly[k, 1]
                else:
                    dx, dy = begin - poly[k, 0], pos[first] - poly[k, 1]
                hop = np.sqrt(dx * dx + dy * dy)
                lanes = 0.0
                conn = 0.0
                up = up_first
                li = first
                for j in range(m):
                    lanes += lane_len[li]
                    if j + 1 < m:
                        # lane li flown up ends at its top; the next lane is flown down from its top
                        gap = li if forward else li - 1
                        conn += conn_hi[gap] if up else conn_lo[gap]
                        li = li + 1 if forward else li - 1
                        up = not up
                lengths[i, k, axis] = hop + lanes + conn
        # ---------------------------------------------------------------- spiral
        for k in range(k_corners):
            exits[i, k, SPIRAL, 0] = cx
            exits[i, k, SPIRAL, 1] = cy
        if not with_length:
            for k in range(k_corners, k_pad):  # padded slots: copies of the last corner's values
                exits[i, k] = exits[i, k_corners - 1]
            continue
        d_max = 0.0
        perimeter = 0.0
        for e in range(k_corners):
            f = e + 1 if e + 1 < k_corners else 0
            ex = poly[f, 0] - poly[e, 0]
            ey = poly[f, 1] - poly[e, 1]
            edge[e] = np.sqrt(ex * ex + ey * ey)
            perimeter += edge[e]
            cross = ex * (cy - poly[e, 1]) - ey * (cx - poly[e, 0])
            d_max = max(d_max, abs(cross) / max(edge[e], _EPS))
        rings = max(1, int(np.ceil(d_max / w - 1e-9)))
        ring_sum = 0.0
        for r in range(rings):
            ring_sum += 1.0 - r / rings
        for k in range(k_corners):
            p = k - 1 if k > 0 else k_corners - 1
            ux, uy = poly[k, 0] - cx, poly[k, 1] - cy
            vx, vy = poly[p, 0] - cx, poly[p, 1] - cy
            steps = 0.0
            for r in range(rings):
                s_now = 1.0 - r / rings
                s_next = 1.0 - (r + 1) / rings if r + 1 < rings else 0.0
                sx = s_next * ux - s_now * vx
                sy = s_next * uy - s_now * vy
                steps += np.sqrt(sx * sx + sy * sy)
            lengths[i, k, SPIRAL] = ring_sum * (perimeter - edge[p]) + steps
        for k in range(k_corners, k_pad):  # padded slots: copies of the last corner's values
            exits[i, k] = exits[i, k_corners - 1]
            lengths[i, k] = lengths[i, k_corners - 1]


def exits_and_lengths(
    corners: np.ndarray,
    sweep_width: float | np.ndarray = 0.01,
    with_length: bool = True,
    out: tuple[np.ndarray, np.ndarray] | None = None,
    counts: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Exit points and coverage lengths of every mode (the entry of mode ``(k, z)`` is corner ``k``).

    One compiled pass per polygon; each polygon's result depends on that polygon alone (its first
    ``counts`` corners), so a batch gives bit for bit the values of its members computed one by one,
    at any padding ``K``.

    :param corners: ``(..., K, 2)`` convex counter-clockwise polygons
    :param sweep_width: sensor footprint ``w``: a number, or an array broadcastable to ``corners.shape[:-2]``
    :param with_length: also compute the coverage lengths
    :param out: C-contiguous float64 arrays ``(..., K, P, 2)`` and ``(..., K, P)`` to write into
    :param counts: ``(...)`` corners of each polygon, or ``None`` (all ``K``); padded slots get the
        values of the polygon's last corner (module doc)
    :return: ``exits (..., K, P, 2)`` and ``lengths (..., K, P)`` (``None`` unless ``with_length``)
    """
    corners = np.asarray(corners, dtype=np.float64)
    if corners.ndim < 2 or corners.shape[-1] != 2:
        raise ValueError(f"corners must have shape (..., K, 2), got {corners.shape}")
    batch, k_corners = corners.shape[:-2], corners.shape[-2]
    widths = np.asarray(sweep_width, dtype=np.float64)
    if not np.all(np.isfinite(widths)) or np.any(widths <= 0):
        raise ValueError(f"sweep_width must be a positive finite number, got {sweep_width!r}")
    widths = np.ascontiguousarray(np.broadcast_to(widths, batch)).reshape(-1)
    checked = check_counts(counts, batch, k_corners)
    flat_counts = (
        np.full(widths.shape[0], k_corners, dtype=np.int64) if checked is None else checked.reshape(-1).copy()
    )
    flat = np.ascontiguousarray(corners.reshape(-1, k_corners, 2))
    if out is not None:
        shapes = ((*batch, k_corners, N_PATTERNS, 2), (*batch, k_corners, N_PATTERNS))
        for arr, shape in zip(out, shapes):
            if arr.shape != shape or arr.dtype != np.float64 or not arr.flags.c_contiguous:
                raise ValueError(f"out arrays must be C-contiguous float64 of shapes {shapes}")
        exits = out[0].reshape(-1, k_corners, N_PATTERNS, 2)
        lengths = out[1].reshape(-1, k_corners, N_PATTERNS)
    else:
        exits = np.empty((flat.shape[0], k_corners, N_PATTERNS, 2))
        lengths = np.empty((flat.shape[0], k_corners, N_PATTERNS)) if with_length else np.empty((0, 0, 0))
    _modes_kernel(flat, widths, flat_counts, with_length, exits, lengths)
    exits = exits.reshape((*batch, k_corners, N_PATTERNS, 2))
    if not with_length:
        return exits, None
    return exits, lengths.reshape((*batch, k_corners, N_PATTERNS))


def mode_points(
    corners: np.ndarray,
    sweep_width: float | np.ndarray = 0.01,
    with_length: bool = True,
    counts: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Entry points, exit points and coverage lengths of every mode.

    :param corners: ``(..., K, 2)`` convex counter-clockwise polygons
    :param sweep_width: sensor footprint ``w`` (a number, or one per polygon: broadcastable to
        ``corners.shape[:-2]``)
    :param with_length: also compute the coverage lengths (not needed by the transit cost model)
    :param counts: ``(...)`` corners of each polygon, or ``None`` (all ``K``; module doc)
    :return: ``entries (..., K, P, 2)``, ``exits (..., K, P, 2)``, ``lengths (..., K, P)`` or ``None``
    """
    corners = np.asarray(corners, dtype=np.float64)
    exits, lengths = exits_and_lengths(corners, sweep_width, with_length, counts=counts)
    entries = np.broadcast_to(corners[..., :, None, :], exits.shape).copy()
    return entries, exits, lengths
