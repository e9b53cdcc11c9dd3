"""Learning-free solvers of the coverage-routing problem, on the full mode cost tensor.

``solve(mission, method, **options) -> Plan`` dispatches through :data:`SOLVERS` (name →
:class:`SolverSpec`, the one registry of :mod:`rf_sb3.solvers.registry`); ``solve_with_info`` also
returns the solver's report (``optimal``, ``lower_bound``, ``time_s``, ...). Every plan is built by
``envs.make_plan``, so its cost comes from the geometry.

Common options: ``cost_model`` (``"transit"``, ``"mission"``, ``"tsp"``), ``seed``, ``time_limit``;
``fixed_modes`` (every area's mode fixed in advance) for all but ``fixed_entry``; method-specific ones
are the keyword arguments of each ``solve_*`` function. The solvers import only ``envs`` and their
own kernels — never the policy or the algorithms.

Each solver's numba kernels sit beside it (the mode DP and tour cost every solver uses are in
``envs/mode_dp.py``, because the env's solved heads use them too; ``_held_karp_kernels``: ``exact``; ``_nearest_kernels``: ``nearest``;
``_exact_polish_kernels``, ``_insertion_scoring``, ``_move_eval_kernels`` and
``_fast_descent_kernels``: ``local_search``), built from the min-plus products of ``_minplus``.
They are compiled on first use and cached (``cache=True``); numba's cache checks only the file of
the cached kernel itself, so after editing a kernel module that others call (``_minplus``,
``envs/mode_dp.py``, ``_move_eval_kernels``, ``_insertion_scoring``) delete
``rf_sb3/solvers/__pycache__`` (and ``envs/__pycache__``).

For callers that refine many plans of one mission (the planner): :func:`make_problem` builds the
mission's cost tensor once (a :class:`Problem`), :func:`exact_modes_plan` gives an order its exact
modes on it, and :func:`to_plan` turns a tour in the problem's mode indices into a validated plan.
"""

from __future__ import annotations

from envs import Mission, Plan
from rf_sb3.solvers._common import Problem, check_positive, check_seed, make_problem, to_plan
from rf_sb3.solvers.mode_dp import exact_modes_plan
from rf_sb3.solvers.registry import SOLVERS, SolverFn, SolverSpec, get_solver, register_solver, solver_names


def solver_options(method: str) -> dict[str, object]:
    """The options of a method and their defaults.

    :raises ValueError: for an unknown method
    """
    return get_solver(method).options()


def solve_with_info(mission: Mission, method: str, **options: object) -> tuple[Plan, dict]:
    """Solve a mission and return the plan with the solver's report.

    :param mission: the mission
    :param method: a name in :data:`SOLVERS`
    :param options: the method's options (see :func:`solver_options`)
    :return: ``(plan, info)``; ``info`` has at least ``optimal`` (proven), ``lower_bound``
        (``None`` if unknown) and ``time_s``
    :raises ValueError: naming an unknown method or option, or a bad option value (``time_limit``
        must be positive or ``None`` and ``seed`` a non-negative integer, for every method), or a
        cost model or mission size the method does not take
    """
    spec = get_solver(method)
    valid = spec.options()
    unknown = sorted(set(options) - set(valid))
    if unknown:
        raise ValueError(f"unknown option(s) {unknown} for solver {method!r}; valid: {sorted(valid)}")
    if "time_limit" in options:  # common options, checked alike for every method
        check_positive("time_limit", options["time_limit"], allow_none=True)
    if "seed" in options:
        check_seed(options["seed"])
    cost_model = options.get("cost_model", valid.get("cost_model", "transit"))
    if cost_model not in spec.accepted_cost_models():
        raise ValueError(
            f"solver {method!r} does not take cost_model={cost_model!r}; it takes {list(spec.accepted_cost_models())}"
        )
    if spec.max_n is not None and isinstance(mission, Mission) and mission.n_areas > spec.max_n:
        raise ValueError(f"solver {method!r} takes at most {spec.max_n} areas, got {mission.n_areas}")
    return spec(mission, **options)


def solve(mission: Mission, method: str, **options: object) -> Plan:
    """Solve a mission with a learning-free method; the plan's cost comes from the geometry.

    :param mission: the mission
    :param method: a name in :data:`SOLVERS` (:func:`solver_names`): ``"exact"``, ``"mode_dp"``,
        ``"nearest"``, ``"two_stage"``, ``"local_search"``, ``"lkh"``, ``"ortools"``,
        ``"fixed_entry"`` and any registered with :func:`register_solver`
    :param options: the method's options (see :func:`solver_options`)
    :return: the plan (``plan.info`` holds the solver's report)
    """
    return solve_with_info(mission, method, **options)[0]


__all__ = [
    "SOLVERS",
    "Problem",
    "SolverFn",
    "SolverSpec",
    "exact_modes_plan",
    "get_solver",
    "make_problem",
    "register_solver",
    "solve",
    "solve_with_info",
    "solver_names",
    "solver_options",
    "to_plan",
]
