"""Numba kernels of ``local_search``'s exact polish: or-opt and 2-opt scored with every mode re-optimised.

A move is scored exactly by the anchor-mode decomposition: with ``order[0]`` (the anchor) held in
mode ``a0``, forward vectors ``P[t]`` and backward vectors ``Q[t]`` (:mod:`rf_sb3.solvers._insertion_scoring`) give the
cheapest paths from and back to the anchor per mode, and a moved segment is priced by its transfer
matrix (min-plus products in :mod:`rf_sb3.solvers._minplus`). One pass is ``O(n²)`` moves. Works on
the cost tensor ``D`` ``(n, M, n, M)`` (see :mod:`envs.mode_dp`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from envs.mode_dp import mode_dp
from rf_sb3.solvers._insertion_scoring import first_insertion, prefix_suffix
from rf_sb3.solvers._minplus import leg_mat, leg_vec, mat_leg, set_identity, vec_leg, vec_mat_vec

INF = np.inf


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
def _or_opt_from(
    D: np.ndarray,
    order: np.ndarray,
    s: int,
    max_seg: int,
    limit: float,
    active: np.ndarray,
    near: np.ndarray,
    work: tuple,
) -> float:
    """Or-opt of ``order[s : s + L]``, ``L = 1 .. max_seg`` (``L = 1`` is relocate), forward or
    reversed, to any other place; applies the first move costing below ``limit``.

    :param work: ``(P, Q, vecs, mats)``: the anchor's forward and backward vectors, ``(7, M)`` work
        vectors and ``(4, M, M)`` work matrices (rows 0 to 2: forward, reversed and scratch
        transfer matrices of the segment)
    :return: the new cost if a move was applied, else ``inf``
    """
    n = order.shape[0]
    P, Q, vecs, mats = work
    Tf, Tr, Tn = mats[0], mats[1], mats[2]
    for L in range(1, max_seg + 1):
        e = s + L - 1
        if e > n - 1 or L > n - 2:
            break
        # transfer matrices of the segment, forward (X_s .. X_e) and reversed (X_e .. X_s)
        if L == 1:
            set_identity(Tf)
            set_identity(Tr)
        else:
            mat_leg(Tf, D, order[e - 1], order[e], Tn)  # Tf <- Tf ⊗ E(X_{e-1}, X_e)
            Tf[:, :] = Tn
            leg_mat(D, order[e], order[e - 1], Tr, Tn)  # Tr <- E(X_e, X_{e-1}) ⊗ Tr
            Tr[:, :] = Tn
        for orient in range(1 if L == 1 else 2):
            first = order[s] if orient == 0 else order[e]
            last = order[e] if orient == 0 else order[s]
            T = Tf if orient == 0 else Tr
            total, p = first_insertion(D, order, s, e, first, last, T, P, Q, near, limit, vecs)
            if p >= 0:
                _activate(active, order, np.array([s - 1, s, e, e + 1, p, p + 1]))
                _apply_move_segment(order, s, L, p, orient == 1)
                return total
    return INF


@njit(cache=True)
def _two_opt_from(
    D: np.ndarray, order: np.ndarray, i: int, limit: float, active: np.ndarray, near: np.ndarray, work: tuple
) -> float:
    """2-opt moves reversing ``order[i .. j]`` for ``j = i+1 .. n-1``; applies the first one
    costing below ``limit``.

    Only reversals creating a leg to a candidate neighbour are scored, and the scan ends at the
    last such ``j`` (the reversed-segment matrix is built incrementally up to it).

    :param work: as for :func:`_or_opt_from` (vector rows 5 and 6, matrix rows 2 and 3 used)
    :return: the new cost if a move was applied, else ``inf``
    """
    n = order.shape[0]
    P, Q, vecs, mats = work
    Tn, R = mats[2], mats[3]
    u, w = vecs[5], vecs[6]
    last_j = -1
    for j in range(i + 1, n):
        if near[order[i - 1], order[j]] or near[order[i], order[(j + 1) % n]]:
            last_j = j
    set_identity(R)
    for j in range(i + 1, last_j + 1):
        leg_mat(D, order[j], order[j - 1], R, Tn)  # R <- E(X_j, X_{j-1}) ⊗ R: reversed X_j .. X_i
        R[:, :] = Tn
        if not (near[order[i - 1], order[j]] or near[order[i], order[(j + 1) % n]]):
            continue
        vec_leg(P[i - 1], D, order[i - 1], order[j], u)
        leg_vec(D, order[i], order[(j + 1) % n], Q[j + 1], w)
        total = vec_mat_vec(u, R, w)
        if total < limit:
            _activate(active, order, np.array([i - 1, i, j, j + 1]))
            _apply_reverse(order, i, j)
            return total
    return INF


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

    Moves starting at position ``s`` (or-opt, :func:`_or_opt_from`, then 2-opt,
    :func:`_two_opt_from`) are tried only for areas marked in ``active`` (don't-look bits, indexed by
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
    prefix_suffix(D, order, a0, P, Q)
    limit = cost - eps
    work = (P, Q, np.empty((7, m)), np.empty((4, m, m)))
    for s in range(1, n):
        if not active[order[s]]:
            continue
        total = _or_opt_from(D, order, s, max_seg, limit, active, near, work)
        if total < INF:
            return total
        if use_2opt and s < n - 1:
            total = _two_opt_from(D, order, s, limit, active, near, work)
            if total < INF:
                return total
        active[order[s]] = False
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
    :param order: ``(n,)`` initial order (not modified)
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
