"""Seeded, vectorised mission generators for the ``paper``, ``large``, ``dense`` and ``polygons`` regimes.

All generators draw every mission of a batch in lock step (one numpy call per area slot and try),
so a batched env can draw thousands of fresh missions per reset. The same ``(regime, n, count,
seed)`` gives the same missions bit for bit.

* ``paper``: centers uniform in the unit square, half-side ``r ~ U[0.01, 0.03]``, axis-aligned
  squares; a draw is rejected (and redrawn) when the square leaves the unit square or overlaps an
  earlier one (the paper's dataset section).
* ``large``: the same with ``r ~ U[0.04, 0.09]``.
* ``dense``: a jittered grid of ``g = ceil(sqrt(n))`` cells per side; ``n`` distinct cells are drawn,
  each holds one square of side ``U[0.55, 0.9]`` times the cell, at a uniform offset inside it.
* ``polygons``: random convex quadrilaterals of the paper's size: four corners on a circle of radius
  ``r ~ U[0.01, 0.03]`` around a uniform center at sorted uniform angles (every gap below pi, so the
  center is inside); rejected when outside the unit square or when the circles overlap.
"""

from __future__ import annotations

import numpy as np

from envs.mission import Mission

REGIMES: tuple[str, ...] = ("paper", "large", "dense", "polygons")
_RADIUS = {"paper": (0.01, 0.03), "large": (0.04, 0.09), "polygons": (0.01, 0.03)}
_TRIES_PER_SLOT = 200
_RESTARTS = 50


def _check_args(regime: str, n: int, count: int) -> None:
    if regime not in REGIMES:
        raise ValueError(f"unknown regime {regime!r}; choose one of {list(REGIMES)}")
    if int(n) != n or n < 1:
        raise ValueError(f"n (areas per mission) must be a positive integer, got {n!r}")
    if int(count) != count or count < 0:
        raise ValueError(f"count must be a non-negative integer, got {count!r}")


def _square_corners(c: np.ndarray, r: np.ndarray) -> np.ndarray:
    """``(..., 2), (...) -> (..., 4, 2)`` axis-aligned squares, corner 0 bottom-left, CCW."""
    sx = np.array([-1.0, 1.0, 1.0, -1.0])
    sy = np.array([-1.0, -1.0, 1.0, 1.0])
    return np.stack([c[..., None, 0] + sx * r[..., None], c[..., None, 1] + sy * r[..., None]], axis=-1)


def _draw_slot(
    regime: str, rng: np.random.Generator, prev_centers: np.ndarray, prev_radii: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray]:
    """One try of the next area of ``R`` missions: a candidate each and whether it fits.

    :param prev_centers: ``(R, t, 2)`` the areas placed so far
    :param prev_radii: ``(R, t)``
    :return: centers ``(R, 2)``, radii ``(R,)``, corner angles ``(R, 4)`` (``"polygons"``; else
        ``None``) and ``ok (R,)``: inside the unit square and clear of the placed areas
    """
    r_lo, r_hi = _RADIUS[regime]
    size = prev_radii.shape[0]
    c = rng.uniform(0.0, 1.0, size=(size, 2))
    r = rng.uniform(r_lo, r_hi, size=size)
    if regime == "polygons":
        th = np.sort(rng.uniform(0.0, 2 * np.pi, size=(size, 4)), axis=-1)
        gaps = np.diff(np.concatenate([th, th[:, :1] + 2 * np.pi], axis=-1), axis=-1)
        ok = gaps.max(axis=-1) < np.pi
        pts = c[:, None, :] + r[:, None, None] * np.stack([np.cos(th), np.sin(th)], axis=-1)
        ok &= np.all((pts >= 0.0) & (pts <= 1.0), axis=(1, 2))
        d = np.linalg.norm(prev_centers - c[:, None, :], axis=-1)
        ok &= np.all(d >= prev_radii + r[:, None], axis=1)
        return c, r, th, ok
    # elementwise over the two axes (faster than reductions over a length-2 axis)
    lo, hi = c - r[:, None], c + r[:, None]
    ok = (lo[:, 0] >= 0.0) & (lo[:, 1] >= 0.0) & (hi[:, 0] <= 1.0) & (hi[:, 1] <= 1.0)
    d = np.maximum(np.abs(prev_centers[..., 0] - c[:, None, 0]), np.abs(prev_centers[..., 1] - c[:, None, 1]))
    ok &= (d >= prev_radii + r[:, None]).all(axis=1)
    return c, r, None, ok


