"""Numba kernel of ``nearest``: a greedy order over areas and modes on the cost tensor ``D``."""

from __future__ import annotations

import numpy as np
from numba import njit

INF = np.inf


@njit(cache=True)
def nearest_neighbour(D: np.ndarray, first_area: int, first_mode: int) -> np.ndarray:
    """Greedy order: from the current exit, go to the unvisited area whose cheapest mode is nearest.

    :param D: ``(n, M, n, M)`` cost tensor
    :param first_area: the area visited first
    :param first_mode: its mode (fixes the first exit)
    :return: ``(n,)`` order
    """
    n = D.shape[0]
    m = D.shape[1]
    order = np.empty(n, dtype=np.int64)
    used = np.zeros(n, dtype=np.bool_)
    order[0] = first_area
    used[first_area] = True
    cur = first_area
    cur_mode = first_mode
    for t in range(1, n):
        best = INF
        bj = -1
        bm = 0
        for j in range(n):
            if used[j]:
                continue
            for b in range(m):
                x = D[cur, cur_mode, j, b]
                if x < best:
                    best = x
                    bj = j
                    bm = b
        order[t] = bj
        used[bj] = True
        cur = bj
        cur_mode = bm
    return order
