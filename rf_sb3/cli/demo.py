"""``rf-sb3 demo``: where learning pays, in a short table over seeded missions.

For each regime (default ``paper`` and ``dense``, each planned by its own shipped model) the demo
draws ``--missions`` seeded missions and plans them with the model and with solvers. The table
shows, per planner, the gap to the best of the planners shown on each mission (averaged over the
missions), the number of missions on which it is the best (ties count) and the time per mission.
The model plans all the missions of a regime in one batched call (timed, then divided by the
missions); solvers plan one mission at a time. Every planner first plans untimed (numba
compilation, model loading). torch runs on one thread (``--threads``) so that the times compare
with the single-threaded solvers. With no shipped model for a regime (or one that cannot take its
missions) one line says so and the solvers are shown. ``--png`` draws the model's plan of the
first regime's first mission (the best solver plan when no model plans).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

from envs import REGIMES, Mission, Plan, make_missions, plan_cost

#: the solvers shown beside the model
DEFAULT_SOLVERS = "two_stage,local_search"
#: the regimes of the default table: those with a shipped model of their own
DEFAULT_REGIMES = ("paper", "dense")
#: seeded missions per regime (the whole default demo takes seconds on one core)
DEFAULT_MISSIONS = 24
#: relative tolerance under which a plan counts as the best of a mission
BEST_RTOL = 1e-9


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--regime",
        action="append",
        choices=REGIMES,
        default=None,
        help=f"regime of the missions; repeat for several (default: {', '.join(DEFAULT_REGIMES)})",
    )
    parser.add_argument("--n", type=int, default=20, help="areas per mission")
    parser.add_argument("--missions", type=int, default=DEFAULT_MISSIONS, help="seeded missions per regime")
    parser.add_argument("--seed", type=int, default=0, help="seed of the missions, the solvers and sampling")
    parser.add_argument(
        "--model",
        default=None,
        help="shipped model name or model .zip for every regime "
        "(default: the regime's own shipped model, else the shipped default model)",
    )
    parser.add_argument(
        "--trust-checkpoint",
        action="store_true",
        help="--model is a training checkpoint you trust (SB3 unpickles it, which can run code)",
    )
    parser.add_argument("--decode", default="symmetry", choices=["greedy", "sample", "symmetry"])
    parser.add_argument("--refine", default="mode_dp", help="None, mode_dp or local_search (model plans)")
    parser.add_argument(
        "--starts",
        type=int,
        default=4,
        help="greedy rollouts per mission and symmetry, multi-start (Planner.plan; default 4, 1: none)",
    )
    parser.add_argument(
        "--solvers", default=DEFAULT_SOLVERS, help=f"comma-separated solvers (default {DEFAULT_SOLVERS})"
    )
    parser.add_argument("--cost-model", default="transit", choices=["transit", "mission"])
    parser.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch threads of the model (default 1, as the solvers use; 0: torch's own default)",
    )
    parser.add_argument("--png", default=None, help="write a picture of one mission's plan (.png or .svg)")


def _model_name(args: argparse.Namespace, regime: str) -> str | None:
    """The model that plans ``regime``: ``--model``, else the regime's shipped model, else the default."""
    from rf_sb3.models.registry import DOCUMENTED_MODELS

    if args.model is not None:
        return args.model
    return regime if regime in DOCUMENTED_MODELS else None


def _load(args: argparse.Namespace, name: str | None):
    """The planner of model ``name``, or ``None`` after one line saying no such shipped model ships."""
    from rf_sb3.models.registry import DEFAULT_MODEL, ModelNotFoundError, shipped_names
    from rf_sb3.planner import Planner

    try:
        return Planner.load(
            name, device="auto", cost_model=args.cost_model, seed=args.seed, trusted=args.trust_checkpoint
        )
    except ModelNotFoundError:
        if args.model is not None:
            raise
        shipped = ", ".join(shipped_names()) or "none"
        print(
            f"no shipped model {name or DEFAULT_MODEL!r} in this version (shipped: {shipped}); "
            "showing the solvers only (rf-sb3 demo --model PATH plans with a trained model)"
        )
        return None


def _model_plans(
    args: argparse.Namespace, planner, name: str, missions: list[Mission]
) -> tuple[str, list[Plan], float] | None:
    """The model's (label, plans, seconds per mission), or ``None`` after one line saying why it cannot plan."""
    n_areas = max(m.n_areas for m in missions)
    if planner.max_areas is not None and n_areas > planner.max_areas:
        print(f"the model takes at most {planner.max_areas} areas, the missions have {n_areas}: solvers only")
        return None
    refine = None if args.refine in ("None", "none", "") else args.refine

    def plan(ms: list[Mission]) -> list[Plan]:
        return planner.plan(ms, decode=args.decode, refine=refine, starts=args.starts)

    plan(missions[:2])  # warm-up: compilation, caches
    t0 = time.perf_counter()
    plans = plan(missions)  # one batched call
    dt = (time.perf_counter() - t0) / len(missions)
    starts = f" x {args.starts} starts" if args.starts > 1 else ""
    return f"routeformer {name} ({args.decode}{starts}{' + ' + refine if refine else ''})", plans, dt


