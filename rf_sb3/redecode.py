"""Segment re-decoding: improve whole tours with a model trained on small missions.

LEHD's random re-construction (Luo et al. 2023) and GLOP's revisers, for coverage missions. A
RouteFormer model is strong at the size it was trained on (about 20 areas) and weak far beyond it,
so large tours are improved window by window, each window a small mission of the trained size:

1. cut the tour (an order of the mission's ``n`` areas), from an offset that cycles through the
   ``window + 1`` phases round by round (:func:`phase`), into consecutive windows of ``window`` areas, each between two fixed areas: the one visited just before it
   (``before``) and the one just after (``after``); windows are separated by their fixed areas,
   so the ``n // (window + 1)`` windows of a round do not overlap;
2. make each window a sub-mission ``[after, before, w_1 … w_window]`` whose corners are moved and
   scaled uniformly into ``[0.05, 0.95]²`` (the sweep width scaled with them, so every lane
   count, exit corner and cost scales by one factor and the best order is unchanged), and decode
   it with ``after`` and then ``before`` forced as the first two visits: the model then plans
   the closed tour ``after → before → (window, in its order) → after``, whose only free part is
   the open path from ``before`` to ``after`` through the window, the sub-problem exactly;
3. with ``transforms=8`` each window is also decoded in the 7 other symmetries of the square
   (:mod:`rf_sb3.symmetry`; area indices are kept; ``transforms=4``: its rotations only), and
   every decoded order is a proposal;
4. price each proposal by its open path ``before → window → after`` with the modes of ``before``
   and ``after`` held at their current values and the window's modes exact (a min-plus chain
   over the window's visits, all proposals at once); keep each window's best proposal that is
   cheaper than its current segment. The windows are separated by their fixed areas, so with
   those areas' modes held the tour's cost is the sum of its segments and the kept windows'
   gains add up exactly; the new tour's modes are then re-solved by the exact mode DP
   (:func:`envs.mode_dp.mode_dp`), which can only lower the cost further.

The decode is greedy, so a window that lost once loses again while its areas, their order and its
two end modes are unchanged: such windows are skipped, and a mission stops once ``window + 1``
rounds in a row improved nothing (every window of every phase then lost). The result is never
worse than the initial order with its exact modes. Every decode of a round
(every window of every mission, every symmetry) is one batched model call.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from envs import Mission
from envs.mode_dp import mode_dp
from rf_sb3.policy_backend import PolicyBackend

#: the corners of a window's sub-mission are scaled into ``[MARGIN, 1 - MARGIN]²``
MARGIN = 0.05
#: step between the window offsets of consecutive rounds (co-prime with most window periods)
PHASE_STEP = 7
#: the symmetries a window can be decoded in: the first 1, 2, 4 (the rotations) or 8 of
#: :data:`rf_sb3.symmetry.TRANSFORMS`
TRANSFORM_COUNTS = (1, 2, 4, 8)
#: relative improvement below which a proposal is not taken (float noise of the DP's sums)
MIN_GAIN = 1e-12


@dataclass(frozen=True)
class RedecodeResult:
    """One mission's re-decoded tour.

    :param order: ``(n,)`` areas in visiting order
    :param modes: ``(n,)`` the exact DP's mode (``corner * P + pattern``) of each visit
    :param cost: the tour's cost in the cost model
    :param initial_cost: the initial order's cost with its exact modes
    :param rounds: rounds played (fewer than asked once the tour stopped improving)
    :param accepted: rounds that improved the tour
    """

    order: np.ndarray
    modes: np.ndarray
    cost: float
    initial_cost: float
    rounds: int
    accepted: int


def default_rounds(n_areas: int, window: int) -> int:
    """The most rounds when none are given: ``max(8, ceil(n / 2))`` (a round re-decodes the
    ``n // (window + 1)`` windows of one phase; tours usually stop improving sooner, which ends
    the re-decoding of their mission early)."""
    return max(8, int(np.ceil(n_areas / 2)))


def fast_rounds(n_areas: int) -> int:
    """``rounds="fast"``: ``max(2, ceil(n / 25))`` rounds (2 at 50 areas, 4 at 100, 8 at 200),
    chosen on validation missions as the fewest that keep the hybrid ``two_stage`` start +
    re-decoding below ``two_stage`` at 50 and 100 areas (``docs/scaling.md``)."""
    return max(2, int(np.ceil(n_areas / 25)))


def check_rounds(rounds: object) -> None:
    """``rounds`` is ``None``, ``"fast"`` or a non-negative integer.

    :raises ValueError: naming the bad value
    """
    if rounds is None or rounds == "fast":
        return
    if isinstance(rounds, bool) or not isinstance(rounds, (int, np.integer)) or rounds < 0:
        raise ValueError(f"rounds must be a non-negative integer, 'fast' or None, got {rounds!r}")


def rounds_for(n_areas: int, rounds: int | str | None, window: int) -> int:
    """The rounds of a mission of ``n_areas``: :func:`default_rounds` for ``None``,
    :func:`fast_rounds` for ``"fast"``, else ``rounds``."""
    if rounds is None:
        return default_rounds(n_areas, window)
    if rounds == "fast":
        return fast_rounds(n_areas)
    return int(rounds)


def phase(round_index: int, period: int, seed: int = 0) -> int:
    """The window offset of a round: ``(seed + round_index * step) % period``, ``step`` =
    :data:`PHASE_STEP` when it is co-prime with ``period`` (else 1), so every offset comes once
    in ``period`` rounds and neighbouring rounds cut the tour far apart."""
    step = PHASE_STEP if np.gcd(PHASE_STEP, period) == 1 else 1
    return (seed + round_index * step) % period


def window_mission(mission: Mission, areas: np.ndarray) -> Mission:
    """The sub-mission of ``areas`` (in that order), moved and scaled uniformly into
    ``[MARGIN, 1 - MARGIN]²`` with the sweep width scaled alike.

    :param mission: the whole mission
    :param areas: ``(m,)`` area indices of ``mission``
    """
    corners = mission.corners[areas]
    flat = corners.reshape(-1, 2)
    lo, hi = flat.min(0), flat.max(0)
    scale = (1.0 - 2 * MARGIN) / max(float((hi - lo).max()), 1e-12)
    counts = mission.corner_counts[areas] if mission.padded else None  # areas of mixed corner counts
    return Mission(
        (corners - lo) * scale + MARGIN,
        sweep_width=mission.sweep_width * scale,
        validate=False,
        corner_counts=counts,
    )


@dataclass(frozen=True)
class _Window:
    """One window of a round: the areas ``[after, before, w_1 … w_m]`` at tour positions
    ``positions`` (of the tour rolled by the round's offset), the inner ones from ``first`` on.

    :param mission: the mission's index in the call
    :param first: position of ``w_1`` in the rolled tour
    :param positions: ``(m + 2,)`` positions of ``after``, ``before``, ``w_1 … w_m``
    :param areas: ``(m + 2,)`` the areas at those positions
    :param key: the window's content and end modes (a window that lost is not decoded again)
    """

    mission: int
    first: int
    positions: np.ndarray
    areas: np.ndarray
    key: bytes


def _windows(n: int, window: int) -> list[tuple[int, np.ndarray]]:
    """``(first inner position, positions [after, before, w_1 … w_m])`` of a round's windows in a
    tour of ``n`` areas; ``m = min(window, n - 2)``."""
    m = min(window, n - 2)
    out = []
    for s in range(0, n - m - 1, m + 1):
        inner = np.arange(s + 1, s + 1 + m)
        out.append((s + 1, np.r_[(s + m + 1) % n, s, inner]))
    return out


def decode_with_forced_visits(
    backend: PolicyBackend, subs: Sequence[Mission], n_forced: int, transforms: int = 1
) -> list[np.ndarray]:
    """Greedy orders of sub-missions whose first ``n_forced`` visits are their areas ``0 … n_forced-1``.

    :param backend: a learned planner (:meth:`~rf_sb3.policy_backend.PolicyBackend.forced_orders`)
    :param subs: the sub-missions (each with more than ``n_forced`` areas)
    :param n_forced: visits forced first, in index order (``0``: a free closed tour)
    :param transforms: 1, 2, 4 or 8: each sub-mission is also decoded in the first
        ``transforms - 1`` other symmetries of the square (4: its rotations; 8: all;
        :mod:`rf_sb3.symmetry`; area indices are kept, so the orders compare directly)
    :return: ``len(subs) * transforms`` orders of the free areas (indices into the sub-mission),
        sub-mission by sub-mission, the identity first
    """
    from rf_sb3 import symmetry

    names = list(symmetry.TRANSFORMS)[:transforms]
    seen = [symmetry.transform_mission(m, name) for m in subs for name in names]
    return backend.forced_orders(seen, n_forced)


def path_costs(
    D: np.ndarray,
    before: int,
    before_mode: int | None,
    inners: np.ndarray,
    after: int,
    after_mode: int | None,
) -> np.ndarray:
    """Cheapest cost of each open path ``before → inners[q] → after`` with every inner visit's mode
    free (exact: a min-plus chain over the visits) and each end's mode held, or free (``None``).

    :param D: ``(n, M, n, M)`` cost tensor
    :param before: the area visited first, in mode ``before_mode``
    :param inners: ``(Q, m)`` int64, ``Q`` proposals of the ``m >= 1`` areas in between, in order
    :param after: the area visited last, in mode ``after_mode``
    :return: ``(Q,)`` float64
    """
    first_leg = D[before][:, inners[:, 0]]  # (M, Q, M)
    cur = first_leg[before_mode] if before_mode is not None else first_leg.min(0)  # (Q, M): reach
    # the first inner visit in each mode
    for t in range(1, inners.shape[1]):
        legs = D[inners[:, t - 1], :, inners[:, t], :]  # (Q, M, M)
        cur = (cur[:, :, None] + legs).min(1)
    close = D[inners[:, -1], :, after]  # (Q, M, M)
    close = close[:, :, after_mode] if after_mode is not None else close.min(2)
    return (cur + close).min(1)


class SegmentRedecoder:
    """Re-decode windows of tours with a model (see the module docstring).

    :param backend: a learned planner (any model; only its decoded orders are used, the modes come
        from the exact DP)
    :param window: areas re-decoded per window (the sub-missions have ``window + 2`` areas: keep
        it near the size the model was trained on)
    :param transforms: symmetries of the square each window is decoded in: 1 (as it is), 2, 4
        (the rotations) or 8 (all)
    :param cost_model: ``"transit"`` or ``"mission"``: what the DP prices
    """

    def __init__(
        self, backend: PolicyBackend, window: int = 18, transforms: int = 8, cost_model: str = "transit"
    ) -> None:
        if isinstance(window, bool) or not isinstance(window, (int, np.integer)) or window < 2:
            raise ValueError(f"window must be an integer >= 2, got {window!r}")
        if transforms not in TRANSFORM_COUNTS:
            raise ValueError(f"transforms must be one of {TRANSFORM_COUNTS}, got {transforms!r}")
        self.backend = backend
        self.window = int(window)
        self.transforms = int(transforms)
        self.cost_model = cost_model

    def _decode(self, subs: list[Mission]) -> list[np.ndarray]:
        return decode_with_forced_visits(self.backend, subs, n_forced=2, transforms=self.transforms)

    def improve(
        self,
        missions: Sequence[Mission],
        orders: Sequence[np.ndarray],
        rounds: int | str | None = None,
        seed: int = 0,
        cost_tensors: Sequence[np.ndarray] | None = None,
    ) -> list[RedecodeResult]:
        """Re-decode the tours of ``missions`` for ``rounds`` rounds (default :func:`default_rounds`).

        :param missions: the missions
        :param orders: an initial order of each mission (a permutation of its areas)
        :param rounds: rounds per mission (``0``: only the exact modes of the initial orders;
            ``"fast"``: :func:`fast_rounds`)
        :param seed: the first round's window offset (:func:`phase`)
        :param cost_tensors: each mission's ``(n, M, n, M)`` cost tensor in the cost model, if the
            caller has them (else they are built)
        :return: one :class:`RedecodeResult` per mission
        :raises ValueError: naming a mission whose order is not a permutation of its areas
        """
        from rf_sb3.solvers import make_problem

        if len(orders) != len(missions):
            raise ValueError(f"{len(orders)} orders for {len(missions)} missions")
        check_rounds(rounds)
        given = cost_tensors
        tours, costs, modes, cost_tensors, plan_rounds = [], [], [], [], []
        for b, (m, order) in enumerate(zip(missions, orders)):
            order = np.asarray(order, dtype=np.int64)
            if order.shape != (m.n_areas,) or not np.array_equal(np.sort(order), np.arange(m.n_areas)):
                raise ValueError(
                    f"mission {b}: the initial order is not a permutation of its {m.n_areas} areas"
                )
            D = make_problem(m, self.cost_model).D if given is None else given[b]
            cost_tensors.append(D)
            tours.append(order.copy())
            cost, mode = mode_dp(D, order)
            costs.append(cost)
            modes.append(mode)
            r = rounds_for(m.n_areas, rounds, self.window)
            plan_rounds.append(r if m.n_areas >= 4 else 0)  # a window needs 2 areas between 2 fixed ones
        initial_costs = list(costs)
        accepted, played, idle = [0] * len(missions), [0] * len(missions), [0] * len(missions)
        tried: list[set[bytes]] = [set() for _ in missions]  # windows whose proposals lost
        periods = [min(self.window, m.n_areas - 2) + 1 for m in missions]
        for r in range(max(plan_rounds, default=0)):
            # a mission is done after its rounds, or once a whole period of rounds found nothing: every
            # window of every phase then has its current content and lost before (decoding is greedy)
            active = [b for b in range(len(missions)) if r < plan_rounds[b] and idle[b] < periods[b]]
            if not active:
                break
            jobs: list[_Window] = []
            rolled_tours: dict[int, tuple[np.ndarray, np.ndarray, int]] = {}
            for b in active:
                n = missions[b].n_areas
                shift = phase(r, periods[b], seed)
                rolled, rolled_modes = np.roll(tours[b], -shift), np.roll(modes[b], -shift)
                rolled_tours[b] = (rolled, rolled_modes, shift)
                for first, positions in _windows(n, self.window):
                    areas = rolled[positions]
                    key = areas.tobytes() + rolled_modes[positions[:2]].tobytes()
                    if key not in tried[b]:
                        jobs.append(_Window(b, first, positions, areas, key))
                played[b] += 1
            decoded = (
                self._decode([window_mission(missions[w.mission], w.areas) for w in jobs]) if jobs else []
            )
            changed: set[int] = set()
            for j, w in enumerate(jobs):
                b, positions, areas = w.mission, w.positions, w.areas
                rolled, rolled_modes, _ = rolled_tours[b]
                inners = np.stack(
                    [areas[2:], *(areas[decoded[j * self.transforms + t]] for t in range(self.transforms))]
                )
                paths = path_costs(
                    cost_tensors[b],
                    areas[1],
                    rolled_modes[positions[1]],
                    inners,
                    areas[0],
                    rolled_modes[positions[0]],
                )
                best = int(np.argmin(paths))
                if paths[best] < paths[0] - MIN_GAIN * max(1.0, abs(costs[b])):
                    rolled[w.first : w.first + inners.shape[1]] = inners[best]
                    changed.add(b)
                else:
                    tried[b].add(w.key)
            for b in active:
                if b not in changed:
                    idle[b] += 1
                    continue
                rolled, _, shift = rolled_tours[b]
                tours[b] = np.roll(rolled, shift)
                costs[b], modes[b] = mode_dp(cost_tensors[b], tours[b])
                accepted[b] += 1
                idle[b] = 0
        return [
            RedecodeResult(
                tours[b], modes[b], float(costs[b]), float(initial_costs[b]), played[b], accepted[b]
            )
            for b in range(len(missions))
        ]


__all__ = [
    "RedecodeResult",
    "SegmentRedecoder",
    "decode_with_forced_visits",
    "default_rounds",
    "path_costs",
    "phase",
    "window_mission",
]
