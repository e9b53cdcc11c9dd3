"""Learning-free solvers of the coverage-routing problem, on the full mode cost tensor.

``solve(mission, method, **options) -> Plan`` dispatches through :data:`SOLVERS` (name → function);
``solve_with_info`` also returns the solver's report (``optimal``, ``lower_bound``, ``time_s``, ...).
Every plan is built by ``envs.make_plan``, so its cost comes from the geometry.

Common options: ``cost_model`` (``"transit"``, ``"mission"``, ``"tsp"``), ``seed``, ``time_limit``;
``fixed_modes`` (every area's mode fixed in advance) for all but ``fixed_entry``; method-specific ones
are the keyword arguments of each ``solve_*`` function. The solvers import only ``envs`` and their
own kernels — never the policy or the algorithms.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable

from envs import Mission, Plan
from rf_sb3.solvers._common import check_positive, check_seed
from rf_sb3.solvers.exact import solve_exact
from rf_sb3.solvers.fixed_entry import solve_fixed_entry
from rf_sb3.solvers.lkh import solve_lkh
from rf_sb3.solvers.local_search import solve_local_search
from rf_sb3.solvers.mode_dp import solve_mode_dp
from rf_sb3.solvers.nearest import solve_nearest
from rf_sb3.solvers.ortools_routing import solve_ortools
from rf_sb3.solvers.two_stage import solve_two_stage

SolverFn = Callable[..., tuple[Plan, dict]]

#: method name → ``fn(mission, **options) -> (plan, info)``
SOLVERS: dict[str, SolverFn] = {
    "exact": solve_exact,
    "mode_dp": solve_mode_dp,
    "nearest": solve_nearest,
    "two_stage": solve_two_stage,
    "local_search": solve_local_search,
    "lkh": solve_lkh,
    "ortools": solve_ortools,
    "fixed_entry": solve_fixed_entry,
}


def register_solver(name: str, fn: SolverFn) -> None:
    """Add a solver to :data:`SOLVERS` (``fn(mission, **options) -> (plan, info)``)."""
    if name in SOLVERS:
        raise ValueError(f"solver {name!r} is already registered")
    SOLVERS[name] = fn


def solver_options(method: str) -> dict[str, object]:
    """The options of a method and their defaults.

    :raises ValueError: for an unknown method
    """
    fn = _lookup(method)
    params = list(inspect.signature(fn).parameters.values())[1:]
    return {p.name: p.default for p in params}


def _lookup(method: str) -> SolverFn:
    if method not in SOLVERS:
        raise ValueError(f"unknown solver method {method!r}; choose one of {sorted(SOLVERS)}")
    return SOLVERS[method]


def solve_with_info(mission: Mission, method: str, **options: object) -> tuple[Plan, dict]:
    """Solve a mission and return the plan with the solver's report.

    :param mission: the mission
    :param method: a name in :data:`SOLVERS`
    :param options: the method's options (see :func:`solver_options`)
    :return: ``(plan, info)``; ``info`` has at least ``optimal`` (proven), ``lower_bound``
        (``None`` if unknown) and ``time_s``
    :raises ValueError: naming an unknown method or option, or a bad option value (``time_limit``
        must be positive or ``None`` and ``seed`` a non-negative integer, for every method)
    """
    fn = _lookup(method)
    valid = solver_options(method)
    unknown = sorted(set(options) - set(valid))
    if unknown:
        raise ValueError(f"unknown option(s) {unknown} for solver {method!r}; valid: {sorted(valid)}")
    if "time_limit" in options:  # common options, checked alike for every method
        check_positive("time_limit", options["time_limit"], allow_none=True)
    if "seed" in options:
        check_seed(options["seed"])
    return fn(mission, **options)


def solve(mission: Mission, method: str, **options: object) -> Plan:
    """Solve a mission with a learning-free method; the plan's cost comes from the geometry.

    :param mission: the mission
    :param method: ``"exact"``, ``"mode_dp"``, ``"nearest"``, ``"two_stage"``, ``"local_search"``,
        ``"lkh"``, ``"ortools"`` or ``"fixed_entry"``
    :param options: the method's options (see :func:`solver_options`)
    :return: the plan (``plan.info`` holds the solver's report)
    """
    return solve_with_info(mission, method, **options)[0]


__all__ = ["SOLVERS", "register_solver", "solve", "solve_with_info", "solver_options"]
