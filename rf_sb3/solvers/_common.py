"""Shared plumbing of the solvers: the (optionally mode-restricted) cost tensor, option checks, and
:class:`SolverRun`, the prologue and epilogue every ``solve_*`` function shares."""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass

import numpy as np

import envs
from envs import Mission, Plan
from envs.mode_dp import mode_dp, tour_cost

#: relative tolerance between a solver's own tour arithmetic and the geometry's ``make_plan`` cost
COST_RTOL = 1e-9


@dataclass(frozen=True)
class Problem:
    """The generalized ATSP a solver works on.

    :param D: ``(n, M', n, M')`` float64 cost tensor, C-contiguous (``M' = 1`` when modes are fixed)
    :param mode_map: ``(n, M')`` mission mode index of each solver mode index
    :param cost_model: the cost model ``D`` was built for
    :param centers: ``(n, 2)`` area centers
    """

    D: np.ndarray
    mode_map: np.ndarray
    cost_model: str
    centers: np.ndarray

    @property
    def n(self) -> int:
        return self.D.shape[0]

    @property
    def m(self) -> int:
        return self.D.shape[1]


def check_mission(mission: Mission) -> None:
    """Raise ``TypeError`` unless ``mission`` is an :class:`envs.Mission`."""
    if not isinstance(mission, Mission):
        raise TypeError(f"mission must be an envs.Mission, got {type(mission).__name__}")


def make_problem(mission: Mission, cost_model: str = "transit", fixed_modes: object = None) -> Problem:
    """Build the cost tensor of a mission, optionally with every area's mode fixed in advance.

    Areas with fewer corners than ``K`` (padded slots, ``envs.Mission``): the mission's cost tensor
    prices their padded modes ``+inf``; here each padded mode is replaced by a copy of the same
    pattern at the area's last real corner (``mode_map`` points to that real mode), so ``D`` stays
    finite for every solver's arithmetic and no solver can return a padded mode.

    :param mission: the mission
    :param cost_model: ``"transit"``, ``"mission"`` or ``"tsp"``
    :param fixed_modes: ``None`` (all ``K·P`` modes free), one mode index for every area, or an
        ``(n,)`` array of mode indices (``a = corner * P + pattern``) by area index
    :raises ValueError: naming a mode out of range, a padded mode or a wrong shape
    """
    check_mission(mission)
    D = np.ascontiguousarray(envs.mode_cost_tensor(mission, cost_model), dtype=np.float64)
    n, m = D.shape[0], D.shape[1]
    p = envs.N_PATTERNS
    counts = mission.corner_counts
    if fixed_modes is None:
        mode_map = np.tile(np.arange(m, dtype=np.int64), (n, 1))
        if mission.padded:
            last = ((counts - 1) * p)[:, None] + mode_map % p  # the pattern at the last real corner
            mode_map = np.where(mode_map < (counts * p)[:, None], mode_map, last)
            rows = np.arange(n)
            D = np.ascontiguousarray(
                D[
                    rows[:, None, None, None],
                    mode_map[:, :, None, None],
                    rows[None, None, :, None],
                    mode_map[None, None],
                ]
            )
        return Problem(D, mode_map, cost_model, mission.centers)
    fm = np.asarray(fixed_modes)
    if fm.ndim == 0:
        fm = np.full(n, fm)
    if fm.shape != (n,):
        raise ValueError(f"fixed_modes must be one mode or an ({n},) array by area, got shape {fm.shape}")
    if not np.issubdtype(fm.dtype, np.integer):
        raise ValueError(f"fixed_modes must hold integer mode indices, got dtype {fm.dtype}")
    bad = np.flatnonzero((fm < 0) | (fm >= m))
    if bad.size:
        raise ValueError(
            f"fixed_modes[{bad[0]}] = {fm[bad[0]]} out of range [0, {m}) (mode = corner * P + pattern)"
        )
    fm = fm.astype(np.int64)
    bad = np.flatnonzero(fm >= counts * p)
    if bad.size:
        i = int(bad[0])
        raise ValueError(
            f"fixed_modes[{i}] = {fm[i]} is a padded corner slot: area {i} has {counts[i]} corners "
            f"(modes [0, {counts[i] * p}))"
        )
    sub = D[np.arange(n)[:, None], fm[:, None], np.arange(n)[None, :], fm[None, :]]
    return Problem(
        np.ascontiguousarray(sub[:, None, :, None]), fm[:, None].copy(), cost_model, mission.centers
    )