def _solver_plans(solve: Callable, name: str, missions: list[Mission], args) -> tuple[str, list[Plan], float]:
    """A solver's (name, plans, seconds per mission): one mission at a time, after an untimed one."""
    options = {"cost_model": args.cost_model, "seed": args.seed}
    solve(missions[0], name, **options)  # warm-up: numba compilation
    t0 = time.perf_counter()
    plans = [solve(m, name, **options) for m in missions]
    return name, plans, (time.perf_counter() - t0) / len(missions)


def _check(args: argparse.Namespace) -> list[str]:
    """The solvers asked for; raises ``ValueError`` naming the first bad option."""
    from rf_sb3.solvers import SOLVERS, solver_names

    if args.n < 1:
        raise ValueError(f"--n: must be a positive number of areas, got {args.n}")
    if args.missions < 1:
        raise ValueError(f"--missions: must be a positive number of missions, got {args.missions}")
    if args.threads < 0:
        raise ValueError(
            f"--threads: must be a positive number of threads (0: torch's default), got {args.threads}"
        )
    if args.starts < 1:
        raise ValueError(f"--starts: must be a positive integer, got {args.starts}")
    solvers = [s.strip() for s in args.solvers.split(",") if s.strip()]
    for s in solvers:
        if s not in SOLVERS:
            raise ValueError(f"--solvers: unknown solver {s!r}; choose from {solver_names()}")
    if args.png is not None:
        from rf_sb3.viz import picture_format

        picture_format(args.png)  # a bad suffix fails before any work
    return solvers


def run(args: argparse.Namespace) -> int:
    from rf_sb3.solvers import solve

    solvers = _check(args)
    if args.threads > 0:
        import torch

        torch.set_num_threads(args.threads)
    regimes = list(dict.fromkeys(args.regime or DEFAULT_REGIMES))
    print(
        f"{args.missions} seeded missions per regime (n={args.n}, seed={args.seed}); cost model "
        f"{args.cost_model}; torch threads {args.threads or 'default'}"
    )
    table: list[tuple[str, str, float, int, float]] = []  # regime, label, mean gap %, best on, s / mission
    drawn: tuple[Mission, str, Plan] | None = None  # the first regime's first mission
    planners: dict[str | None, object] = {}
    for regime in regimes:
        missions = make_missions(regime, args.n, args.missions, seed=args.seed)
        rows: list[tuple[str, list[Plan], float]] = []
        name = _model_name(args, regime)
        if name not in planners:
            planners[name] = _load(args, name)
        model = None
        if planners[name] is not None:
            from rf_sb3.models.registry import DEFAULT_MODEL

            model = _model_plans(args, planners[name], name or DEFAULT_MODEL, missions)
            if model is not None:
                rows.append(model)
        rows += [_solver_plans(solve, s, missions, args) for s in solvers]
        if not rows:
            continue
        costs = np.array([[p.cost for p in plans] for _, plans, _ in rows])  # (planners, missions)
        best = costs.min(axis=0)
        gaps = 100 * (costs / best - 1)
        for (label, _, dt), gap, cost in zip(rows, gaps, costs):
            table.append((regime, label, float(gap.mean()), int(np.sum(cost <= best * (1 + BEST_RTOL))), dt))
        if drawn is None:  # the model's plan, else the best solver plan
            label, plans, _ = rows[0] if model is not None else rows[int(np.argmin(costs[:, 0]))]
            drawn = (missions[0], label, plans[0])
    if table:
        width = max(len(label) for _, label, _, _, _ in table)
        rw = max(len("regime"), *(len(r) for r, *_ in table))
        print(f"{'regime':<{rw}}  {'planner':<{width}}  {'gap':>8}  {'best on':>9}  {'time / mission':>14}")
        for regime, label, gap, wins, dt in table:
            print(
                f"{regime:<{rw}}  {label:<{width}}  {gap:>6.2f} %  {wins:>3} / {args.missions:<3}  "
                f"{1000 * dt:>11.1f} ms"
            )
        print("gap: cost / the best plan shown of the mission - 1, averaged over the missions;")
        print("best on: missions where it is the best plan shown (ties count);")
        print(
            "time: the model plans a regime's missions in one batched call (its time divided by the "
            "missions), solvers one mission at a time; each planner plans untimed first"
        )
    if drawn is not None:
        mission, label, plan = drawn
        check = plan_cost(mission, plan, args.cost_model)
        print(
            f"mission 0 of {regimes[0]}, plan of {label}: cost ({args.cost_model}) {plan.cost:.4f} "
            f"(recomputed from geometry {check:.4f}), transit {plan.transit:.4f}, coverage {plan.coverage:.4f}"
        )
        if args.png is not None:
            from rf_sb3.viz import save_plan_figure

            save_plan_figure(args.png, mission, plan, title=f"{label}: cost {plan.cost:.4f}")
            print(f"picture: {args.png}")
    return 0
