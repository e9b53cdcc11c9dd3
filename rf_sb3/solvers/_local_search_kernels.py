"""Numba kernels of the scalable local search: neighbour-list moves scored by an exact incremental cost.

A tour is ``order`` (areas by position) and ``modes`` (mode of each position) on the cost tensor
``D`` ``(n, M, n, M)`` (see :mod:`rf_sb3.solvers._kernels`). A move (2-opt, or-opt, relocate, and
the perturbation's segment swap) rebuilds the cyclic tour from at most three *segments* of the
current one — ``(start position, length, reversed)`` in the new visiting order. Its cost is
computed exactly for one concrete assignment of modes: inside a forward segment every area keeps
its mode, inside a reversed one it takes its *reverse mode* ``rev[i, a]`` (the mode entered where
``a`` exits, so the segment's own legs keep their length when the geometry allows it), and the
``win`` areas at each end of every segment — the areas around the changed legs — re-choose their
modes by a min-plus DP over the chain of free areas between fixed ones (the GTSP part of the
move). Interior legs come from prefix sums, so a move costs ``O(M²)`` per free area, independent
of ``n``; a lower bound (every chain leg at its cheapest modes) skips the DP of hopeless moves. A
move is applied, with the modes the DP chose, only if its cost is below the current one, so the
cost never goes up; at the end of a descent the modes of the whole order are re-solved by the
exact mode DP (:func:`rf_sb3.solvers._kernels.mode_dp`), which can only lower it further.

Moves are generated from neighbour lists (``neigh[a]``: the ``k`` nearest areas of ``a``) so that
one of the legs a move creates joins ``a`` to a candidate; areas are processed from a queue with
don't-look bits (an area leaves the queue when no move from it improves, and re-enters when a leg
next to it changes). One pass is ``O(n · k · max_seg · win · M²)``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from rf_sb3.solvers._kernels import mode_dp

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
def _set_two_opt(i: int, L: int, n: int, ss: np.ndarray, ll: np.ndarray, rr: np.ndarray) -> None:
    """Segments of the 2-opt move reversing the ``L`` areas from position ``i`` (cyclic)."""
    ss[0], ll[0], rr[0] = (i + L) % n, n - L, False
    ss[1], ll[1], rr[1] = i, L, True


@njit(cache=True)
def _set_or_opt(
    s: int, L: int, g: int, reverse: bool, n: int, ss: np.ndarray, ll: np.ndarray, rr: np.ndarray
) -> None:
    """Segments of the or-opt move putting the ``L`` areas from position ``s`` between positions
    ``g`` and ``g + 1`` (``g`` outside ``s - 1 .. s + L - 1``), reversed if ``reverse``."""
    e = (s + L - 1) % n
    ss[0], ll[0], rr[0] = (e + 1) % n, (g - e) % n, False
    ss[1], ll[1], rr[1] = s, L, reverse
    ss[2], ll[2], rr[2] = (g + 1) % n, (s - 1 - g) % n, False


@njit(cache=True)
def _push(area: int, queue: np.ndarray, queued: np.ndarray, qtail: int, n: int) -> int:
    if not queued[area]:
        queued[area] = True
        queue[qtail % n] = area
        qtail += 1
    return qtail


@njit(cache=True)
def apply_move(
    D: np.ndarray,
    cur: np.ndarray,
    md: np.ndarray,
    rmode: np.ndarray,
    F: np.ndarray,
    G: np.ndarray,
    ss: np.ndarray,
    ll: np.ndarray,
    rr: np.ndarray,
    K: int,
    win: int,
    new: np.ndarray,
    new_modes: np.ndarray,
    dmin: np.ndarray,
) -> float:
    """Write the order made of the segments and the modes :func:`evaluate` chose into ``new`` and
    ``new_modes`` (the full mode DP when no segment has 3 areas); return its cost."""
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


@njit(cache=True)
def _wake_segment_ends(
    cur: np.ndarray, ss: np.ndarray, ll: np.ndarray, K: int, queue: np.ndarray, queued: np.ndarray, qtail: int
) -> int:
    n = cur.shape[0]
    for k in range(K):
        if ll[k] > 0:
            qtail = _push(cur[ss[k]], queue, queued, qtail, n)
            qtail = _push(cur[(ss[k] + ll[k] - 1) % n], queue, queued, qtail, n)
    return qtail


@njit(cache=True)
def descend(
    D: np.ndarray,
    order: np.ndarray,
    modes: np.ndarray,
    rev: np.ndarray,
    neigh: np.ndarray,
    dmin: np.ndarray,
    active: np.ndarray,
    max_seg: int,
    use_2opt: bool,
    max_moves: int,
    final_dp: bool,
    win: int,
) -> tuple[float, np.ndarray, np.ndarray, int]:
    """First-improvement descent over 2-opt and or-opt moves on neighbour lists, from a tour.

    When no move improves (and ``final_dp``), the modes are re-solved by the full mode DP; if that
    lowers the cost the areas whose mode changed are woken and the descent goes on.

    :param D: ``(n, M, n, M)`` cost tensor, ``n ≥ 5``
    :param order: ``(n,)`` start order (not modified)
    :param modes: ``(n,)`` its modes by position (not modified)
    :param rev: ``(n, M)`` reverse mode of each (area, mode)
    :param neigh: ``(n, k)`` candidate neighbours of each area
    :param dmin: ``(n, n)`` cheapest leg between two areas over all modes
    :param active: ``(n,)`` areas to start from (don't-look bits off for the others)
    :param max_seg: longest or-opt segment (1 = relocate only)
    :param use_2opt: include 2-opt moves
    :param max_moves: cap on applied moves
    :param final_dp: re-solve the modes exactly at the end (``O(n · M³)``)
    :param win: areas re-choosing their modes at each end of a moved segment (``1 ≤ win ≤ 4``)
    :return: ``(cost, order, modes, n_moves)``; the cost is never above the start's, and with
        ``final_dp`` the returned modes are optimal for the returned order
    """
    n = order.shape[0]
    m = D.shape[1]
    cur = order.copy()
    md = modes.copy()
    pos = np.empty(n, dtype=np.int64)
    rmode = np.empty(n, dtype=np.int64)
    F = np.empty(n + 1)
    G = np.empty(n + 1)
    cost = prepare(D, cur, md, rev, pos, rmode, F, G)
    ss = np.empty(_MAX_SEGS, dtype=np.int64)
    ll = np.empty(_MAX_SEGS, dtype=np.int64)
    rr = np.empty(_MAX_SEGS, dtype=np.bool_)
    v = np.empty(m)
    w = np.empty(m)
    back = np.empty((_MAX_VISITS, m), dtype=np.int64)
    vis = np.zeros((5, _MAX_VISITS), dtype=np.int64)
    new = np.empty(n, dtype=np.int64)
    new_modes = np.empty(n, dtype=np.int64)
    queue = np.empty(n, dtype=np.int64)
    queued = np.zeros(n, dtype=np.bool_)
    qhead = 0
    qtail = 0
    for t in range(n):
        if active[cur[t]]:
            qtail = _push(cur[t], queue, queued, qtail, n)
    moves = 0
    kk = neigh.shape[1]
    while moves < max_moves:
        if qhead == qtail:  # local optimum of the moves: re-solve the modes exactly
            if not final_dp:
                break
            dp_cost, dp_modes = mode_dp(D, cur)
            if not dp_cost < cost - 1e-10 * max(1.0, cost):
                break
            for t in range(n):
                if dp_modes[t] != md[t]:
                    for d in range(-1, 2):
                        qtail = _push(cur[(t + d) % n], queue, queued, qtail, n)
            md[:] = dp_modes
            cost = prepare(D, cur, md, rev, pos, rmode, F, G)
            continue
        a = queue[qhead % n]
        qhead += 1
        queued[a] = False
        limit = cost - 1e-10 * max(1.0, cost)
        found = False
        K = 0
        for ci in range(kk):
            c = neigh[a, ci]
            p = pos[a]
            q = pos[c]
            if use_2opt:
                for kind in range(2):
                    if kind == 0:  # new leg a -> c: reverse p+1 .. q
                        i = (p + 1) % n
                        L = (q - p) % n
                    else:  # new leg c -> a: reverse q .. p-1
                        i = q
                        L = (p - q) % n
                    if L < 2 or L > n - 2:
                        continue
                    _set_two_opt(i, L, n, ss, ll, rr)
                    x = evaluate(
                        D,
                        cur,
                        md,
                        rmode,
                        F,
                        G,
                        ss,
                        ll,
                        rr,
                        2,
                        win,
                        limit,
                        v,
                        w,
                        False,
                        back,
                        new_modes,
                        vis,
                        dmin,
                    )
                    if x == -1.0:
                        _build(cur, ss, ll, rr, 2, new)
                        x = mode_dp(D, new)[0]
                    if x < limit:
                        found = True
                        K = 2
                        break
                if found:
                    break
            for L in range(1, max_seg + 1):
                if L > n - 3:
                    break
                for kind in range(4):
                    if L == 1 and kind >= 2:
                        break
                    # 0: [a ..] after c (c -> a); 1: [.. a] before c (a -> c)
                    # 2: [a ..] reversed before c (a -> c); 3: [.. a] reversed after c (c -> a)
                    if kind == 0 or kind == 2:
                        s = p
                    else:
                        s = (p - L + 1) % n
                    g = q if kind == 0 or kind == 3 else (q - 1) % n
                    if (q - s) % n < L:  # c inside the segment
                        continue
                    if (g - s + 1) % n <= L:  # gap next to or inside the segment
                        continue
                    _set_or_opt(s, L, g, kind >= 2, n, ss, ll, rr)
                    x = evaluate(
                        D,
                        cur,
                        md,
                        rmode,
                        F,
                        G,
                        ss,
                        ll,
                        rr,
                        3,
                        win,
                        limit,
                        v,
                        w,
                        False,
                        back,
                        new_modes,
                        vis,
                        dmin,
                    )
                    if x == -1.0:
                        _build(cur, ss, ll, rr, 3, new)
                        x = mode_dp(D, new)[0]
                    if x < limit:
                        found = True
                        K = 3
                        break
                if found:
                    break
            if found:
                break
        if not found:
            continue
        qtail = _wake_segment_ends(cur, ss, ll, K, queue, queued, qtail)
        qtail = _push(a, queue, queued, qtail, n)
        apply_move(D, cur, md, rmode, F, G, ss, ll, rr, K, win, new, new_modes, dmin)
        cur[:] = new
        md[:] = new_modes
        cost = prepare(D, cur, md, rev, pos, rmode, F, G)
        moves += 1
    return cost, cur, md, moves


@njit(cache=True)
def kick(
    D: np.ndarray,
    order: np.ndarray,
    modes: np.ndarray,
    rev: np.ndarray,
    dmin: np.ndarray,
    p: int,
    a: int,
    b: int,
    win: int,
) -> tuple[float, np.ndarray, np.ndarray]:
    """A local double bridge: swap the adjacent segments ``order[p+1 .. p+a]`` and
    ``order[p+a+1 .. p+b]`` (positions cyclic, ``1 ≤ a < b < n``); the areas at the three changed
    legs re-choose their modes as in a move.

    :return: ``(cost, order, modes)`` of the new tour (order: the moved segments first, so the
        areas at the changed legs are at new positions ``n - 1, 0, b - a - 1, b - a, b - 1, b``)
    """
    n = order.shape[0]
    pos = np.empty(n, dtype=np.int64)
    rmode = np.empty(n, dtype=np.int64)
    F = np.empty(n + 1)
    G = np.empty(n + 1)
    prepare(D, order, modes, rev, pos, rmode, F, G)
    ss = np.empty(_MAX_SEGS, dtype=np.int64)
    ll = np.empty(_MAX_SEGS, dtype=np.int64)
    rr = np.zeros(_MAX_SEGS, dtype=np.bool_)
    ss[0], ll[0] = (p + a + 1) % n, b - a
    ss[1], ll[1] = (p + 1) % n, a
    ss[2], ll[2] = (p + b + 1) % n, n - b
    new = np.empty(n, dtype=np.int64)
    new_modes = np.empty(n, dtype=np.int64)
    cost = apply_move(D, order, modes, rmode, F, G, ss, ll, rr, 3, win, new, new_modes, dmin)
    return cost, new, new_modes