def to_plan(
    mission: Mission, problem: Problem, order: np.ndarray, modes: np.ndarray, info: dict | None = None
) -> Plan:
    """Turn a solver tour (solver mode indices) into a validated :class:`envs.Plan`.

    The cost comes from ``envs.make_plan`` (the geometry); it is checked against the solver's own
    tour arithmetic on ``D`` so a disagreement between tensor and geometry cannot go unnoticed.

    :raises RuntimeError: if the two costs differ by more than :data:`COST_RTOL`
    """
    order = np.asarray(order, dtype=np.int64)
    modes = np.asarray(modes, dtype=np.int64)
    real = problem.mode_map[order, modes]
    p = envs.N_PATTERNS
    plan = envs.make_plan(mission, order, real // p, real % p, cost_model=problem.cost_model, info=info)
    own = float(tour_cost(problem.D, order, modes))
    if abs(own - plan.cost) > COST_RTOL * max(1.0, abs(plan.cost)):
        raise RuntimeError(f"solver tour cost {own!r} disagrees with the geometry's {plan.cost!r}")
    return plan


@dataclass(frozen=True)
class SolverRun:
    """One call of a ``solve_*`` function: the shared prologue (:meth:`start`: clock, seed check,
    cost tensor) and epilogue (:meth:`finish`: report and validated plan).

    :param mission: the mission
    :param problem: its problem (:func:`make_problem`)
    :param seed: the checked seed
    :param t0: ``time.perf_counter()`` at the start of the call
    """

    mission: Mission
    problem: Problem
    seed: int
    t0: float

    @classmethod
    def start(
        cls,
        mission: Mission,
        cost_model: str,
        seed: object,
        fixed_modes: object = None,
        t0: float | None = None,
    ) -> SolverRun:
        """Start the clock (unless ``t0`` is given), check the seed and build the problem.

        :raises ValueError: for a bad seed, cost model or ``fixed_modes``
        :raises TypeError: unless ``mission`` is an :class:`envs.Mission`
        """
        t0 = time.perf_counter() if t0 is None else t0
        seed = check_seed(seed)
        return cls(mission, make_problem(mission, cost_model, fixed_modes), seed, t0)

    def elapsed(self) -> float:
        """Seconds since the call started."""
        return time.perf_counter() - self.t0

    def finish(self, order: np.ndarray, modes: np.ndarray, info: dict | None = None) -> tuple[Plan, dict]:
        """The plan of a solver tour and the solver's report.

        :param order: ``(n,)`` areas in visiting order
        :param modes: ``(n,)`` solver mode indices in visiting order
        :param info: the solver's report; ``optimal`` defaults to ``False`` and ``lower_bound`` to
            ``None``, ``time_s`` is set here
        :return: ``(plan, info)``
        """
        info = {"optimal": False, "lower_bound": None, **(info or {})}
        info["time_s"] = self.elapsed()
        return to_plan(self.mission, self.problem, order, modes, info), info


def enumerate_small(problem: Problem) -> tuple[float, np.ndarray, np.ndarray]:
    """Exact solution by enumerating orders (area 0 first) with exact mode DP; for ``n ≤ 4``.

    :return: ``(cost, order, modes)``
    """
    n = problem.n
    best = (np.inf, np.arange(n, dtype=np.int64), np.zeros(n, dtype=np.int64))
    for rest in itertools.permutations(range(1, n)):
        order = np.array((0, *rest), dtype=np.int64)
        cost, modes = mode_dp(problem.D, order)
        if cost < best[0]:
            best = (cost, order, modes)
    return best


def check_positive(
    name: str, value: object, allow_none: bool = False, integer: bool = False, allow_zero: bool = False
) -> None:
    """Raise ``ValueError`` naming ``name`` unless ``value`` is a positive (or non-negative) number."""
    if value is None and allow_none:
        return
    ok_type = (int, np.integer) if integer else (int, float, np.integer, np.floating)
    ok = not isinstance(value, bool) and isinstance(value, ok_type) and np.isfinite(value)
    ok = ok and (value >= 0 if allow_zero else value > 0)
    if not ok:
        kind = ("a non-negative" if allow_zero else "a positive") + (" integer" if integer else " number")
        raise ValueError(f"option {name!r} must be {kind}, got {value!r}")


def check_order(name: str, value: object, n: int) -> np.ndarray:
    """Return ``value`` as an int64 order, or raise ``ValueError`` naming option ``name``, unless it
    is a permutation of the ``n`` areas."""
    order = np.asarray(value)
    if order.shape != (n,) or not np.issubdtype(order.dtype, np.integer):
        raise ValueError(f"option {name!r} must be an integer array of shape ({n},), got {order.shape}")
    if not np.array_equal(np.sort(order), np.arange(n)):
        raise ValueError(f"option {name!r} must be a permutation of the {n} areas")
    return order.astype(np.int64)


def check_seed(seed: object) -> int:
    """Return ``seed`` as an int or raise ``ValueError``."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"option 'seed' must be a non-negative integer, got {seed!r}")
    return int(seed)
