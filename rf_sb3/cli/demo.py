"""``rf-sb3 demo``: draw one seeded mission and plan it with the shipped model and with solvers, side by side.

Each planner plans the mission once untimed (numba compilation, model loading), then once timed;
the table shows the cost, the gap to the best plan shown and the time of that one plan. With no
shipped model (or one that cannot take the mission) one line says so and the solvers are shown.
``--png`` draws the model's plan (the best solver plan when no model plans).
"""

from __future__ import annotations

import argparse
import time

from envs import PATTERN_NAMES, REGIMES, Mission, Plan, make_missions, plan_cost

#: the solvers shown beside the model
DEFAULT_SOLVERS = "two_stage,local_search"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--regime", choices=REGIMES, default="paper")
    parser.add_argument("--n", type=int, default=20, help="areas in the mission")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--model", default=None, help="shipped model name or model .zip (default: the shipped default model)"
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
    parser.add_argument("--png", default=None, help="write a picture of the plan (.png or .svg)")


def _timed(fn) -> tuple[Plan, float]:
    fn()  # warm-up: compilation, caches
    t0 = time.perf_counter()
    plan = fn()
    return plan, time.perf_counter() - t0


def _model_row(args: argparse.Namespace, mission: Mission) -> tuple[str, Plan, float] | None:
    """The model's (label, plan, seconds), or ``None`` after one line saying why there is none."""
    from rf_sb3.models.registry import DEFAULT_MODEL, ModelNotFoundError, shipped_names
    from rf_sb3.planner import Planner

    refine = None if args.refine in ("None", "none", "") else args.refine
    try:
        planner = Planner.load(
            args.model,
            device="auto",
            cost_model=args.cost_model,
            seed=args.seed,
            trusted=args.trust_checkpoint,
        )
    except ModelNotFoundError:
        if args.model is not None:
            raise
        shipped = ", ".join(shipped_names()) or "none"
        print(
            f"no shipped model {DEFAULT_MODEL!r} in this version (shipped: {shipped}); "
            "showing the solvers only (rf-sb3 demo --model PATH plans with a trained model)"
        )
        return None
    if planner.max_areas is not None and mission.n_areas > planner.max_areas:
        print(
            f"the model takes at most {planner.max_areas} areas, the mission has {mission.n_areas}: solvers only"
        )
        return None
    plan, dt = _timed(lambda: planner.plan(mission, decode=args.decode, refine=refine, starts=args.starts))
    name = args.model or DEFAULT_MODEL
    starts = f" x {args.starts} starts" if args.starts > 1 else ""
    return f"routeformer {name} ({args.decode}{starts}{' + ' + refine if refine else ''})", plan, dt


def run(args: argparse.Namespace) -> int:
    from rf_sb3.solvers import SOLVERS, solve, solver_names

    solvers = [s.strip() for s in args.solvers.split(",") if s.strip()]
    for s in solvers:
        if s not in SOLVERS:
            raise ValueError(f"--solvers: unknown solver {s!r}; choose from {solver_names()}")
    if args.png is not None:
        from rf_sb3.viz import picture_format

        picture_format(args.png)  # a bad suffix fails before any work
    mission = make_missions(args.regime, args.n, 1, seed=args.seed)[0]
    print(f"mission: regime={args.regime} n={mission.n_areas} seed={args.seed}; cost model {args.cost_model}")
    rows: list[tuple[str, Plan, float]] = []
    model = _model_row(args, mission)
    if model is not None:
        rows.append(model)
    for s in solvers:
        plan, dt = _timed(lambda s=s: solve(mission, s, cost_model=args.cost_model, seed=args.seed))
        rows.append((s, plan, dt))
    best = min(p.cost for _, p, _ in rows)
    width = max(len(label) for label, _, _ in rows)
    print(f"{'planner':<{width}}  {'cost':>8}  {'gap':>8}  {'time / plan':>11}")
    for label, plan, dt in rows:
        print(
            f"{label:<{width}}  {plan.cost:>8.4f}  {100 * (plan.cost / best - 1):>7.2f} %  {1000 * dt:>8.1f} ms"
        )
    print("gap: cost / best plan shown - 1; time: one plan, after an untimed warm-up plan")
    label, plan, _ = rows[0] if model is not None else min(rows, key=lambda r: r[1].cost)
    print(f"plan of {label}:")
    print(f"{'step':>4} {'area':>4} {'corner':>6} pattern")
    for t, (i, k, z) in enumerate(zip(plan.order, plan.corners, plan.patterns)):
        print(f"{t:>4} {i:>4} {k:>6} {PATTERN_NAMES[z]}")
    check = plan_cost(mission, plan, args.cost_model)
    print(
        f"cost ({args.cost_model}) = {plan.cost:.4f}  transit = {plan.transit:.4f}  coverage = {plan.coverage:.4f}"
    )
    print(f"recomputed from geometry: {check:.4f}")
    if args.png is not None:
        from rf_sb3.viz import save_plan_figure

        save_plan_figure(args.png, mission, plan, title=f"{label}: cost {plan.cost:.4f}")
        print(f"picture: {args.png}")
    return 0
