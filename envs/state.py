"""``BatchState``: the arrays of a batch of missions (geometry and dynamic state) and their loading.

Shapes: ``B`` missions, ``N = max_areas``, ``K`` corners, ``P`` patterns, ``H`` heads in the cycle.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from envs.costs import get_cost_model, penalty_of
from envs.geometry import N_PATTERNS, exits_and_lengths, polygon_centers

#: the dynamic fields and their value at the start of an episode
_START: dict[str, float | int | bool] = {
    "visited": False,
    "step": 0,
    "t": 0,
    "current": 0.0,
    "first_entry": 0.0,
    "first_area": -1,
    "last_area": -1,
    "pos": 0,
    "pending": -1,
    "decisions": -1,
}


class BatchState:
    """Arrays of a batch of missions: float64 geometry and the dynamic state.

    Geometry (per mission, set at reset): ``corners (B, N, K, 2)``, ``centers (B, N, 2)``,
    ``area_mask (B, N)``, ``corner_counts (B, N)`` (each area's corners; ``K`` for padded areas),
    ``corner_mask (B, N, K)`` (its real corner slots: the others repeat its last corner and are
    not modes, ``envs.geometry``), ``n (B,)``, ``widths (B,)``, ``entry_points (B, N, K, 2)``,
    ``exit_points (B, N, K, P, 2)``, ``lengths (B, N, K, P)`` (coverage lengths as
    :func:`envs.mode_geometry` gives them for the cost model: zeros for areas as points), and
    ``mode_costs (B, N, K, P)``, the cost model's additive cost of every mode
    (:func:`envs.costs.mode_costs`), or ``None`` when the model has none. ``entry_points`` is the
    ``corners`` array itself except for areas as points (the centers); ``mode_costs`` is the
    ``lengths`` array itself when a mode costs exactly its coverage; ``penalty (B, N, K, P)`` holds
    the cost model's per-mode penalty (``None`` without one).

    Dynamic: ``visited (B, N)``, ``step (B,)`` areas visited, ``t (B,)`` env steps taken,
    ``current (B, 2)``, ``first_entry (B, 2)``, ``first_area``/``last_area (B,)`` (``-1`` before
    the first visit), ``pos (B,)`` the cycle position of the head to decide (sequential mode),
    ``pending (B, H)`` the choices of the current cycle (``-1`` until made), ``decisions (B, N, H)``
    the choices of every visit so far, and the pending visit ``visit_area (B,)``,
    ``visit_entry (B, 2)``, ``visit_exit (B, 2)``, ``visit_mode_cost (B,)`` that the heads fill.

    :param num: ``B``, missions
    :param cycle: the heads' names in cycle order (``H`` of them)
    :param max_areas: ``N``
    :param n_corners: ``K``
    :param cost_model: the cost model's name (``envs.costs``)
    :param sweep_width: the sweep width of missions before any is loaded
    """

    def __init__(
        self,
        num: int,
        cycle: Sequence[str],
        max_areas: int,
        n_corners: int,
        cost_model: str,
        sweep_width: float,
    ) -> None:
        b, n, k, p, h = num, max_areas, n_corners, N_PATTERNS, len(cycle)
        self.cost_model = get_cost_model(cost_model)
        self.cycle: tuple[str, ...] = tuple(cycle)
        self.n = np.zeros(b, dtype=np.int64)
        self.widths = np.full(b, sweep_width)
        self.corners = np.zeros((b, n, k, 2))
        self.centers = np.zeros((b, n, 2))
        self.area_mask = np.zeros((b, n), dtype=bool)
        self.corner_counts = np.full((b, n), k, dtype=np.int64)
        self.corner_mask = np.ones((b, n, k), dtype=bool)
        self.entry_points = np.zeros((b, n, k, 2)) if self.cost_model.points else self.corners
        self.exit_points = np.zeros((b, n, k, p, 2))
        self.lengths = np.zeros((b, n, k, p))
        self.penalty = None if self.cost_model.penalty is None else np.zeros((b, n, k, p))
        self.mode_costs = self.cost_model.mode_cost(self.lengths, self.penalty)
        if self.mode_costs is not None and self.mode_costs is not self.lengths:
            self.mode_costs = np.zeros((b, n, k, p))  # filled at load
        self.missions = np.full(b, None, dtype=object)  # given Mission objects (None: generated)
        self.visited = np.zeros((b, n), dtype=bool)
        self.step = np.zeros(b, dtype=np.int64)
        self.t = np.zeros(b, dtype=np.int64)
        self.current = np.zeros((b, 2))
        self.first_entry = np.zeros((b, 2))
        self.first_area = np.full(b, -1, dtype=np.int64)
        self.last_area = np.full(b, -1, dtype=np.int64)
        self.pos = np.zeros(b, dtype=np.int64)
        self.pending = np.full((b, h), -1, dtype=np.int64)
        self.decisions = np.full((b, n, h), -1, dtype=np.int64)
        self.visit_area = np.zeros(b, dtype=np.int64)
        self.visit_entry = np.zeros((b, 2))
        self.visit_exit = np.zeros((b, 2))
        self.visit_mode_cost = np.zeros(b)
        self.tables: dict[str, np.ndarray] = {}

    def load_geometry(
        self,
        sel: np.ndarray | slice,
        corners: np.ndarray,
        n: np.ndarray,
        widths: np.ndarray,
        missions: np.ndarray | None,
        whole: bool,
        counts: np.ndarray | None = None,
    ) -> np.ndarray:
        """Set the geometry of rows ``sel`` and restart their episodes.

        :param sel: the rows (a slice for the whole batch)
        :param corners: ``(R, N, K, 2)`` valid corners, zeros beyond each mission's ``n``
        :param n: ``(R,)`` real areas per mission
        :param widths: ``(R,)`` sweep widths
        :param missions: ``(R,)`` object array of the given Mission objects, or ``None`` (generated)
        :param whole: ``sel`` is the whole batch
        :param counts: ``(R, N)`` corners of each area (``envs.geometry``'s padding), ``None``: all ``K``
        :return: ``area_mask (R, N)``
        """
        area_mask = np.arange(corners.shape[1]) < n[:, None]
        k_corners = corners.shape[-2]
        if counts is not None:
            counts = np.where(area_mask, counts, k_corners)  # padded areas: whatever, all slots
            if np.all(counts == k_corners):
                counts = None
        penalty = None  # first, so that a failing penalty changes nothing
        if self.penalty is not None:
            penalty = np.zeros((*corners.shape[:-1], N_PATTERNS))
            real_widths = np.broadcast_to(widths[:, None], area_mask.shape)[area_mask]
            penalty[area_mask] = penalty_of(self.cost_model, corners[area_mask], real_widths)
        if counts is None:
            centers = corners[..., 0, :].copy()  # = corners.mean(axis=-2), the same additions in order
            for k in range(1, k_corners):
                centers += corners[..., k, :]
            centers /= k_corners
        else:
            centers = polygon_centers(corners, counts)
        self.n[sel] = n
        self.widths[sel] = widths
        self.corners[sel] = corners
        self.centers[sel] = centers
        self.area_mask[sel] = area_mask
        self.corner_counts[sel] = k_corners if counts is None else counts
        self.corner_mask[sel] = True if counts is None else np.arange(k_corners) < counts[..., None]
        if self.cost_model.points:  # areas as points
            self.entry_points[sel] = centers[:, :, None, :]
            self.exit_points[sel] = centers[:, :, None, None, :]
            self.lengths[sel] = 0.0
        elif whole and area_mask.all():  # the hot path: straight into the state arrays
            exits_and_lengths(corners, widths[:, None], out=(self.exit_points, self.lengths), counts=counts)
        else:  # only the real areas: padded ones are not polygons
            exits = np.zeros((*corners.shape[:-1], N_PATTERNS, 2))
            lengths = np.zeros((*corners.shape[:-1], N_PATTERNS))
            real_widths = np.broadcast_to(widths[:, None], area_mask.shape)[area_mask]
            real_counts = None if counts is None else counts[area_mask]
            exits[area_mask], lengths[area_mask] = exits_and_lengths(
                corners[area_mask], real_widths, counts=real_counts
            )
            self.exit_points[sel] = exits
            self.lengths[sel] = lengths
        if penalty is not None:
            self.penalty[sel] = penalty
            self.mode_costs[sel] = self.cost_model.mode_cost(self.lengths[sel], penalty)
        self.missions[sel] = missions
        for name, value in _START.items():
            getattr(self, name)[sel] = value
        return area_mask
