"""``rf-sb3 demo``: draw one seeded mission, plan it with a solver, print the plan."""

from __future__ import annotations

import argparse

from envs import PATTERN_NAMES, REGIMES, make_missions, plan_cost


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--regime", choices=REGIMES, default="paper")
    parser.add_argument("--n", type=int, default=20, help="areas in the mission")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--method", default="local_search", help="solver (rf_sb3.solvers)")
    parser.add_argument("--cost-model", default="transit", choices=["transit", "mission"])


def run(args: argparse.Namespace) -> int:
    from rf_sb3.solvers import solve

    mission = make_missions(args.regime, args.n, 1, seed=args.seed)[0]
    plan = solve(mission, args.method, cost_model=args.cost_model, seed=args.seed)
    print(f"mission: regime={args.regime} n={mission.n_areas} seed={args.seed}; planner: {args.method}")
    print(f"{'step':>4} {'area':>4} {'corner':>6} pattern")
    for t, (i, k, z) in enumerate(zip(plan.order, plan.corners, plan.patterns)):
        print(f"{t:>4} {i:>4} {k:>6} {PATTERN_NAMES[z]}")
    check = plan_cost(mission, plan, args.cost_model)
    print(
        f"cost ({args.cost_model}) = {plan.cost:.4f}  transit = {plan.transit:.4f}  coverage = {plan.coverage:.4f}"
    )
    print(f"recomputed from geometry: {check:.4f}")
    return 0
