"""Benchmark methods: a plug-in interface and a registry (name → factory), no if-chains.

A method turns missions into plans. Every solver of the solver registry
(``rf_sb3.solvers.SOLVERS``) is a method under its own name, and so is the learned planner
(``routeformer``, :mod:`rf_sb3.benchmarking.routeformer_method`); anything else plugs in with
:func:`register_method`, either with a factory or with a lazy ``"module:attribute"`` string so
that heavy imports happen only when the method is used (as ``routeformer`` is registered)::

    register_method("routeformer", "rf_sb3.benchmarking.routeformer_method:factory")

A solver added later with ``rf_sb3.solvers.register_solver`` is found too (:func:`make_method`
falls back to the solver registry).

A factory is called with the method's options as keyword arguments and returns a :class:`Method`.
"""

from __future__ import annotations

import ast
import importlib
import os
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from envs import Mission, Plan


@dataclass(frozen=True)
class MethodResult:
    """One mission's outcome.

    :param plan: the plan (cost from the geometry)
    :param time_s: wall-clock seconds spent on this mission
    :param optimal: whether the method proved the plan optimal
    :param lower_bound: a proven lower bound on the optimum, or ``None``
    """

    plan: Plan
    time_s: float
    optimal: bool = False
    lower_bound: float | None = None


class Method(ABC):
    """A planner under benchmark.

    :param label: the name shown in tables (defaults to the registry spec)
    """

    #: registry name of the method
    name: str = "method"

    def __init__(self, label: str | None = None) -> None:
        self.label = label or self.name

    def options(self) -> dict:
        """JSON-ready options; part of the result-cache key."""
        return {}

    def version(self) -> str:
        """Changes whenever results would change for the same options (part of the cache key)."""
        return "1"

    def warmup(self, mission: Mission, cost_model: str) -> None:
        """Pay one-time costs (compilation, model loading) before anything is timed."""
        self.solve_batch([mission], cost_model)

    @abstractmethod
    def solve_one(self, mission: Mission, cost_model: str) -> MethodResult:
        """Plan one mission."""

    def solve_batch(
        self, missions: Sequence[Mission], cost_model: str, progress: Callable[[int], None] | None = None
    ) -> list[MethodResult]:
        """Plan many missions (override to batch, e.g. a policy on a GPU; then report per-mission
        time as the batch time divided by the batch size).

        :param missions: the missions
        :param cost_model: the cost model of the plans
        :param progress: called with the number of missions finished since the last call
        """
        out = []
        for m in missions:
            out.append(self.solve_one(m, cost_model))
            if progress is not None:
                progress(1)
        return out


def thread_budget() -> int | None:
    """The threads a solver may use, as the user asked through ``OMP_NUM_THREADS`` (a positive
    integer), else ``None`` (each solver's own default)."""
    try:
        n = int(os.environ.get("OMP_NUM_THREADS", ""))
    except ValueError:
        return None
    return n if n > 0 else None


