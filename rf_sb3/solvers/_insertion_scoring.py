"""Insertion scoring of the exact polish: the exact cost of a tour with one segment moved elsewhere.

With the anchor ``order[0]`` held in mode ``a0``, :func:`prefix_suffix` gives the cheapest path from
the anchor to every position per mode (forward vectors ``P``) and from every position back to it
(backward vectors ``Q``). A segment with transfer matrix ``T`` put between areas ``a`` and ``b``
then costs ``min`` over modes of ``P``-side vector ⊗ leg ⊗ ``T`` ⊗ leg ⊗ ``Q``-side vector
(:func:`insertion_cost`), in ``O(M²)``; the scans grow the vectors one leg per position. Every
product is a min-plus product of :mod:`rf_sb3.solvers._minplus`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from rf_sb3.solvers._minplus import leg_vec, vec_dot, vec_leg, vec_mat

INF = np.inf


@njit(cache=True)
def prefix_suffix(D: np.ndarray, order: np.ndarray, a0: int, P: np.ndarray, Q: np.ndarray) -> None:
    """Forward vectors ``P[t]`` (cheapest path from ``(order[0], a0)`` to ``order[t]`` per mode) and
    backward vectors ``Q[t]`` (cheapest path from ``order[t]`` per mode back to ``(order[0], a0)``),
    ``Q[n]`` being the anchor itself."""
    n = order.shape[0]
    m = D.shape[1]
    for b in range(m):
        P[0, b] = INF
        Q[n, b] = INF
    P[0, a0] = 0.0
    Q[n, a0] = 0.0
    for t in range(1, n):
        vec_leg(P[t - 1], D, order[t - 1], order[t], P[t])
    for t in range(n - 1, 0, -1):
        nxt = order[(t + 1) % n]
        leg_vec(D, order[t], nxt, Q[t + 1], Q[t])


@njit(cache=True)
def insertion_cost(
    u: np.ndarray,
    D: np.ndarray,
    a: int,
    first: int,
    T: np.ndarray,
    last: int,
    b: int,
    w: np.ndarray,
    vecs: np.ndarray,
) -> float:
    """Exact cost of the tour with a segment put between areas ``a`` and ``b``.

    :param u: ``(M,)`` cheapest path from the anchor to ``a``, per mode of ``a``
    :param first: the segment's first area (entered from ``a``)
    :param T: ``(M, M)`` the segment's transfer matrix, ``first`` to ``last``
    :param last: the segment's last area (left for ``b``)
    :param w: ``(M,)`` cheapest path from ``b`` back to the anchor, per mode of ``b``
    :param vecs: ``(7, M)`` work vectors (rows 0 to 2 are overwritten)
    """
    y, y2, z = vecs[0], vecs[1], vecs[2]
    vec_leg(u, D, a, first, y)
    vec_mat(y, T, y2)
    leg_vec(D, last, b, w, z)
    return vec_dot(y2, z)


@njit(cache=True)
def first_insertion(
    D: np.ndarray,
    order: np.ndarray,
    s: int,
    e: int,
    first: int,
    last: int,
    T: np.ndarray,
    P: np.ndarray,
    Q: np.ndarray,
    near: np.ndarray,
    limit: float,
    vecs: np.ndarray,
) -> tuple[float, int]:
    """The first insertion of the segment ``order[s .. e]`` (ends ``first``, ``last``, transfer
    matrix ``T``) after another position ``p`` costing below ``limit``: ``p = e + 1 .. n - 1``
    first (the path from ``order[s - 1]`` to ``order[p]`` grows with ``p``), then
    ``p = s - 2 .. 0`` (scanned backwards; the path from ``order[p + 1]`` back to the anchor grows
    as ``p`` falls). Only insertions creating a leg to a candidate neighbour are scored.

    :param vecs: ``(7, M)`` work vectors (rows 0 to 4 are overwritten)
    :return: ``(cost, p)``, or ``(inf, -1)`` if none
    """
    n = order.shape[0]
    v, vn = vecs[3], vecs[4]
    if e + 1 <= n - 1:
        vec_leg(P[s - 1], D, order[s - 1], order[e + 1], v)
        for p in range(e + 1, n):
            if p > e + 1:
                vec_leg(v, D, order[p - 1], order[p], vn)
                v[:] = vn
            nxt = order[(p + 1) % n]
            if not (near[order[p], first] or near[last, nxt]):
                continue
            total = insertion_cost(v, D, order[p], first, T, last, nxt, Q[p + 1], vecs)
            if total < limit:
                return total, p
    if s - 2 >= 0:
        leg_vec(D, order[s - 1], order[(e + 1) % n], Q[e + 1], v)
        for p in range(s - 2, -1, -1):
            if p < s - 2:
                leg_vec(D, order[p + 1], order[p + 2], v, vn)
                v[:] = vn
            if not (near[order[p], first] or near[last, order[p + 1]]):
                continue
            total = insertion_cost(P[p], D, order[p], first, T, last, order[p + 1], v, vecs)
            if total < limit:
                return total, p
    return INF, -1
