"""``Plan``: the decisions of a mission (order, corners, patterns) and their cost recomputed from geometry."""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from envs.costs import check_cost_model, mode_costs, mode_geometry, tour_cost_parts
from envs.geometry import N_PATTERNS
from envs.mission import Mission
from envs.waypoints import coverage_paths, plan_waypoints


def _key(values: object) -> tuple:
    """A hashable, exact key of an integer field."""
    return tuple(np.asarray(values).tolist())


@dataclass(frozen=True, eq=False)
class Plan:
    """A closed coverage mission: visit ``order[t]`` entering at corner ``corners[t]`` with pattern
    ``patterns[t]``, then return to the first area's entry.

    :param order: ``(n,)`` area indices in visiting order
    :param corners: ``(n,)`` entry corner of each visited area, in visiting order
    :param patterns: ``(n,)`` pattern of each visited area, in visiting order
    :param cost: ``transit`` plus the cost model's mode costs (``envs.costs``): ``transit`` in cost
        models ``"transit"``/``"tsp"``, ``transit + coverage`` in ``"mission"``
    :param transit: length of the legs between areas, closing leg included
    :param coverage: summed coverage-path length of the chosen modes
    :param cost_model: the cost model ``cost`` refers to
    :param info: free-form details of whoever made the plan (not part of its value)

    Plans are values: two plans are equal (and hash equal) when their decisions, cost parts and cost
    model are; ``info`` is ignored.
    """

    order: np.ndarray
    corners: np.ndarray
    patterns: np.ndarray
    cost: float
    transit: float
    coverage: float
    cost_model: str = "transit"
    info: dict = field(default_factory=dict, compare=False)

    def _value(self) -> tuple:
        return (
            _key(self.order),
            _key(self.corners),
            _key(self.patterns),
            self.cost,
            self.transit,
            self.coverage,
            self.cost_model,
        )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Plan):
            return NotImplemented
        return self is other or self._value() == other._value()

    def __hash__(self) -> int:
        return hash(self._value())

    @property
    def modes(self) -> np.ndarray:
        """``(n,)`` mode indices ``corner * P + pattern`` in visiting order."""
        return self.corners * N_PATTERNS + self.patterns

    def waypoints(self, mission: Mission) -> np.ndarray:
        """The whole flight path: every area's coverage path in order, closed back to the first entry.

        :return: ``(W, 2)`` points in mission (unit-square) coordinates
        """
        return plan_waypoints(
            mission.corners,
            self.order,
            self.corners,
            self.patterns,
            mission.sweep_width,
            counts=mission.corner_counts if mission.padded else None,
        )

    def to_dict(self) -> dict:
        """JSON-ready description."""
        return {
            "order": self.order.tolist(),
            "corners": self.corners.tolist(),
            "patterns": self.patterns.tolist(),
            "cost": self.cost,
            "transit": self.transit,
            "coverage": self.coverage,
            "cost_model": self.cost_model,
        }


