"""Numba kernels scoring a move of the scalable local search exactly, from at most three segments.

A tour is ``order`` (areas by position) and ``modes`` (mode of each position) on the cost tensor
``D`` ``(n, M, n, M)`` (see :mod:`envs.mode_dp`). A move (2-opt, or-opt,
relocate, and the perturbation's segment swap) rebuilds the cyclic tour from at most three
*segments* of the current one — ``(start position, length, reversed)`` in the new visiting order.
Its cost is computed exactly for one concrete assignment of modes: inside a forward segment every
area keeps its mode, inside a reversed one it takes its *reverse mode* ``rev[i, a]`` (the mode
entered where ``a`` exits, so the segment's own legs keep their length when the geometry allows
it), and the ``win`` areas at each end of every segment — the areas around the changed legs —
re-choose their modes by a min-plus DP over the chain of free areas between fixed ones (the GTSP
part of the move). Interior legs come from prefix sums, so a move costs ``O(M²)`` per free area,
independent of ``n``; a lower bound (every chain leg at its cheapest modes) skips the DP of
hopeless moves.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from envs.mode_dp import mode_dp

INF = np.inf
#: most segments a move is made of, widest window, and most visits of the chain DP
_MAX_SEGS = 3
_MAX_WIN = 4
_MAX_VISITS = _MAX_SEGS * (2 * _MAX_WIN + 2) + 2 * _MAX_WIN + 1


@njit(cache=True)
def prepare(
    D: np.ndarray,
    order: np.ndarray,
    modes: np.ndarray,
    rev: np.ndarray,
    pos: np.ndarray,
    rmode: np.ndarray,
    F: np.ndarray,
    G: np.ndarray,
) -> float:
    """Fill the position index and the prefix sums of a tour; return its cost.

    :param D: ``(n, M, n, M)`` cost tensor
    :param order: ``(n,)`` areas by position
    :param modes: ``(n,)`` mode by position
    :param rev: ``(n, M)`` reverse mode of each (area, mode)
    :param pos: ``(n,)`` out: position of each area
    :param rmode: ``(n,)`` out: reverse mode by position
    :param F: ``(n + 1,)`` out: ``F[t]`` = cost of the legs from position 0 to ``t`` (forward)
    :param G: ``(n + 1,)`` out: same for the reversed legs ``t + 1 → t`` in reverse modes
    :return: the tour's cost ``F[n]``
    """
    n = order.shape[0]
    for t in range(n):
        pos[order[t]] = t
        rmode[t] = rev[order[t], modes[t]]
    F[0] = 0.0
    G[0] = 0.0
    for t in range(n):
        u = t + 1 if t + 1 < n else 0
        F[t + 1] = F[t] + D[order[t], modes[t], order[u], modes[u]]
        G[t + 1] = G[t] + D[order[u], rmode[u], order[t], rmode[t]]
    return F[n]


@njit(cache=True)
def _range_sum(C: np.ndarray, start: int, count: int, n: int) -> float:
    """Sum of ``count`` consecutive legs from position ``start`` (cyclic) out of prefix sums ``C``."""
    if count <= 0:
        return 0.0
    end = start + count
    if end <= n:
        return C[end] - C[start]
    return C[n] - C[start] + C[end - n]


@njit(cache=True)
def _node_pos(s: int, length: int, reverse: bool, j: int, n: int) -> int:
    """Position of the ``j``-th area visited in a segment."""
    return (s + (length - 1 - j if reverse else j)) % n


@njit(cache=True)
def evaluate(
    D: np.ndarray,
    order: np.ndarray,
    modes: np.ndarray,
    rmode: np.ndarray,
    F: np.ndarray,
    G: np.ndarray,
    ss: np.ndarray,
    ll: np.ndarray,
    rr: np.ndarray,
    K: int,
    win: int,
    limit: float,
    v: np.ndarray,
    w: np.ndarray,
    record: bool,
    back: np.ndarray,
    out_modes: np.ndarray,
    vis: np.ndarray,
    dmin: np.ndarray,
) -> float:
    """Exact cost of the tour made of segments ``(ss[k], ll[k], rr[k])``, ``k < K``, with the ``win``
    areas at each end of every segment in their best modes and the others fixed (see the module
    docstring).

    :param D: ``(n, M, n, M)`` cost tensor
    :param order: ``(n,)`` current areas by position
    :param modes: ``(n,)`` current modes by position
    :param rmode: ``(n,)`` reverse modes by position (:func:`prepare`)
    :param F: ``(n + 1,)`` forward prefix sums (:func:`prepare`)
    :param G: ``(n + 1,)`` reversed prefix sums (:func:`prepare`)
    :param ss: ``(3,)`` segment start positions in the current order
    :param ll: ``(3,)`` segment lengths (summing to ``n`` over ``k < K``)
    :param rr: ``(3,)`` whether each segment is visited reversed
    :param K: number of segments (2 or 3)

    :param win: areas re-choosing their modes at each end of a segment (all of a segment of at
        most ``2 win`` areas)
    :param limit: stop early and return ``inf`` once the cost cannot be below it
    :param v: ``(M,)`` work vector
    :param w: ``(M,)`` work vector
    :param record: also write the modes attaining the cost into ``out_modes``
    :param back: ``(_MAX_VISITS, M)`` work array (back pointers, used when ``record``)
    :param out_modes: ``(n,)`` out when ``record``: modes of the new order (by new position)
    :param vis: ``(5, _MAX_VISITS)`` int64 work array (the chain's visits)
    :param dmin: ``(n, n)`` cheapest leg between two areas over all modes (for a lower bound that
        skips the DP of hopeless moves)
    :return: the cost, ``inf`` if not below ``limit``, or ``-1`` if no area keeps a fixed mode (no
        fixed area to cut the cycle at; the caller re-solves the new order's modes instead)
    """
    n = order.shape[0]
    m = D.shape[1]
    k0 = -1
    total = 0.0
    for k in range(K):
        if ll[k] >= 2 * win + 1:
            if k0 < 0:
                k0 = k
            total += _range_sum(G if rr[k] else F, (ss[k] + win) % n, ll[k] - 2 * win - 1, n)
    if k0 < 0:
        return -1.0
    if total >= limit:
        return INF
    # the chain: start fixed at k0's last fixed area, go once around, end at its first fixed area
    va = vis[0]  # area
    vm = vis[1]  # fixed mode, or -1 for a free area
    vj = vis[2]  # 1: a jump over a segment interior (no leg added)
    vp = vis[3]  # position in the new order
    offset = vis[4]
    offset[0] = 0
    for k in range(K):
        offset[k + 1] = offset[k] + ll[k]
    nv = 0
    for step in range(K + 1):
        k = (k0 + step) % K
        s, L, r = ss[k], ll[k], rr[k]
        mm = rmode if r else modes
        j = L - win if step == 0 else 0
        while j < L:
            if step == K and j > win:
                break
            if L <= 2 * win or j < win or j >= L - win:  # free
                p = _node_pos(s, L, r, j, n)
                va[nv], vm[nv], vj[nv], vp[nv] = order[p], -1, 0, offset[k] + j
                nv += 1
                j += 1
                continue
            # j == win: the first fixed area, then a jump to the last one
            p = _node_pos(s, L, r, j, n)
            va[nv], vm[nv], vj[nv], vp[nv] = order[p], mm[p], 0, offset[k] + j
            nv += 1
            if step == K:
                break
            if L - win - 1 > win:
                p = _node_pos(s, L, r, L - win - 1, n)
                va[nv], vm[nv], vj[nv], vp[nv] = order[p], mm[p], 1, offset[k] + L - win - 1
                nv += 1
            j = L - win
    s, L, r = ss[k0], ll[k0], rr[k0]
    p = _node_pos(s, L, r, L - win - 1, n)
    if not record:  # lower bound: every leg of the chain at its cheapest modes
        lb = total
        prev = order[p]
        for t in range(nv):
            if vj[t] == 0:
                lb += dmin[prev, va[t]]
            prev = va[t]
        if lb >= limit:
            return INF
    fixed = True
    pa = order[p]
    pm = rmode[p] if r else modes[p]
    acc = 0.0
    xa = pa
    for t in range(nv):
        y = va[t]
        my = vm[t]
        if vj[t] == 1:
            pa = y
            pm = my
            continue
        if my < 0:
            lo = INF
            if fixed:
                for b in range(m):
                    x = acc + D[pa, pm, y, b]
                    w[b] = x
                    if x < lo:
                        lo = x
            else:
                for b in range(m):
                    w[b] = INF
                for c in range(m):
                    vc = v[c]
                    if vc == INF:
                        continue
                    for b in range(m):
                        x = vc + D[xa, c, y, b]
                        if x < w[b]:
                            w[b] = x
                            if record:
                                back[t, b] = c
                for b in range(m):
                    if w[b] < lo:
                        lo = w[b]
            if lo + total >= limit:
                return INF
            for b in range(m):
                v[b] = w[b]
            xa = y
            fixed = False
        else:
            if fixed:
                acc += D[pa, pm, y, my]
            else:
                best = INF
                arg = 0
                for c in range(m):
                    x = v[c] + D[xa, c, y, my]
                    if x < best:
                        best = x
                        arg = c
                acc = best
                if record:
                    back[t, 0] = arg
            if acc + total >= limit:
                return INF
            fixed = True
            pa = y
            pm = my
    if record:
        for k in range(K):  # interior areas keep their (reverse) modes
            for j in range(ll[k]):
                p = _node_pos(ss[k], ll[k], rr[k], j, n)
                out_modes[offset[k] + j] = rmode[p] if rr[k] else modes[p]
        chosen = -1  # mode of the free area after visit t (walking backwards)
        for t in range(nv - 1, -1, -1):
            if vj[t] == 1:
                chosen = -1
                continue
            if vm[t] >= 0:
                out_modes[vp[t]] = vm[t]
                chosen = back[t, 0] if t > 0 and vm[t - 1] < 0 and vj[t - 1] == 0 else -1
                continue
            out_modes[vp[t]] = chosen
            prev_free = t > 0 and vm[t - 1] < 0 and vj[t - 1] == 0
            chosen = back[t, chosen] if prev_free else -1
    return acc + total


@njit(cache=True)
def _build(
    order: np.ndarray, ss: np.ndarray, ll: np.ndarray, rr: np.ndarray, K: int, out: np.ndarray
) -> None:
    """Write the new order made of the segments into ``out``."""
    n = order.shape[0]
    o = 0
    for k in range(K):
        for j in range(ll[k]):
            out[o] = order[_node_pos(ss[k], ll[k], rr[k], j, n)]
            o += 1


@njit(cache=True)
def apply_move(
    D: np.ndarray,
    tour: tuple,
    segs: tuple,
    K: int,
    win: int,
    new: np.ndarray,
    new_modes: np.ndarray,
    dmin: np.ndarray,
) -> float:
    """Write the order made of the segments ``segs = (ss, ll, rr)`` of the tour
    ``tour = (order, modes, rmode, F, G)`` (see :func:`prepare`) and the modes :func:`evaluate`
    chose into ``new`` and ``new_modes`` (the full mode DP when no segment has 3 areas); return its
    cost."""
    cur, md, rmode, F, G = tour
    ss, ll, rr = segs
    m = D.shape[1]
    _build(cur, ss, ll, rr, K, new)
    v = np.empty(m)
    w = np.empty(m)
    back = np.zeros((_MAX_VISITS, m), dtype=np.int64)
    vis = np.zeros((5, _MAX_VISITS), dtype=np.int64)
    x = evaluate(D, cur, md, rmode, F, G, ss, ll, rr, K, win, INF, v, w, True, back, new_modes, vis, dmin)
    if x == -1.0:
        x, best = mode_dp(D, new)
        new_modes[:] = best
    return x
