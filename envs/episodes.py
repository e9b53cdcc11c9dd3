"""Finished episodes of a batch: their ``Plan`` (cost from the geometry) and ``Mission``, all rows at once.

Shapes: ``E`` finished rows, ``N = max_areas``.
"""

from __future__ import annotations

import numpy as np

from envs.costs import tour_cost_parts
from envs.heads import head_position
from envs.mission import Mission
from envs.plan import Plan
from envs.state import BatchState


def row_mission(state: BatchState, row: int) -> Mission:
    """The mission loaded in ``row`` (the given object, or one built from the generated corners)."""
    given = state.missions[row]
    if given is not None:
        return given
    n = state.n[row]
    counts = state.corner_counts[row, :n]
    return Mission(
        state.corners[row, :n],
        sweep_width=float(state.widths[row]),
        validate=False,
        corner_counts=None if np.all(counts == state.corners.shape[2]) else counts,
    )


def row_missions(state: BatchState, rows: np.ndarray, sizes: list[int]) -> list[Mission]:
    """The missions of ``rows``: the given objects, or ones made from the generated corners.

    Generated corners were valid when drawn and their centers are already computed (with
    ``polygon_centers``' additions, so equal bit for bit), so these missions are made with
    :meth:`Mission._trusted` on read-only views of one copy of the rows: a
    ``Mission(corners, validate=False)`` per episode would cost several times more
    (``tests/test_env_vec.py`` checks that the two are indistinguishable).
    """
    given = state.missions[rows]
    corners = state.corners[rows]  # fresh copies (fancy indexing); nothing else refers to them
    centers = state.centers[rows]
    corners.setflags(write=False)
    centers.setflags(write=False)
    counts = state.corner_counts[rows]
    counts.setflags(write=False)
    full = counts == corners.shape[2]
    out = []
    for i, (g, k, w) in enumerate(zip(given.tolist(), sizes, state.widths[rows].tolist())):
        if g is not None:
            out.append(g)
            continue
        mine = None if full[i, :k].all() else counts[i, :k]
        out.append(Mission._trusted(corners[i, :k], centers[i, :k], w, mine))
    return out


def cost_parts(
    state: BatchState, rows: np.ndarray, order: np.ndarray, corner: np.ndarray, pattern: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``cost, transit, coverage (E,)`` of the decided tours (:func:`envs.costs.tour_cost_parts`)."""
    r = rows[:, None]
    extra = None if state.mode_costs is None else state.mode_costs[r, order, corner, pattern]
    return tour_cost_parts(
        state.entry_points[r, order, corner],
        state.exit_points[r, order, corner, pattern],
        state.lengths[r, order, corner, pattern],
        extra,
        state.n[rows],
    )


def finished_plans(state: BatchState, rows: np.ndarray) -> list[tuple[Plan, Mission]]:
    """Plans of the complete missions in ``rows``, costs recomputed from the geometry.

    Costs follow :func:`envs.make_plan` (legs exit -> next entry, closing leg last; plus the cost
    model's mode costs), computed for all rows at once.

    :return: one ``(Plan, Mission)`` per row
    """
    rows = np.asarray(rows, dtype=np.int64)
    if rows.size == 0:
        return []
    n = state.n[rows]
    big_n = state.decisions.shape[1]
    real = np.arange(big_n) < n[:, None]
    dec = state.decisions[rows]
    order, corner, pattern = (
        np.where(real, dec[..., head_position(k, state.cycle)], 0) for k in ("area", "start", "pattern")
    )
    cost, transit, coverage = cost_parts(state, rows, order, corner, pattern)
    fields = np.stack([order, corner, pattern])  # (3, E, N), read-only views per plan
    fields.setflags(write=False)
    sizes = n.tolist()
    if all(k == big_n for k in sizes):
        orders, corners, patterns = fields[0], fields[1], fields[2]
    else:
        orders = [row[:k] for row, k in zip(fields[0], sizes)]
        corners = [row[:k] for row, k in zip(fields[1], sizes)]
        patterns = [row[:k] for row, k in zip(fields[2], sizes)]
    missions = row_missions(state, rows, sizes)
    model = state.cost_model.name
    out = []
    for o, c, z, total, tr, cov, m in zip(
        orders, corners, patterns, cost.tolist(), transit.tolist(), coverage.tolist(), missions
    ):
        out.append((Plan(o, c, z, total, tr, cov, model), m))
    return out
