"""Cleaning and checking one polygon ring for the planner: duplicates, collinear vertices,
self-intersection, convexity, and the optional convex-hull / bounding-box replacements.

All functions work in a planar metric frame (the unit square of a :class:`GeoFrame`) and raise
``ValueError`` with a message *without* the feature's name; the GeoJSON reader prefixes it.

Rules:

* the closing vertex (equal to the first) and consecutive repeated vertices are dropped;
* a vertex whose turn is numerically straight (``|sin| ≤ 1e-9`` or a cross product at or below
  the mission's strict-convexity threshold) is dropped, so the polygon changes by well under a
  micrometre of a kilometre-sized mission;
* a boundary that doubles back on itself, or two non-adjacent edges that touch or cross, is
  *self-intersecting*: an error;
* fewer than 3 vertices left, or zero area: an *empty* (degenerate) polygon: an error;
* a polygon with a reflex vertex is *not convex*: an error for ``shape="exact"``; ``shape="hull"``
  plans its convex hull instead (a superset: the vehicle also covers the hull's extra area), and
  ``shape="box"`` plans the axis-aligned bounding rectangle (always 4 corners; also a superset).
"""

from __future__ import annotations

import numpy as np

SHAPES: tuple[str, ...] = ("exact", "hull", "box")
_SIN_TOL = 1e-9
_CROSS_TOL = 2e-10  # above envs.mission's strict-convexity threshold (1e-10)


def _cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))


def signed_area(ring: np.ndarray) -> float:
    """Shoelace signed area of a ring (``(V, 2)``, not closed); positive when counter-clockwise."""
    x, y = ring[:, 0], ring[:, 1]
    return 0.5 * float((x * np.roll(y, -1) - np.roll(x, -1) * y).sum())


def drop_duplicates(ring: np.ndarray) -> np.ndarray:
    """Remove the closing vertex and consecutive repeats of a ring ``(V, 2)``."""
    keep = [ring[0]]
    for p in ring[1:]:
        if not np.array_equal(p, keep[-1]):
            keep.append(p)
    while len(keep) > 1 and np.array_equal(keep[0], keep[-1]):
        keep.pop()
    return np.asarray(keep, dtype=np.float64)


