"""Numba kernel of ``exact``: Held-Karp over areas x modes for one class of root modes.

Works on the cost tensor ``D`` ``(n, M, n, M)`` (see :mod:`envs.mode_dp`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

INF = np.inf


@njit(cache=True)
def held_karp_class(
    D: np.ndarray, init: np.ndarray, init_arg: np.ndarray, rep: int, upper: float, f: np.ndarray
) -> tuple[float, np.ndarray, np.ndarray]:
    """Held-Karp for one class of root modes; the root is area 0.

    The tour starts at area 0 in some mode of the class, visits areas ``1 .. n-1`` and closes with a
    leg into the class representative ``rep``; every mode of a class has the same incoming column
    up to a constant, which is folded into ``init``. State ``f[S, j, b]``: cheapest path from the
    root through the set ``S`` of non-root areas (bit ``j`` = area ``j + 1``), ending in area
    ``j + 1`` in mode ``b``. States above ``upper`` are pruned (costs are non-negative, so this
    never removes a path of an optimal tour when ``upper`` ≥ the optimum).

    :param D: ``(n, M, n, M)`` cost tensor, ``n ≥ 2``
    :param init: ``(n-1, M)`` cost of the first leg from the root into ``(j + 1, b)``
    :param init_arg: ``(n-1, M)`` root mode attaining ``init``
    :param rep: the class representative (root mode whose incoming column closes the tour)
    :param upper: prune bound (``inf`` for none)
    :param f: ``(2^(n-1), n-1, M)`` work array (overwritten)
    :return: ``(cost, order, modes)``; ``cost = inf`` if every state was pruned
    """
    n = D.shape[0]
    m = D.shape[1]
    k = n - 1
    full = (1 << k) - 1
    f[:, :, :] = INF
    for j in range(k):
        for b in range(m):
            f[1 << j, j, b] = init[j, b]
    for s in range(1, full + 1):
        for j in range(k):
            if not (s >> j) & 1:
                continue
            for b in range(m):
                val = f[s, j, b]
                if val > upper:
                    continue
                for j2 in range(k):
                    if (s >> j2) & 1:
                        continue
                    s2 = s | (1 << j2)
                    for b2 in range(m):
                        x = val + D[j + 1, b, j2 + 1, b2]
                        if x < f[s2, j2, b2]:
                            f[s2, j2, b2] = x
    best = INF
    bj = -1
    bb = -1
    for j in range(k):
        for b in range(m):
            x = f[full, j, b] + D[j + 1, b, 0, rep]
            if x < best:
                best = x
                bj = j
                bb = b
    if bj < 0 or best == INF:
        return INF, np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64)
    order, modes = _backtrack(D, f, init_arg, bj, bb)
    return best, order, modes


@njit(cache=True)
def _backtrack(
    D: np.ndarray, f: np.ndarray, init_arg: np.ndarray, bj: int, bb: int
) -> tuple[np.ndarray, np.ndarray]:
    """The tour of :func:`held_karp_class`'s table ``f``, walked back from its last area ``bj + 1``
    in mode ``bb`` (each step: the predecessor state whose cost plus the leg matches best).

    :return: ``(order, modes)``
    """
    n = D.shape[0]
    m = D.shape[1]
    k = n - 1
    order = np.zeros(n, dtype=np.int64)
    modes = np.zeros(n, dtype=np.int64)
    s = (1 << k) - 1
    j = bj
    b = bb
    for t in range(n - 1, 0, -1):
        order[t] = j + 1
        modes[t] = b
        if t == 1:
            break
        s_prev = s & ~(1 << j)
        target = f[s, j, b]
        arg_val = INF
        pj = -1
        pb = -1
        for j2 in range(k):
            if not (s_prev >> j2) & 1:
                continue
            for b2 in range(m):
                x = f[s_prev, j2, b2] + D[j2 + 1, b2, j + 1, b]
                if abs(x - target) < arg_val:
                    arg_val = abs(x - target)
                    pj = j2
                    pb = b2
        s = s_prev
        j = pj
        b = pb
    order[0] = 0
    modes[0] = init_arg[j, b]
    return order, modes
