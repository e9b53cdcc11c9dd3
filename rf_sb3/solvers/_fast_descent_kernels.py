"""Numba kernels of the scalable local search: a first-improvement descent on neighbour lists.

Moves (2-opt, or-opt of 1 to ``max_seg`` areas, forward or reversed) are generated from neighbour
lists (``neigh[a]``: the ``k`` nearest areas of ``a``) so that one of the legs a move creates joins
``a`` to a candidate, and scored exactly by :mod:`rf_sb3.solvers._move_eval_kernels`. A move is
applied, with the modes its scoring chose, only if its cost is below the current one, so the cost
never goes up; at the end of a descent the modes of the whole order are re-solved by the exact
mode DP (:func:`envs.mode_dp.mode_dp`), which can only lower it further. Areas
are processed from a queue with don't-look bits (an area leaves the queue when no move from it
improves, and re-enters when a leg next to it changes). One pass is
``O(n · k · max_seg · win · M²)``.

Inside the descent a tour travels as the tuple ``tour = (order, modes, rmode, F, G)`` of
:func:`rf_sb3.solvers._move_eval_kernels.prepare`'s arrays, a move as ``segs = (ss, ll, rr)``, and
the scoring's work arrays as ``work = (v, w, back, new_modes, vis, new)``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from envs.mode_dp import mode_dp
from rf_sb3.solvers._move_eval_kernels import _MAX_SEGS, _MAX_VISITS, _build, apply_move, evaluate, prepare

INF = np.inf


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
    :param order: ``(n,)`` initial order (not modified)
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
    :return: ``(cost, order, modes, n_moves)``; the cost is never above the initial order's, and with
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
        apply_move(D, (cur, md, rmode, F, G), (ss, ll, rr), K, win, new, new_modes, dmin)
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
    cost = apply_move(D, (order, modes, rmode, F, G), (ss, ll, rr), 3, win, new, new_modes, dmin)
    return cost, new, new_modes