def _on_segment(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> bool:
    return min(a[0], b[0]) <= p[0] <= max(a[0], b[0]) and min(a[1], b[1]) <= p[1] <= max(a[1], b[1])


def segments_touch(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray) -> bool:
    """Whether the closed segments ``ab`` and ``cd`` share at least one point."""
    d1, d2 = _cross(c, d, a), _cross(c, d, b)
    d3, d4 = _cross(a, b, c), _cross(a, b, d)
    if ((d1 > 0 > d2) or (d1 < 0 < d2)) and ((d3 > 0 > d4) or (d3 < 0 < d4)):
        return True
    return (
        (d1 == 0 and _on_segment(a, c, d))
        or (d2 == 0 and _on_segment(b, c, d))
        or (d3 == 0 and _on_segment(c, a, b))
        or (d4 == 0 and _on_segment(d, a, b))
    )


def find_self_intersection(ring: np.ndarray) -> tuple[int, int] | None:
    """The first pair of non-adjacent edges ``(i, j)`` that touch or cross, or ``None``.

    Edge ``i`` joins vertex ``i`` to vertex ``i + 1`` (cyclically).
    """
    v = ring.shape[0]
    for i in range(v):
        a, b = ring[i], ring[(i + 1) % v]
        for j in range(i + 2, v):
            if i == 0 and j == v - 1:
                continue  # adjacent through the closing vertex
            if segments_touch(a, b, ring[j], ring[(j + 1) % v]):
                return i, j
    return None


def drop_collinear(ring: np.ndarray) -> np.ndarray:
    """Remove numerically straight vertices; raise if the boundary doubles back on itself.

    :raises ValueError: ``self-intersecting`` for a spike (an edge going back along the previous one)
    """
    pts = list(ring)
    changed = True
    while changed and len(pts) >= 3:
        changed = False
        for j in range(len(pts)):
            prev, cur, nxt = pts[j - 1], pts[j], pts[(j + 1) % len(pts)]
            e1, e2 = cur - prev, nxt - cur
            cr = float(e1[0] * e2[1] - e1[1] * e2[0])
            norm = float(np.linalg.norm(e1) * np.linalg.norm(e2))
            if abs(cr) <= max(_SIN_TOL * norm, _CROSS_TOL):
                if float(e1 @ e2) < 0:
                    raise ValueError(f"self-intersecting: the boundary doubles back at vertex {j}")
                del pts[j]
                changed = True
                break
    return np.asarray(pts, dtype=np.float64).reshape(-1, 2)


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Counter-clockwise convex hull (Andrew's monotone chain), collinear points dropped."""
    pts = sorted({(float(x), float(y)) for x, y in points})
    if len(pts) < 3:
        return np.asarray(pts, dtype=np.float64).reshape(-1, 2)

    def half(seq: list[tuple[float, float]]) -> list[tuple[float, float]]:
        out: list[tuple[float, float]] = []
        for p in seq:
            while len(out) >= 2 and _cross(np.array(out[-2]), np.array(out[-1]), np.array(p)) <= 0:
                out.pop()
            out.append(p)
        return out

    lower, upper = half(pts), half(pts[::-1])
    return np.asarray(lower[:-1] + upper[:-1], dtype=np.float64)


def reflex_vertex(ring: np.ndarray) -> int | None:
    """Index of the first vertex turning against the ring's orientation, or ``None`` if convex."""
    sign = 1.0 if signed_area(ring) > 0 else -1.0
    v = ring.shape[0]
    for j in range(v):
        if sign * _cross(ring[j - 1], ring[j], ring[(j + 1) % v]) < 0:
            return j
    return None


def is_convex(ring: np.ndarray) -> bool:
    """Whether a valid ring (one :func:`clean_polygon` accepts with some ``shape``) is convex as it is.

    :param ring: ``(V, 2)`` vertices, closed or not, either orientation
    """
    return reflex_vertex(drop_collinear(drop_duplicates(np.asarray(ring, dtype=np.float64)))) is None


def clean_polygon(ring: np.ndarray, shape: str = "exact") -> np.ndarray:
    """Turn one exterior ring into a strictly convex polygon the planner accepts.

    :param ring: ``(V, 2)`` vertices in a planar frame, closed or not, either orientation
    :param shape: ``"exact"`` (must be convex), ``"hull"`` (convex hull) or ``"box"`` (bounding box)
    :return: ``(K, 2)`` strictly convex polygon (orientation as given for ``"exact"``, CCW otherwise)
    :raises ValueError: ``empty``, ``self-intersecting`` or ``not convex``, with the vertex or edges
    """
    if shape not in SHAPES:
        raise ValueError(f"unknown shape {shape!r}; choose one of {list(SHAPES)}")
    ring = drop_duplicates(np.asarray(ring, dtype=np.float64))
    if ring.shape[0] < 3:
        raise ValueError(f"empty polygon: {ring.shape[0]} distinct vertices (at least 3 needed)")
    sv = np.linalg.svd(ring - ring.mean(axis=0), compute_uv=False)
    if sv[-1] <= max(1e-9 * sv[0], 1e-12):
        raise ValueError("empty polygon: zero area (all vertices on one line)")
    hit = find_self_intersection(ring)
    if hit is not None:
        raise ValueError(f"self-intersecting: edges {hit[0]} and {hit[1]} touch or cross")
    ring = drop_collinear(ring)
    if ring.shape[0] < 3 or abs(signed_area(ring)) <= _CROSS_TOL:
        raise ValueError("empty polygon: zero area (all vertices on one line)")
    if shape == "box":
        lo, hi = ring.min(axis=0), ring.max(axis=0)
        return np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
    j = reflex_vertex(ring)
    if j is None:
        return ring
    if shape == "hull":
        return drop_collinear(convex_hull(ring))
    raise ValueError(
        f"not convex (reflex vertex {j}); split it into convex parts, or plan its convex hull "
        "(shape='hull', CLI --shape hull) or bounding box (shape='box')"
    )
