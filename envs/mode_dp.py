"""The mode DP: exact best modes (entry corner, pattern) of every area for a fixed visiting order.

One definition serves the env's solved heads (``envs.batch``: ``solved_heads=("start", "pattern")``),
the policy's episode player and every solver of ``rf_sb3.solvers`` (which imports these kernels).

A mode is ``a = corner * P + pattern`` (``M = K * P`` of them). The solvers work on the cost tensor
``D`` of shape ``(n, M, n, M)`` (float64, ``D[i, a, j, b]`` = cost of the leg from area ``i`` in mode
``a`` to area ``j`` in mode ``b``, :func:`envs.costs.mode_cost_tensor`). A closed tour
``(order, modes)`` costs ``Σ_t D[order[t], modes[t], order[t+1], modes[t+1]]`` cyclically (for
``n = 1`` the single leg is ``D[i, a, i, a]``).

The core, :func:`cycle_dp`, works on the legs of one order only, ``L`` of shape ``(n, M, M)``:
``L[t, c, b]`` is the cost from visit ``t`` in mode ``c`` to visit ``t + 1`` (cyclically) in mode
``b``. :func:`mode_dp` gathers ``L`` from ``D``; :func:`visits_mode_dp` builds it from the mode
geometry of a batch of missions (``O(n · M²)`` legs instead of an ``n² · M²`` tensor per mission),
with modes that are not allowed priced ``inf``.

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
def cycle_dp(L: np.ndarray, modes: np.ndarray) -> float:
    """Exact best modes of one order from its legs: shortest cycle through the cyclic layered graph.

    For each mode ``a0`` of the first visit, a forward min-plus pass over the visits ``1 .. n-1``
    and the closing leg back to ``(0, a0)``; ``O(n · M³)``. Ties keep the lowest mode index.

    :param L: ``(n, M, M)`` legs, ``L[t, c, b]`` from visit ``t`` in mode ``c`` to visit
        ``(t + 1) % n`` in mode ``b`` (for ``n = 1``, ``L[0, a, a]`` is the mode's cost)
    :param modes: ``(n,)`` int64 output: the best mode of each visit
    :return: the best cycle's cost
    """
    n = L.shape[0]
    m = L.shape[1]
    modes[:] = 0
    if n == 1:
        best = INF
        for a in range(m):
            c = L[0, a, a]
            if c < best:
                best = c
                modes[0] = a
        return best
    back = np.zeros((n, m), dtype=np.int64)
    best_back = np.zeros((n, m), dtype=np.int64)
    v = np.empty(m)
    w = np.empty(m)
    best = INF
    for a0 in range(m):
        for b in range(m):
            v[b] = L[0, a0, b]
        for t in range(2, n):
            for b in range(m):
                w[b] = INF
            for c in range(m):
                vc = v[c]
                for b in range(m):
                    x = vc + L[t - 1, c, b]
                    if x < w[b]:
                        w[b] = x
                        back[t, b] = c
            for b in range(m):
                v[b] = w[b]
        close = INF
        arg = 0
        for c in range(m):
            x = v[c] + L[n - 1, c, a0]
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
    return best


@njit(cache=True)
def mode_dp(D: np.ndarray, order: np.ndarray) -> tuple[float, np.ndarray]:
    """Exact best modes for a fixed order on the cost tensor (:func:`cycle_dp` of its legs).

    :param D: ``(n, M, n, M)`` cost tensor
    :param order: ``(n,)`` areas in visiting order (any permutation of a subset works)
    :return: ``(cost, modes)``, ``modes`` ``(n,)`` in visiting order
    """
    n = order.shape[0]
    m = D.shape[1]
    L = np.empty((n, m, m))
    for t in range(n):
        i = order[t]
        j = order[(t + 1) % n]
        for c in range(m):
            for b in range(m):
                L[t, c, b] = D[i, c, j, b]
    modes = np.zeros(n, dtype=np.int64)
    best = cycle_dp(L, modes)
    return best, modes


@njit(cache=True)
def visits_mode_dp(
    entries: np.ndarray,
    exits: np.ndarray,
    extra: np.ndarray,
    allowed: np.ndarray,
    orders: np.ndarray,
    sizes: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Exact best modes of ``B`` orders from the missions' mode geometry, mission by mission.

    A leg's cost is the cost tensor's: ``‖entry(j, b) − exit(i, a)‖₂ + extra(j, b)``; a mode that
    is not allowed is never chosen (its legs cost ``inf``; a row with no allowed mode somewhere
    costs ``inf``).

    :param entries: ``(B, N, M, 2)`` entry point of every mode of every area
    :param exits: ``(B, N, M, 2)`` exit point of every mode
    :param extra: ``(B, N, M)`` the cost model's mode cost (zeros for none)
    :param allowed: ``(B, N, M)`` bool, the modes each area may take
    :param orders: ``(B, T)`` int64 areas in visiting order (the first ``sizes[r]`` entries are real)
    :param sizes: ``(B,)`` int64 visits of each row (``1 <= sizes[r] <= T``)
    :return: ``costs (B,)`` float64 and ``modes (B, T)`` int64 (zeros after each row's visits)
    """
    bsz = orders.shape[0]
    m = entries.shape[2]
    costs = np.empty(bsz)
    modes = np.zeros(orders.shape, dtype=np.int64)
    for r in range(bsz):
        n = sizes[r]
        L = np.empty((n, m, m))
        for t in range(n):
            i = orders[r, t]
            j = orders[r, (t + 1) % n]
            for c in range(m):
                ex = exits[r, i, c, 0]
                ey = exits[r, i, c, 1]
                for b in range(m):
                    if allowed[r, i, c] and allowed[r, j, b]:
                        dx = entries[r, j, b, 0] - ex
                        dy = entries[r, j, b, 1] - ey
                        L[t, c, b] = np.sqrt(dx * dx + dy * dy) + extra[r, j, b]
                    else:
                        L[t, c, b] = INF
        costs[r] = cycle_dp(L, modes[r, :n])
    return costs, modes