class SolverMethod(Method):
    """A learning-free solver of :mod:`rf_sb3.solvers`, one mission at a time.

    A solver with a ``workers`` option (``exact``'s CP-SAT back-end, 2 threads by default, the one
    solver that runs more than one thread) gets ``workers = OMP_NUM_THREADS`` when that is set and
    the spec does not say otherwise (:func:`thread_budget`), so ``OMP_NUM_THREADS=1`` means one core.

    :param solver: the solver name
    :param label: table label
    :param options: the solver's options (validated now)
    """

    def __init__(self, solver: str, label: str | None = None, **options: object) -> None:
        from rf_sb3.solvers import solver_options

        valid = solver_options(solver)  # raises for an unknown solver
        unknown = sorted(set(options) - set(valid) - {"cost_model"})
        if unknown:
            raise ValueError(f"unknown option(s) {unknown} for solver {solver!r}; valid: {sorted(valid)}")
        if "cost_model" in options:
            raise ValueError("give cost_model to the benchmark, not to a method")
        self.name = solver
        self._options = dict(options)
        budget = thread_budget()
        if "workers" in valid and "workers" not in options and budget is not None:
            self._options["workers"] = budget
        super().__init__(label)

    def options(self) -> dict:
        return {k: (v.tolist() if hasattr(v, "tolist") else v) for k, v in sorted(self._options.items())}

    def version(self) -> str:
        return "solvers-2"  # 2: local_search rewritten (issue 14), older cached results are stale

    def warmup(self, mission: Mission, cost_model: str) -> None:
        # compile the numba kernels once; a cheap solve suffices for the costly solvers
        from rf_sb3.solvers import solve

        small = Mission(
            mission.corners[: min(6, mission.n_areas)], sweep_width=mission.sweep_width, validate=False
        )
        solve(small, "local_search", cost_model=cost_model, restarts=1)
        self.solve_one(small if self.name in ("exact", "ortools") else mission, cost_model)

    def solve_one(self, mission: Mission, cost_model: str) -> MethodResult:
        from rf_sb3.solvers import solve_with_info

        t0 = time.perf_counter()
        plan, info = solve_with_info(mission, self.name, cost_model=cost_model, **self._options)
        dt = time.perf_counter() - t0
        lb = info.get("lower_bound")
        return MethodResult(plan, dt, bool(info.get("optimal", False)), None if lb is None else float(lb))


MethodFactory = Callable[..., Method]

#: method name → factory (or lazy ``"module:attribute"``)
METHODS: dict[str, MethodFactory | str] = {}


def register_method(name: str, factory: MethodFactory | str, overwrite: bool = False) -> None:
    """Register a benchmark method.

    :param name: the name used in ``--methods``
    :param factory: ``factory(label=..., **options) -> Method``, or ``"module:attribute"`` of one
    :param overwrite: replace an existing entry
    """
    if not overwrite and name in METHODS:
        raise ValueError(f"benchmark method {name!r} is already registered")
    METHODS[name] = factory


def _solver_factory(solver: str) -> MethodFactory:
    def factory(label: str | None = None, **options: object) -> Method:
        return SolverMethod(solver, label=label, **options)

    return factory


def _register_solvers() -> None:
    """Register every solver of the solver registry (not yet here) as a method of the same name."""
    from rf_sb3.solvers import SOLVERS

    for name in SOLVERS:
        if name not in METHODS:
            register_method(name, _solver_factory(name))


_register_solvers()
#: the learned planner (imported only when used: it needs torch and a model)
register_method("routeformer", "rf_sb3.benchmarking.routeformer_method:factory")


def _parse_value(text: str) -> object:
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text


def parse_spec(spec: str) -> tuple[str, dict]:
    """``"lkh:runs=5:max_candidates=20"`` → ``("lkh", {"runs": 5, "max_candidates": 20})``.

    :raises ValueError: for an option without ``=``
    """
    name, *parts = spec.strip().split(":")
    options = {}
    for part in parts:
        if "=" not in part:
            raise ValueError(f"method spec {spec!r}: option {part!r} must be key=value")
        key, value = part.split("=", 1)
        options[key.strip()] = _parse_value(value.strip())
    return name.strip(), options


def make_method(spec: str) -> Method:
    """Build a registered method from a spec ``name[:key=value[:key=value ...]]``.

    :raises ValueError: naming an unknown method (and the known ones) or a bad option
    """
    name, options = parse_spec(spec)
    _register_solvers()  # solvers registered since this module was imported
    if name not in METHODS:
        raise ValueError(f"unknown benchmark method {name!r}; registered: {sorted(METHODS)}")
    factory = METHODS[name]
    if isinstance(factory, str):
        module, _, attr = factory.partition(":")
        factory = getattr(importlib.import_module(module), attr)
    return factory(label=spec.strip(), **options)
