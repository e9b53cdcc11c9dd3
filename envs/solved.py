"""Solved heads: the mode DP's choice of ``start`` and ``pattern`` for finished orders, in numpy.

The one implementation behind the env's ``solved_heads`` (:func:`solve_rows`, called by
:meth:`envs.batch.CoverageBatch.commit` at a mission's last step) and the policy's episode player
(``rf_sb3.policy.solved``): :func:`solve_orders` restricts the modes a visit may take and runs
:func:`envs.mode_dp.visits_mode_dp` (imported on first use: numba).

Shapes: ``B`` orders, ``T`` visits (padding after each row's ``n``), ``N`` areas, ``K`` corners,
``P`` patterns.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from envs.episodes import cost_parts
from envs.heads import head_position
from envs.state import BatchState


def solve_orders(
    entries: np.ndarray,
    exits: np.ndarray,
    extra: np.ndarray | None,
    allowed: np.ndarray,
    order: np.ndarray,
    real: np.ndarray,
    start: np.ndarray | None = None,
    pattern: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The exact best entry corner and pattern of every visit of ``B`` orders.

    :param entries: ``(B, N, K, 2)`` entry point of every corner (the area's center for areas as points)
    :param exits: ``(B, N, K, P, 2)`` exit point of every mode
    :param extra: ``(B, N, K, P)`` the cost model's mode cost, or ``None`` (zero)
    :param allowed: ``(B, N, K, P)`` bool, the modes the heads' tables allow at each area
    :param order: ``(B, T)`` int areas in visiting order (any value where not ``real``)
    :param real: ``(B, T)`` bool, the real visits (a prefix of each row, at least one)
    :param start: ``(B, T)`` the corner chosen at each visit when ``start`` is learned or fixed
        (the DP keeps it), ``None`` when it is solved
    :param pattern: ``(B, T)`` the same for ``pattern``
    :return: ``corner (B, T)`` and ``pattern (B, T)`` int64, 0 where not ``real``
    """
    from envs.mode_dp import visits_mode_dp

    bsz, n_max, k, p = allowed.shape
    order = np.where(real, order, 0).astype(np.int64)
    allowed = allowed.copy()
    vr, vt = np.nonzero(real)
    for chosen, corner in ((start, True), (pattern, False)):
        if chosen is None:
            continue
        only = np.zeros((bsz, n_max, k if corner else p), dtype=bool)
        only[vr, order[vr, vt], chosen[vr, vt]] = True  # the value chosen at the area's visit
        allowed &= only[:, :, :, None] if corner else only[:, :, None, :]
    m = k * p
    cost = np.zeros((bsz, n_max, m)) if extra is None else extra.reshape(bsz, n_max, m)
    _, modes = visits_mode_dp(
        np.ascontiguousarray(
            np.broadcast_to(entries[:, :, :, None, :], (bsz, n_max, k, p, 2)), dtype=np.float64
        ).reshape(bsz, n_max, m, 2),
        np.ascontiguousarray(exits, dtype=np.float64).reshape(bsz, n_max, m, 2),
        np.ascontiguousarray(cost, dtype=np.float64),
        np.ascontiguousarray(allowed).reshape(bsz, n_max, m),
        order,
        real.sum(axis=1).astype(np.int64),
    )
    return np.where(real, modes // p, 0), np.where(real, modes % p, 0)


def solve_rows(
    s: BatchState,
    names: Sequence[str],
    solved: Sequence[int],
    solved_tables: Mapping[str, np.ndarray],
    rows: np.ndarray,
) -> np.ndarray:
    """Decide the solved heads of the complete rows ``rows`` of a batch with the mode DP.

    The best modes for each row's order, among those the solved heads' own tables and the learned
    or fixed heads' choices allow, replace the placeholder 0 of the solved heads in
    ``s.decisions``.

    :param s: the batch's state (:attr:`envs.batch.CoverageBatch.state`)
    :param names: the heads' names in cycle order
    :param solved: the solved heads' cycle positions
    :param solved_tables: their mask tables before the placeholder restriction, by head name
    :param rows: ``(R,)`` rows whose every area is visited
    :return: ``(R,)`` the cost of each row's plan, as :func:`envs.episodes.finished_plans` prices it
    """
    n_max = s.decisions.shape[1]
    real = np.arange(n_max) < s.n[rows][:, None]
    dec = s.decisions[rows]
    area, start, pattern = (head_position(h, names) for h in ("area", "start", "pattern"))
    allowed = np.ones((rows.size, *s.exit_points.shape[1:4]), dtype=bool)  # (R, N, K, P)
    for table in solved_tables.values():  # (B, N, K) for start, (B, N, K, P) for pattern
        allowed &= table[rows].reshape(rows.size, *table.shape[1:], *(1,) * (4 - table.ndim))
    order = dec[..., area]
    corner, pat = solve_orders(
        s.entry_points[rows],
        s.exit_points[rows],
        None if s.mode_costs is None else s.mode_costs[rows],
        allowed,
        order,
        real,
        start=None if start in solved else dec[..., start],
        pattern=None if pattern in solved else dec[..., pattern],
    )
    for h in solved:
        s.decisions[rows[:, None], np.arange(n_max)[None], h] = np.where(
            real, corner if h == start else pat, -1
        )
    return cost_parts(s, rows, np.where(real, order, 0), corner, pat)[0]