def _polygon_corners(centers: np.ndarray, radii: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """``(..., 2), (...), (..., 4) -> (..., 4, 2)`` corners at sorted angles, corner 0 the bottom-left-most."""
    pts = centers[..., None, :] + radii[..., None, None] * np.stack([np.cos(angles), np.sin(angles)], axis=-1)
    # angles are sorted: counter-clockwise; roll so corner 0 is the bottom-left-most.
    first = np.lexsort((pts[..., 0], pts[..., 1]))[..., 0]
    idx = (first[..., None] + np.arange(4)) % 4
    return np.take_along_axis(pts, idx[..., None], axis=-2)


def _rejection_sample(regime: str, n: int, count: int, rng: np.random.Generator) -> np.ndarray:
    """Sequential rejection sampling shared by the ``paper``, ``large`` and ``polygons`` regimes.

    :return: ``(count, n, 4, 2)`` corners
    """
    polygons = regime == "polygons"
    out = np.zeros((count, n, 4, 2))
    todo = np.arange(count)
    for _ in range(_RESTARTS):
        if todo.size == 0:
            return out
        b = todo.size
        centers = np.zeros((b, n, 2))
        radii = np.zeros((b, n))
        angles = np.zeros((b, n, 4))
        failed = np.zeros(b, dtype=bool)
        for t in range(n):
            pending = np.flatnonzero(~failed)
            for _try in range(_TRIES_PER_SLOT):
                if pending.size == 0:
                    break
                c, r, th, ok = _draw_slot(regime, rng, centers[pending, :t], radii[pending, :t])
                acc = pending[ok]
                centers[acc, t] = c[ok]
                radii[acc, t] = r[ok]
                if polygons:
                    angles[acc, t] = th[ok]
                pending = pending[~ok]
            failed[pending] = True
        done = ~failed
        corners = _polygon_corners(centers, radii, angles) if polygons else _square_corners(centers, radii)
        out[todo[done]] = corners[done]
        todo = todo[failed]
    raise ValueError(
        f"regime {regime!r}: could not place {n} non-overlapping areas in the unit square "
        f"(too many areas for this regime's sizes)"
    )


def _dense(n: int, count: int, rng: np.random.Generator) -> np.ndarray:
    g = int(np.ceil(np.sqrt(n)))
    cell = 1.0 / g
    cells = np.argsort(rng.random((count, g * g)), axis=1)[:, :n]
    gx, gy = cells % g, cells // g
    side = rng.uniform(0.55, 0.9, size=(count, n)) * cell
    off = rng.random((count, n, 2)) * (cell - side)[..., None]
    lo = np.stack([gx * cell, gy * cell], axis=-1) + off
    half = side / 2
    return _square_corners(lo + half[..., None], half)


def make_corners(regime: str, n: int, count: int, rng: np.random.Generator) -> np.ndarray:
    """Draw ``count`` missions of ``n`` areas as a corner array.

    :param regime: one of :data:`REGIMES`
    :param n: areas per mission
    :param count: number of missions
    :param rng: numpy generator (consumed)
    :return: ``(count, n, 4, 2)`` float64 corners, valid for :class:`Mission`
    """
    _check_args(regime, n, count)
    if regime == "dense":
        return _dense(n, count, rng)
    return _rejection_sample(regime, n, count, rng)


def make_missions(
    regime: str, n: int, count: int, seed: int | None = None, sweep_width: float = 0.01
) -> list[Mission]:
    """Seeded missions of one regime.

    :param regime: ``"paper"``, ``"large"``, ``"dense"`` or ``"polygons"``
    :param n: areas per mission
    :param count: number of missions
    :param seed: seed of ``numpy.random.default_rng``; the same seed gives the same missions
    :param sweep_width: sensor footprint ``w`` stored in each mission
    """
    corners = make_corners(regime, n, count, np.random.default_rng(seed))
    return [Mission(c, sweep_width=sweep_width, validate=False) for c in corners]
