"""Decision heads: the short cycle of decisions that visits one area (``docs/problem.md``).

One step of a mission is a cycle of heads, like the agents of a PettingZoo AEC cycle:
``area`` → ``start`` → ``pattern``. A head has a name, a number of actions, a mask that depends on
the env state and on the choices of the heads before it in the cycle, and an effect on the state.
Every method works on a batch of missions at once (``rows`` selects them), so the single env (a
batch of one) and the batched VecEnv run the same code.

The effect of a head is on the *pending visit* of its rows (``BatchState.visit_*``): the area
head picks the area, the start head sets the entry point, the pattern head the exit point and the
mode's own cost (``envs.costs``). When the last head of the cycle has acted, the env commits the
visit: the transit leg from the current position to the entry and the mode's cost are paid, the area is marked visited and the current
position becomes the exit (:meth:`envs.batch.CoverageBatch.commit`).

Masks are precomputed as *tables*: the table of head ``h`` has shape ``(R, n_0, ..., n_h)``, the
mask of head ``h`` for every possible choice of the heads before it. Only the first head's table
(the area head's) may depend on the dynamic state; the other tables are computed once per mission,
at reset (they appear in the observation, e.g. ``corner_mask`` ``(N, K)`` and ``pattern_mask``
``(N, K, P)``).

A new head is one class registered with :func:`register_head` and named in the env's ``heads``
argument after the required ``area``, ``start``, ``pattern`` (whose cycle positions 0, 1, 2 are
fixed: :func:`head_position`); the env's action space, masks and observation follow.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from envs.state import BatchState


@dataclass(frozen=True)
class Layout:
    """Sizes that fix the action and observation spaces.

    :param max_areas: ``N``, areas per mission after padding
    :param n_corners: ``K``, corners per area
    :param n_patterns: ``P``, coverage patterns
    """

    max_areas: int
    n_corners: int
    n_patterns: int


class Head:
    """One decision of the cycle. Subclass it and :func:`register_head` the subclass.

    Class attributes:

    * ``name``: the registry key (also the PettingZoo agent name);
    * ``mask_key``: observation key of the head's conditional mask table (``None``: not observed);
    * ``pending_key``: sequential-mode observation key of the head's pending choice (``-1`` until chosen);
    * ``dynamic``: whether the table depends on the dynamic state (only allowed for the first head).
    """

    name: ClassVar[str] = ""
    mask_key: ClassVar[str | None] = None
    pending_key: ClassVar[str] = ""
    dynamic: ClassVar[bool] = False

    def __init__(self, layout: Layout) -> None:
        self.layout = layout

    def n_actions(self) -> int:
        """Number of actions of this head."""
        raise NotImplementedError

    def table(self, state: BatchState, rows: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
        """Base mask of the head for every choice of the heads before it.

        The env intersects it with the real-area mask and, for a fixed head, with the fixed value.

        :param state: batch state (static fields of ``rows`` already loaded)
        :param rows: ``(R,)`` batch rows
        :param shape: ``(R, n_0, ..., n_h)``, the table's shape (the cycle's heads up to this one)
        :return: bool array broadcastable to ``shape``
        """
        return np.ones((1,) * len(shape), dtype=bool)

    def mask(self, state: BatchState, rows: np.ndarray, choices: Mapping[str, np.ndarray]) -> np.ndarray:
        """Valid actions given the choices of the heads before this one in the cycle.

        :param state: batch state
        :param rows: ``(R,)`` batch rows
        :param choices: head name -> ``(R,)`` choices of the earlier heads
        :return: ``(R, n_actions)`` bool
        """
        table = state.tables[self.name]
        prefix = tuple(choices[h] for h in state.cycle[: head_position(self.name, state.cycle)])
        return table[(rows, *prefix)]

    def allowed(
        self, state: BatchState, rows: np.ndarray, choices: Mapping[str, np.ndarray], values: np.ndarray
    ) -> np.ndarray:
        """Whether ``values`` are valid: ``mask(...)[i, values[i]]`` without building the whole mask.

        :param values: ``(R,)`` actions in ``[0, n_actions)``
        :return: ``(R,)`` bool
        """
        table = state.tables[self.name]
        prefix = tuple(choices[h] for h in state.cycle[: head_position(self.name, state.cycle)])
        return table[(rows, *prefix, values)]

    def apply(self, state: BatchState, rows: np.ndarray, choices: Mapping[str, np.ndarray]) -> None:
        """Effect of the (valid) choice ``choices[self.name]`` on the pending visit of ``rows``.

        :param state: batch state, modified in place
        :param rows: ``(R,)`` batch rows
        :param choices: head name -> ``(R,)`` choices of this head and the earlier ones
        """

    def reason(self, state: BatchState, row: int, choices: Mapping[str, int], value: int) -> str:
        """Why ``value`` is masked for ``row`` (completes "head 'x': index v ...")."""
        given = ", ".join(f"{h}={choices[h]}" for h in state.cycle[: head_position(self.name, state.cycle)])
        return f"is masked (given {given})" if given else "is masked"


class AreaHead(Head):
    """Which area to visit next: a real area not visited yet. ``N`` actions."""

    name = "area"
    mask_key = None  # the area part of ``action_mask`` is its mask
    pending_key = "pending_area"
    dynamic = True

    def n_actions(self) -> int:
        return self.layout.max_areas

    def table(self, state: BatchState, rows: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
        return state.area_mask[rows] & ~state.visited[rows]

    def mask(self, state: BatchState, rows: np.ndarray, choices: Mapping[str, np.ndarray]) -> np.ndarray:
        return state.area_mask[rows] & ~state.visited[rows]

    def allowed(
        self, state: BatchState, rows: np.ndarray, choices: Mapping[str, np.ndarray], values: np.ndarray
    ) -> np.ndarray:
        return state.area_mask[rows, values] & ~state.visited[rows, values]

    def apply(self, state: BatchState, rows: np.ndarray, choices: Mapping[str, np.ndarray]) -> None:
        # the entry, exit and coverage come from the start and pattern heads, which every cycle has
        state.visit_area[rows] = choices[self.name]

    def reason(self, state: BatchState, row: int, choices: Mapping[str, int], value: int) -> str:
        if not state.area_mask[row, value]:
            return f"is a padded area (the mission has {int(state.n[row])} areas)"
        if state.visited[row, value]:
            return "is already visited"
        return super().reason(state, row, choices, value)


class StartHead(Head):
    """Which corner to enter the chosen area by. ``K`` actions; the entry point is that corner
    (the area's center in cost model ``"tsp"``)."""

    name = "start"
    mask_key = "corner_mask"
    pending_key = "pending_corner"

    def n_actions(self) -> int:
        return self.layout.n_corners

    def table(self, state: BatchState, rows: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
        return state.corner_mask[rows]  # (R, N, K): an area's real corners (not its padded slots)

    def reason(self, state: BatchState, row: int, choices: Mapping[str, int], value: int) -> str:
        area = choices.get("area")
        if area is not None and not state.corner_mask[row, area, value]:
            return f"is a padded corner slot (area {area} has {int(state.corner_counts[row, area])} corners)"
        return super().reason(state, row, choices, value)

    def apply(self, state: BatchState, rows: np.ndarray, choices: Mapping[str, np.ndarray]) -> None:
        _, n, k, _ = state.entry_points.shape
        flat = (rows * n + choices["area"]) * k + choices[self.name]  # one flat gather: cheaper
        state.visit_entry[rows] = state.entry_points.reshape(-1, 2)[flat]


class PatternHead(Head):
    """Which coverage pattern to fly (``0 = lawnmower_v``, ``1 = lawnmower_h``, ``2 = spiral``).
    ``P`` actions; sets the exit point and the cost model's cost of the mode ``(start, pattern)``."""

    name = "pattern"
    mask_key = "pattern_mask"
    pending_key = "pending_pattern"

    def n_actions(self) -> int:
        return self.layout.n_patterns

    def table(self, state: BatchState, rows: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
        return state.corner_mask[rows][..., None]  # (R, N, K, 1): no pattern at a padded corner slot

    def apply(self, state: BatchState, rows: np.ndarray, choices: Mapping[str, np.ndarray]) -> None:
        _, n, k, p, _ = state.exit_points.shape
        flat = ((rows * n + choices["area"]) * k + choices["start"]) * p + choices[self.name]
        state.visit_exit[rows] = state.exit_points.reshape(-1, 2)[flat]
        costs = state.mode_costs
        state.visit_mode_cost[rows] = 0.0 if costs is None else costs.reshape(-1)[flat]


HEADS: dict[str, type[Head]] = {}
DEFAULT_CYCLE: tuple[str, ...] = ("area", "start", "pattern")
REQUIRED_HEADS: tuple[str, ...] = DEFAULT_CYCLE  # a Plan needs an order, corners and patterns
#: heads the mode DP can decide (an area's mode is its entry corner and pattern: ``envs.mode_dp``)
SOLVABLE_HEADS: tuple[str, ...] = ("start", "pattern")
#: the kinds of a head: the agent picks it, it is a constant (``fixed_heads``), or the mode DP
#: decides it for the whole order at episode end (``solved_heads``)
HEAD_KINDS: tuple[str, ...] = ("learned", "fixed", "solved")


def register_head(cls: type[Head], replace: bool = False) -> type[Head]:
    """Add a head class to :data:`HEADS` (usable as a class decorator).

    :param cls: a :class:`Head` subclass with a non-empty, unique ``name``
    :param replace: allow replacing a registered head of the same name
    :return: ``cls``
    """
    if not (isinstance(cls, type) and issubclass(cls, Head)):
        raise TypeError(f"register_head needs a Head subclass, got {cls!r}")
    if not cls.name or not cls.name.isidentifier():
        raise ValueError(f"head class {cls.__name__} needs a `name` that is an identifier, got {cls.name!r}")
    if cls.name in HEADS and HEADS[cls.name] is not cls and not replace:
        raise ValueError(f"a head named {cls.name!r} is already registered ({HEADS[cls.name].__name__})")
    HEADS[cls.name] = cls
    return cls


for _cls in (AreaHead, StartHead, PatternHead):
    register_head(_cls)


def head_kind(config: Any, name: str) -> str:
    """The kind of head ``name`` in an env configuration: ``"learned"``, ``"fixed"`` or ``"solved"``.

    :param config: an ``envs.config.EnvConfig`` (anything with ``heads``, ``fixed_heads`` and
        ``solved_heads``)
    :param name: a head of the configuration's cycle
    :raises ValueError: naming the head when it is not in the cycle
    """
    head_position(name, config.heads)
    if name in getattr(config, "solved_heads", ()):
        return "solved"
    if name in config.fixed_heads:
        return "fixed"
    return "learned"


def head_position(name: str, cycle: Sequence[str] = DEFAULT_CYCLE) -> int:
    """The cycle position of head ``name`` (the index of its action in a joint action).

    The required heads have fixed positions (``area`` 0, ``start`` 1, ``pattern`` 2: every cycle
    begins with them, :func:`resolve_cycle`); extra heads follow in the order of ``cycle``.

    :param name: a head name
    :param cycle: the cycle's head names (default: the default cycle)
    :raises ValueError: naming the head when it is not in ``cycle``
    """
    try:
        return tuple(cycle).index(name)
    except ValueError:
        raise ValueError(f"head {name!r} is not in the cycle {list(cycle)}") from None


#: positions of the required heads (fixed by :func:`resolve_cycle`)
_REQUIRED_POSITIONS: tuple[int, int, int] = tuple(head_position(h) for h in REQUIRED_HEADS)  # type: ignore[assignment]


def required_choices(actions: Any) -> tuple[Any, Any, Any]:
    """The ``(area, start, pattern)`` columns of joint actions, found by head name.

    :param actions: ``(..., n_heads)`` numpy array or torch tensor, one joint action per row
    :return: three ``(...)`` views: the area, start-corner and pattern choices
    """
    a, k, z = _REQUIRED_POSITIONS  # looked up once: this runs at every decoder step
    return actions[..., a], actions[..., k], actions[..., z]


def resolve_cycle(names: tuple[str, ...] | list[str], layout: Layout) -> list[Head]:
    """Instantiate the heads of a cycle, checking the names.

    :raises ValueError: naming an unknown or repeated head, a cycle without the required heads, or a
        head at a position of a required one (extra heads go after ``area``, ``start``, ``pattern``)
    """
    names = tuple(names)
    for name in names:
        if name not in HEADS:
            raise ValueError(f"unknown head {name!r}; registered heads: {sorted(HEADS)}")
    if len(set(names)) != len(names):
        raise ValueError(f"heads must not repeat, got {list(names)}")
    if not names or names[0] != "area":
        raise ValueError(f"the cycle must start with head 'area', got {list(names)}")
    missing = [h for h in REQUIRED_HEADS if h not in names]
    if missing:
        raise ValueError(f"the cycle needs the heads {list(REQUIRED_HEADS)}; missing {missing}")
    if [h for h in names if h in REQUIRED_HEADS] != list(REQUIRED_HEADS):
        raise ValueError(f"heads {list(REQUIRED_HEADS)} must come in that order, got {list(names)}")
    for h, name in enumerate(names[: len(REQUIRED_HEADS)]):
        if name != REQUIRED_HEADS[h]:
            raise ValueError(
                f"head {name!r} at cycle position {h}: the cycle must begin with {list(REQUIRED_HEADS)}; "
                f"extra heads go after them, got {list(names)}"
            )
    heads = [HEADS[name](layout) for name in names]
    for h in heads[1:]:
        if h.dynamic:
            raise ValueError(f"head {h.name!r} is dynamic; only the first head of the cycle may be")
    return heads
