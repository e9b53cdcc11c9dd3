"""The solver registry: one mapping from a method name to its solver and what it can do.

:data:`SOLVERS` is read by :func:`rf_sb3.solvers.solve`, the ``Planner`` (``method=``), the
benchmark harness (``rf_sb3.benchmarking.METHODS``) and the command line (``rf-sb3 plan --method``,
``rf-sb3 demo --solvers``); a solver added with :func:`register_solver` is seen by all of them.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from dataclasses import dataclass

from envs import COST_MODELS, Mission, Plan
from rf_sb3.solvers.exact import solve_exact
from rf_sb3.solvers.fixed_entry import solve_fixed_entry
from rf_sb3.solvers.lkh import solve_lkh
from rf_sb3.solvers.local_search import solve_local_search
from rf_sb3.solvers.mode_dp import solve_mode_dp
from rf_sb3.solvers.nearest import solve_nearest
from rf_sb3.solvers.ortools_routing import solve_ortools
from rf_sb3.solvers.two_stage import solve_two_stage

SolverFn = Callable[..., tuple[Plan, dict]]


@dataclass(frozen=True)
class SolverSpec:
    """A registered solver: ``spec(mission, **options) -> (plan, info)`` calls ``fn``.

    :param name: the method name
    :param fn: ``fn(mission, **options) -> (plan, info)``; its keyword arguments are the options
    :param summary: one line for listings
    :param exact: whether it proves its plans optimal (``info["optimal"]``)
    :param cost_models: the cost models it accepts (``None``: every registered one, now and later:
        a solver that works on ``envs.mode_cost_tensor`` prices any cost model)
    :param max_n: the most areas it takes with its default options (``None``: any)
    :param free_modes: whether it chooses every area's mode itself (``False``: they are fixed in
        advance, so it is not a real baseline)
    """

    name: str
    fn: SolverFn
    summary: str = ""
    exact: bool = False
    cost_models: tuple[str, ...] | None = None
    max_n: int | None = None
    free_modes: bool = True

    def __call__(self, mission: Mission, **options: object) -> tuple[Plan, dict]:
        return self.fn(mission, **options)

    def accepted_cost_models(self) -> tuple[str, ...]:
        """The cost models it takes now (``cost_models``, or every registered one)."""
        return tuple(COST_MODELS) if self.cost_models is None else self.cost_models

    def options(self) -> dict[str, object]:
        """The solver's options and their defaults (its keyword arguments after the mission)."""
        params = list(inspect.signature(self.fn).parameters.values())[1:]
        return {p.name: p.default for p in params}


#: method name → :class:`SolverSpec`
SOLVERS: dict[str, SolverSpec] = {}


def register_solver(name: str, fn: SolverFn, **capabilities: object) -> SolverSpec:
    """Add a solver to :data:`SOLVERS`.

    :param name: the method name
    :param fn: ``fn(mission, **options) -> (plan, info)``
    :param capabilities: :class:`SolverSpec` fields (``summary``, ``exact``, ``cost_models``,
        ``max_n``, ``free_modes``)
    :raises ValueError: if the name is taken
    """
    if name in SOLVERS:
        raise ValueError(f"solver {name!r} is already registered")
    spec = SolverSpec(name, fn, **capabilities)
    SOLVERS[name] = spec
    return spec


def solver_names() -> list[str]:
    """The registered method names, sorted."""
    return sorted(SOLVERS)


def get_solver(method: str) -> SolverSpec:
    """The registered solver of a method name.

    :raises ValueError: naming the unknown method and every registered one
    """
    spec = SOLVERS.get(method) if isinstance(method, str) else None
    if spec is None:
        raise ValueError(f"unknown solver method {method!r}; choose one of {solver_names()}")
    return spec


register_solver("exact", solve_exact, summary="proven optimum: Held-Karp, CP-SAT beyond max_n", exact=True)
register_solver("mode_dp", solve_mode_dp, summary="exact modes for a given order (default 0 .. n-1)")
register_solver("nearest", solve_nearest, summary="nearest neighbour over modes, modes by mode DP")
register_solver("two_stage", solve_two_stage, summary="LKH-3 tour of the centers, modes by mode DP")
register_solver("local_search", solve_local_search, summary="iterated local search, exact modes")
register_solver("lkh", solve_lkh, summary="LKH-3 on the Noon-Bean transform of the whole problem")
register_solver("ortools", solve_ortools, summary="OR-Tools routing with one disjunction per area")
register_solver(
    "fixed_entry",
    solve_fixed_entry,
    summary="the paper's comparison: every mode fixed in advance, order by LKH-3",
    free_modes=False,
)
