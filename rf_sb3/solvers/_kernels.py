"""Numba kernels of the learning-free solvers, on the mode cost tensor only.

Every kernel works on ``D`` of shape ``(n, M, n, M)`` (float64, ``D[i, a, j, b]`` = cost of the leg
from area ``i`` in mode ``a`` to area ``j`` in mode ``b``) and integer arrays; none knows about
missions or geometry. A closed tour ``(order, modes)`` costs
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


@njit(cache=True)
def mode_dp_batch(D: np.ndarray, orders: np.ndarray) -> np.ndarray:
    """:func:`mode_dp` costs of many orders of the same mission.

    :param D: ``(n, M, n, M)`` cost tensor
    :param orders: ``(B, n)`` orders
    :return: ``(B,)`` costs
    """
    out = np.empty(orders.shape[0])
    for r in range(orders.shape[0]):
        out[r] = mode_dp(D, orders[r])[0]
    return out


# --------------------------------------------------------------------------------------------
# Held-Karp over areas x modes
# --------------------------------------------------------------------------------------------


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
    order = np.zeros(n, dtype=np.int64)
    modes = np.zeros(n, dtype=np.int64)
    if bj < 0 or best == INF:
        return INF, order, modes
    s = full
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
    return best, order, modes


# --------------------------------------------------------------------------------------------
# Local search over the order, every move scored with exact mode DP (anchor-mode decomposition)
# --------------------------------------------------------------------------------------------


@njit(cache=True)
def _vec_mat(v: np.ndarray, D: np.ndarray, p: int, q: int, out: np.ndarray) -> None:
    """``out[b] = min_c v[c] + D[p, c, q, b]`` (min-plus row vector x leg matrix)."""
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
def _mat_vec(D: np.ndarray, p: int, q: int, w: np.ndarray, out: np.ndarray) -> None:
    """``out[c] = min_b D[p, c, q, b] + w[b]`` (leg matrix x min-plus column vector)."""
    m = w.shape[0]
    for c in range(m):
        best = INF
        for b in range(m):
            x = D[p, c, q, b] + w[b]
            if x < best:
                best = x
        out[c] = best


@njit(cache=True)
def _vec_tmat(v: np.ndarray, T: np.ndarray, out: np.ndarray) -> None:
    """``out[b] = min_c v[c] + T[c, b]`` for a transfer matrix ``T``."""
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
def _prefix_suffix(D: np.ndarray, order: np.ndarray, a0: int, P: np.ndarray, Q: np.ndarray) -> None:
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
        _vec_mat(P[t - 1], D, order[t - 1], order[t], P[t])
    for t in range(n - 1, 0, -1):
        nxt = order[(t + 1) % n]
        _mat_vec(D, order[t], nxt, Q[t + 1], Q[t])


@njit(cache=True)
def _apply_reverse(order: np.ndarray, i: int, j: int) -> None:
    while i < j:
        tmp = order[i]
        order[i] = order[j]
        order[j] = tmp
        i += 1
        j -= 1


@njit(cache=True)
def _apply_move_segment(order: np.ndarray, s: int, seg_len: int, p: int, rev: bool) -> None:
    """Move ``order[s : s + seg_len]`` (reversed if ``rev``) to just after the element at ``p``."""
    n = order.shape[0]
    seg = order[s : s + seg_len].copy()
    if rev:
        seg = seg[::-1].copy()
    rest = np.empty(n - seg_len, dtype=order.dtype)
    r = 0
    for t in range(n):
        if t < s or t >= s + seg_len:
            rest[r] = order[t]
            r += 1
    # position of element order[p] in rest
    pos = p if p < s else p - seg_len
    out = np.empty(n, dtype=order.dtype)
    o = 0
    for t in range(pos + 1):
        out[o] = rest[t]
        o += 1
    for t in range(seg_len):
        out[o] = seg[t]
        o += 1
    for t in range(pos + 1, n - seg_len):
        out[o] = rest[t]
        o += 1
    order[:] = out


@njit(cache=True)
def _activate(active: np.ndarray, order: np.ndarray, positions: np.ndarray) -> None:
    n = order.shape[0]
    for t in positions:
        active[order[t % n]] = True


@njit(cache=True)
def _improve_once(
    D: np.ndarray,
    order: np.ndarray,
    a0: int,
    cost: float,
    max_seg: int,
    use_2opt: bool,
    eps: float,
    active: np.ndarray,
    near: np.ndarray,
) -> float:
    """Look for one improving move with ``order[0]`` as anchor in mode ``a0``; apply it in place.

    Moves starting at position ``s`` (or-opt of segments ``order[s : s + L]``, ``L = 1 .. max_seg``,
    forward or reversed, to any other place — ``L = 1`` is relocate — then 2-opt reversals
    ``order[s .. j]``) are tried only for areas marked in ``active`` (don't-look bits, indexed by
    area); a start without an improving move is unmarked, and the areas at the ends of the edges a
    move changes are marked. The anchor's mode is held at ``a0`` (the optimal mode of the current
    order) while the other modes are re-optimised exactly, so a move reported as improving truly
    improves the exact mode-DP cost. A move is scored only if one of the legs it creates joins an
    area to one of its candidate neighbours (``near[i, j]``: ``j`` is a candidate of ``i``).

    :return: the new cost with the anchor in mode ``a0`` if a move was applied, else ``inf``
    """
    n = order.shape[0]
    m = D.shape[1]
    P = np.empty((n, m))
    Q = np.empty((n + 1, m))
    _prefix_suffix(D, order, a0, P, Q)
    limit = cost - eps
    v = np.empty(m)
    vn = np.empty(m)
    y = np.empty(m)
    y2 = np.empty(m)
    z = np.empty(m)
    Tf = np.empty((m, m))
    Tr = np.empty((m, m))
    Tn = np.empty((m, m))
    R = np.empty((m, m))
    u = np.empty(m)
    w = np.empty(m)
    for s in range(1, n):
        if not active[order[s]]:
            continue
        # ---- or-opt / relocate of order[s : s + L]
        for L in range(1, max_seg + 1):
            e = s + L - 1
            if e > n - 1 or L > n - 2:
                break
            # transfer matrices of the segment, forward (X_s .. X_e) and reversed (X_e .. X_s)
            if L == 1:
                for b in range(m):
                    for c in range(m):
                        Tf[b, c] = 0.0 if b == c else INF
                        Tr[b, c] = Tf[b, c]
            else:
                # Tf <- Tf ⊗ E(X_{e-1}, X_e)
                for b in range(m):
                    for c in range(m):
                        Tn[b, c] = INF
                    for d in range(m):
                        t0 = Tf[b, d]
                        if t0 == INF:
                            continue
                        for c in range(m):
                            x = t0 + D[order[e - 1], d, order[e], c]
                            if x < Tn[b, c]:
                                Tn[b, c] = x
                Tf[:, :] = Tn
                # Tr <- E(X_e, X_{e-1}) ⊗ Tr
                for b in range(m):
                    for c in range(m):
                        Tn[b, c] = INF
                    for d in range(m):
                        t0 = D[order[e], b, order[e - 1], d]
                        for c in range(m):
                            x = t0 + Tr[d, c]
                            if x < Tn[b, c]:
                                Tn[b, c] = x
                Tr[:, :] = Tn
            n_orient = 1 if L == 1 else 2
            after = order[(e + 1) % n]  # X_{e+1}, the anchor when e = n - 1
            for orient in range(n_orient):
                first = order[s] if orient == 0 else order[e]
                last = order[e] if orient == 0 else order[s]
                T = Tf if orient == 0 else Tr
                # insertion after p, p in e+1 .. n-1
                if e + 1 <= n - 1:
                    _vec_mat(P[s - 1], D, order[s - 1], after, v)
                    for p in range(e + 1, n):
                        if p > e + 1:
                            _vec_mat(v, D, order[p - 1], order[p], vn)
                            v[:] = vn
                        if not (near[order[p], first] or near[last, order[(p + 1) % n]]):
                            continue
                        _vec_mat(v, D, order[p], first, y)
                        _vec_tmat(y, T, y2)
                        _mat_vec(D, last, order[(p + 1) % n], Q[p + 1], z)
                        total = INF
                        for b in range(m):
                            x = y2[b] + z[b]
                            if x < total:
                                total = x
                        if total < limit:
                            _activate(active, order, np.array([s - 1, s, e, e + 1, p, p + 1]))
                            _apply_move_segment(order, s, L, p, orient == 1)
                            return total
                # insertion after p, p in 0 .. s-2 (scan backwards, w over modes of X_{p+1})
                if s - 2 >= 0:
                    _mat_vec(D, order[s - 1], after, Q[e + 1], v)
                    for p in range(s - 2, -1, -1):
                        if p < s - 2:
                            _mat_vec(D, order[p + 1], order[p + 2], v, vn)
                            v[:] = vn
                        if not (near[order[p], first] or near[last, order[p + 1]]):
                            continue
                        _vec_mat(P[p], D, order[p], first, y)
                        _vec_tmat(y, T, y2)
                        _mat_vec(D, last, order[p + 1], v, z)
                        total = INF
                        for b in range(m):
                            x = y2[b] + z[b]
                            if x < total:
                                total = x
                        if total < limit:
                            _activate(active, order, np.array([s - 1, s, e, e + 1, p, p + 1]))
                            _apply_move_segment(order, s, L, p, orient == 1)
                            return total
        if use_2opt and s < n - 1:
            total = _two_opt_from(D, order, s, P, Q, limit, R, Tn, u, w, active, near)
            if total < INF:
                return total
        active[order[s]] = False
    return INF


@njit(cache=True)
def _two_opt_from(
    D: np.ndarray,
    order: np.ndarray,
    i: int,
    P: np.ndarray,
    Q: np.ndarray,
    limit: float,
    R: np.ndarray,
    Tn: np.ndarray,
    u: np.ndarray,
    w: np.ndarray,
    active: np.ndarray,
    near: np.ndarray,
) -> float:
    """2-opt moves reversing ``order[i .. j]`` for ``j = i+1 .. n-1``; applies the first improving one.

    Only reversals creating a leg to a candidate neighbour are scored, and the scan ends at the
    last such ``j`` (the reversed-segment matrix is built incrementally up to it).

    :return: the new cost if a move was applied, else ``inf``
    """
    n = order.shape[0]
    m = D.shape[1]
    last_j = -1
    for j in range(i + 1, n):
        if near[order[i - 1], order[j]] or near[order[i], order[(j + 1) % n]]:
            last_j = j
    for b in range(m):
        for c in range(m):
            R[b, c] = 0.0 if b == c else INF
    for j in range(i + 1, last_j + 1):
        # R <- E(X_j, X_{j-1}) ⊗ R : reversed path X_j -> ... -> X_i
        for b in range(m):
            for c in range(m):
                Tn[b, c] = INF
            for d in range(m):
                t0 = D[order[j], b, order[j - 1], d]
                for c in range(m):
                    x = t0 + R[d, c]
                    if x < Tn[b, c]:
                        Tn[b, c] = x
        R[:, :] = Tn
        if not (near[order[i - 1], order[j]] or near[order[i], order[(j + 1) % n]]):
            continue
        _vec_mat(P[i - 1], D, order[i - 1], order[j], u)
        _mat_vec(D, order[i], order[(j + 1) % n], Q[j + 1], w)
        total = INF
        for b in range(m):
            ub = u[b]
            if ub == INF:
                continue
            for c in range(m):
                x = ub + R[b, c] + w[c]
                if x < total:
                    total = x
        if total < limit:
            _activate(active, order, np.array([i - 1, i, j, j + 1]))
            _apply_reverse(order, i, j)
            return total
    return INF


@njit(cache=True)
def descent(
    D: np.ndarray,
    order: np.ndarray,
    max_seg: int,
    use_2opt: bool,
    anchors: int,
    max_moves: int,
    active: np.ndarray,
    near: np.ndarray,
) -> tuple[float, np.ndarray, np.ndarray, int]:
    """Local search to a local optimum over the order, with exact mode DP.

    Moves are accepted on their exact cost with the anchor held in its mode; when no move improves,
    the modes are re-solved exactly (:func:`mode_dp`) — if that changes the anchor's mode for the
    better the search goes on with the same anchor (its neighbours re-marked active), otherwise the
    tour is rotated by ``n // anchors`` positions to put another area first, and the old anchor
    and its two neighbours on each side are re-marked active (their moves were restricted by the
    anchor); the search stops after ``anchors`` consecutive anchors without improvement or after
    ``max_moves`` applied moves.

    :param D: ``(n, M, n, M)`` cost tensor
    :param order: ``(n,)`` start order (not modified)
    :param max_seg: longest or-opt segment
    :param use_2opt: include 2-opt moves
    :param anchors: anchors tried without improvement before stopping
    :param max_moves: cap on applied moves
    :param active: ``(n,)`` don't-look bits by area (``True`` = try moves from it; copied)
    :param near: ``(n, n)`` candidate-neighbour matrix (all ``True``: every move is scored)
    :return: ``(cost, order, modes, n_moves)``
    """
    n = order.shape[0]
    cur = order.copy()
    act = active.copy()
    cost, modes = mode_dp(D, cur)
    if n <= 3:
        return cost, cur, modes, 0
    eps = 1e-12 * max(1.0, abs(cost))
    fails = 0
    moves = 0
    shift = max(1, n // max(1, anchors))
    a0 = modes[0]
    while fails < anchors and moves < max_moves:
        total = _improve_once(D, cur, a0, cost, max_seg, use_2opt, eps, act, near)
        if total < INF:
            cost = total  # exact for the anchor held in mode a0; re-solved below
            moves += 1
            fails = 0
            continue
        new_cost, modes = mode_dp(D, cur)
        if new_cost < cost - eps:  # a better anchor mode: keep the anchor, try again
            cost = new_cost
            a0 = modes[0]
            for d in range(-2, 3):
                act[cur[d % n]] = True
            continue
        cost = new_cost
        fails += 1
        cur = np.roll(cur, -shift)
        modes = np.roll(modes, -shift)
        a0 = modes[0]
        old = n - shift
        for d in range(-2, 3):
            act[cur[(old + d) % n]] = True
    cost, modes = mode_dp(D, cur)
    return cost, cur, modes, moves


# --------------------------------------------------------------------------------------------
# Nearest neighbour over modes
# --------------------------------------------------------------------------------------------


@njit(cache=True)
def nearest_neighbour(D: np.ndarray, start: int, start_mode: int) -> np.ndarray:
    """Greedy order: from the current exit, go to the unvisited area whose cheapest mode is nearest.

    :param D: ``(n, M, n, M)`` cost tensor
    :param start: first area
    :param start_mode: its mode (fixes the first exit)
    :return: ``(n,)`` order
    """
    n = D.shape[0]
    m = D.shape[1]
    order = np.empty(n, dtype=np.int64)
    used = np.zeros(n, dtype=np.bool_)
    order[0] = start
    used[start] = True
    cur = start
    cur_mode = start_mode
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
