"""Min-plus (tropical) products of mode vectors and leg matrices, the algebra of the mode DPs.

``D`` is the ``(n, M, n, M)`` cost tensor; ``E(p, q) = D[p, :, q, :]`` is the ``(M, M)`` leg matrix
from area ``p`` to area ``q``. A *vector* ``(M,)`` holds the cheapest cost per mode of one area, a
*transfer matrix* ``(M, M)`` the cheapest path cost between the modes of a segment's two ends.
In the min-plus product ``(A ⊗ B)[b, c] = min_d A[b, d] + B[d, c]``; its identity has ``0`` on the
diagonal and ``inf`` elsewhere. Every loop order is fixed, so the results are reproducible bit for
bit.
"""

from __future__ import annotations

import numpy as np
from numba import njit

INF = np.inf


@njit(cache=True)
def set_identity(T: np.ndarray) -> None:
    """``T`` ``(M, M)`` ← the min-plus identity (``0`` on the diagonal, ``inf`` elsewhere)."""
    m = T.shape[0]
    for b in range(m):
        for c in range(m):
            T[b, c] = 0.0 if b == c else INF


@njit(cache=True, inline="always")
def vec_leg(v: np.ndarray, D: np.ndarray, p: int, q: int, out: np.ndarray) -> None:
    """``out[b] = min_c v[c] + D[p, c, q, b]`` (row vector ``(M,)`` ⊗ leg matrix ``E(p, q)``)."""
    m = v.shape[0]
    for b in range(m):
        out[b] = INF
    for c in range(m):
        vc = v[c]
        if vc == INF:
            continue
        for b in range(m):
            x = vc + D[p, c, q, b]
            if x < out[b]:
                out[b] = x


@njit(cache=True)
def leg_vec(D: np.ndarray, p: int, q: int, w: np.ndarray, out: np.ndarray) -> None:
    """``out[c] = min_b D[p, c, q, b] + w[b]`` (leg matrix ``E(p, q)`` ⊗ column vector ``(M,)``)."""
    m = w.shape[0]
    for c in range(m):
        best = INF
        for b in range(m):
            x = D[p, c, q, b] + w[b]
            if x < best:
                best = x
        out[c] = best


@njit(cache=True)
def vec_mat(v: np.ndarray, T: np.ndarray, out: np.ndarray) -> None:
    """``out[b] = min_c v[c] + T[c, b]`` (row vector ``(M,)`` ⊗ transfer matrix ``(M, M)``)."""
    m = v.shape[0]
    for b in range(m):
        out[b] = INF
    for c in range(m):
        vc = v[c]
        if vc == INF:
            continue
        for b in range(m):
            x = vc + T[c, b]
            if x < out[b]:
                out[b] = x


@njit(cache=True)
def mat_leg(T: np.ndarray, D: np.ndarray, p: int, q: int, out: np.ndarray) -> None:
    """``out = T ⊗ E(p, q)``: ``out[b, c] = min_d T[b, d] + D[p, d, q, c]`` (a segment grown at its end)."""
    m = T.shape[0]
    for b in range(m):
        for c in range(m):
            out[b, c] = INF
        for d in range(m):
            t0 = T[b, d]
            if t0 == INF:
                continue
            for c in range(m):
                x = t0 + D[p, d, q, c]
                if x < out[b, c]:
                    out[b, c] = x


@njit(cache=True)
def leg_mat(D: np.ndarray, p: int, q: int, T: np.ndarray, out: np.ndarray) -> None:
    """``out = E(p, q) ⊗ T``: ``out[b, c] = min_d D[p, b, q, d] + T[d, c]`` (a segment grown at its start)."""
    m = T.shape[0]
    for b in range(m):
        for c in range(m):
            out[b, c] = INF
        for d in range(m):
            t0 = D[p, b, q, d]
            for c in range(m):
                x = t0 + T[d, c]
                if x < out[b, c]:
                    out[b, c] = x


@njit(cache=True)
def vec_dot(y: np.ndarray, z: np.ndarray) -> float:
    """``min_b y[b] + z[b]``: the cheapest way to join a forward and a backward vector."""
    total = INF
    for b in range(y.shape[0]):
        x = y[b] + z[b]
        if x < total:
            total = x
    return total


@njit(cache=True)
def vec_mat_vec(u: np.ndarray, R: np.ndarray, w: np.ndarray) -> float:
    """``min_{b, c} u[b] + R[b, c] + w[c]`` (summed left to right)."""
    m = u.shape[0]
    total = INF
    for b in range(m):
        ub = u[b]
        if ub == INF:
            continue
        for c in range(m):
            x = ub + R[b, c] + w[c]
            if x < total:
                total = x
    return total
