"""Numba kernels of ``mode_dp`` (the exact modes of a fixed order) and the tour cost every solver uses.

Every kernel of the solvers works on ``D`` of shape ``(n, M, n, M)`` (float64, ``D[i, a, j, b]`` =
cost of the leg from area ``i`` in mode ``a`` to area ``j`` in mode ``b``) and integer arrays; none
knows about missions or geometry. A closed tour ``(order, modes)`` costs
``Σ_t D[order[t], modes[t], order[t+1], modes[t+1]]`` cyclically (for ``n = 1`` the single leg is
``D[i, a, i, a]``).

All kernels are compiled with ``cache=True`` so the compile cost is paid once per machine.
"""

from __future__ import annotations

import numpy as np
from numba import njit

INF = np.inf


@njit(cache=True)
def tour_cost(D: np.ndarray, order: np.ndarray, modes: np.ndarray) -> float:
    """Cyclic cost of a tour.

    :param D: ``(n, M, n, M)`` cost tensor
    :param order: ``(n,)`` areas in visiting order
    :param modes: ``(n,)`` mode of each visited area, in visiting order
    :return: the tour's cost
    """
    n = order.shape[0]
    total = 0.0
    for t in range(n):
        u = (t + 1) % n
        total += D[order[t], modes[t], order[u], modes[u]]
    return total


@njit(cache=True)
def mode_dp(D: np.ndarray, order: np.ndarray) -> tuple[float, np.ndarray]:
    """Exact best modes for a fixed order: shortest cycle through the cyclic layered graph.

    For each mode ``a0`` of the first area, a forward min-plus pass over the layers ``order[1:]``
    and the closing leg back to ``(order[0], a0)``; ``O(n · M³)``.

    :param D: ``(n, M, n, M)`` cost tensor
    :param order: ``(n,)`` areas in visiting order (any permutation of a subset works)
    :return: ``(cost, modes)``, ``modes`` ``(n,)`` in visiting order
    """
    n = order.shape[0]
    m = D.shape[1]
    modes = np.zeros(n, dtype=np.int64)
    if n == 1:
        best = INF
        for a in range(m):
            c = D[order[0], a, order[0], a]
            if c < best:
                best = c
                modes[0] = a
        return best, modes
    back = np.zeros((n, m), dtype=np.int64)
    best_back = np.zeros((n, m), dtype=np.int64)
    v = np.empty(m)
    w = np.empty(m)
    best = INF
    for a0 in range(m):
        o0 = order[0]
        o1 = order[1]
        for b in range(m):
            v[b] = D[o0, a0, o1, b]
        for t in range(2, n):
            p = order[t - 1]
            q = order[t]
            for b in range(m):
                w[b] = INF
            for c in range(m):
                vc = v[c]
                for b in range(m):
                    x = vc + D[p, c, q, b]
                    if x < w[b]:
                        w[b] = x
                        back[t, b] = c
            for b in range(m):
                v[b] = w[b]
        last = order[n - 1]
        close = INF
        arg = 0
        for c in range(m):
            x = v[c] + D[last, c, o0, a0]
            if x < close:
                close = x
                arg = c
        if close < best:
            best = close
            best_back[:, :] = back
            modes[0] = a0
            modes[n - 1] = arg
    for t in range(n - 1, 1, -1):
        modes[t - 1] = best_back[t, modes[t]]
    return best, modes