def _check_decisions(
    mission: Mission, order: np.ndarray, corners: np.ndarray, patterns: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n, k = mission.n_areas, mission.n_corners
    arrays = []
    for name, values in (("order", order), ("corners", corners), ("patterns", patterns)):
        a = np.asarray(values)
        if a.shape != (n,):
            raise ValueError(f"plan field {name!r} must have shape ({n},), got {a.shape}")
        if a.size and not np.issubdtype(a.dtype, np.integer):
            if not np.all(np.equal(np.mod(a, 1), 0)):
                raise ValueError(f"plan field {name!r} must hold integers")
        arrays.append(a.astype(np.int64))
    order, corners, patterns = arrays
    if np.any((order < 0) | (order >= n)):
        t = int(np.flatnonzero((order < 0) | (order >= n))[0])
        raise ValueError(f"plan field 'order'[{t}] = {order[t]} is not an area index in [0, {n})")
    counts = np.bincount(order, minlength=n)
    if np.any(counts != 1):
        a = int(np.flatnonzero(counts != 1)[0])
        raise ValueError(f"plan field 'order' visits area {a} {counts[a]} times (each area exactly once)")
    for name, a, hi in (("corners", corners, k), ("patterns", patterns, N_PATTERNS)):
        bad = np.flatnonzero((a < 0) | (a >= hi))
        if bad.size:
            raise ValueError(f"plan field {name!r}[{bad[0]}] = {a[bad[0]]} out of range [0, {hi})")
    if mission.padded:
        counts = mission.corner_counts[order]
        bad = np.flatnonzero(corners >= counts)
        if bad.size:
            t = int(bad[0])
            raise ValueError(
                f"plan field 'corners'[{t}] = {corners[t]} is a padded slot: area {order[t]} has "
                f"{counts[t]} corners [0, {counts[t]})"
            )
    return order, corners, patterns


def _cost_parts(
    mission: Mission, order: np.ndarray, corners: np.ndarray, patterns: np.ndarray, cost_model: str
) -> tuple[float, float, float]:
    entries, exits, lengths = mode_geometry(mission, cost_model)
    extra = mode_costs(mission, cost_model)
    mode = (order, corners, patterns)
    parts = tour_cost_parts(
        entries[mode][None],
        exits[mode][None],
        lengths[mode][None],
        None if extra is None else extra[mode][None],
        np.array([order.size]),
    )
    cost, transit, coverage = (float(x[0]) for x in parts)
    return cost, transit, coverage


def make_plan(
    mission: Mission,
    order: np.ndarray,
    corners: np.ndarray,
    patterns: np.ndarray,
    cost_model: str = "transit",
    info: dict | None = None,
) -> Plan:
    """Validate decisions and build a :class:`Plan` whose cost parts come from the geometry.

    :raises ValueError: naming the field and index of an invalid decision
    """
    check_cost_model(cost_model)
    order, corners, patterns = _check_decisions(mission, order, corners, patterns)
    cost, transit, coverage = _cost_parts(mission, order, corners, patterns, cost_model)
    for a in (order, corners, patterns):
        a.setflags(write=False)
    return Plan(order, corners, patterns, cost, transit, coverage, cost_model, dict(info or {}))


def plans_waypoints(missions: Sequence[Mission], plans: Sequence[Plan]) -> list[np.ndarray]:
    """:meth:`Plan.waypoints` of many plans (the same points), computed for all their areas at once.

    :param missions: the mission of each plan
    :param plans: the plans
    :return: one ``(W_b, 2)`` flight path per plan
    """
    if len(missions) != len(plans):
        raise ValueError(f"{len(plans)} plans for {len(missions)} missions")
    if not plans:
        return []
    k = max(m.n_corners for m in missions)
    padded = [m.with_corners(k) for m in missions]
    polygons = np.concatenate([m.corners[np.asarray(p.order)] for m, p in zip(padded, plans)])
    counts = np.concatenate([m.corner_counts[np.asarray(p.order)] for m, p in zip(padded, plans)])
    entry_corners = np.concatenate([p.corners for p in plans])
    patterns = np.concatenate([p.patterns for p in plans])
    widths = np.concatenate(
        [np.full(len(p.order), m.sweep_width, dtype=np.float64) for m, p in zip(missions, plans)]
    )
    flat, lengths = coverage_paths(polygons, entry_corners, patterns, widths, counts=counts)
    areas = np.array([len(p.order) for p in plans])
    if np.any(areas == 0):
        raise ValueError(f"plan {int(np.flatnonzero(areas == 0)[0])} visits no area")
    bounds = np.concatenate([[0], np.cumsum(np.add.reduceat(lengths, np.cumsum(areas) - areas))])
    return [np.concatenate([flat[a:b], flat[a : a + 1]], axis=0) for a, b in itertools.pairwise(bounds)]


def plan_cost(mission: Mission, plan: Plan, cost_model: str | None = None) -> float:
    """Recompute a plan's cost from the mission's geometry alone (ignores ``plan.cost``).

    :param mission: the mission the plan was made for
    :param plan: any object with ``order``, ``corners`` and ``patterns``
    :param cost_model: ``"transit"`` (the paper's), ``"mission"`` (transit + coverage), ``"tsp"``
        or another registered one; ``None``: the plan's own ``cost_model`` (``"transit"`` for an
        object without one)
    """
    if cost_model is None:
        cost_model = getattr(plan, "cost_model", "transit")
    check_cost_model(cost_model)
    order, corners, patterns = _check_decisions(mission, plan.order, plan.corners, plan.patterns)
    return _cost_parts(mission, order, corners, patterns, cost_model)[0]
