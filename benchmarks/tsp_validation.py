"""The paper's first check, "TSP validation": RouteFormer in TSP mode (areas as points, start and
pattern heads fixed) trained by REINFORCE with the rollout baseline on 20-point instances for a
fixed wall-clock budget; greedy optimality gap against LKH-3 (elkai, 10 runs: optimal or within a
hair of it at n = 20) on a fixed evaluation set, logged along the way and drawn as a PNG.

Points: the centers of ``paper``-regime missions (uniform in the unit square up to the
non-overlap rejection of the tiny areas).

    python benchmarks/tsp_validation.py --minutes 60 --out results/tsp_validation
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import elkai
import numpy as np
import torch as th

import envs
from envs.vec_env import CoverageRoutingVecEnv
from rf_sb3 import REINFORCE


def lkh_tour_length(points: np.ndarray, runs: int = 10) -> float:
    """Closed-tour length of LKH-3's tour over ``points`` ``(n, 2)`` (integer-scaled distances)."""
    d = np.linalg.norm(points[:, None] - points[None], axis=-1)
    tour = elkai.DistanceMatrix((d * 1e6).round().astype(int).tolist()).solve_tsp(runs=runs)
    tour = tour[:-1] if len(tour) == len(points) + 1 else tour
    p = points[tour]
    return float(np.linalg.norm(np.roll(p, -1, axis=0) - p, axis=1).sum())


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--n", type=int, default=20)
    parser.add_argument("--minutes", type=float, default=60.0, help="training wall-clock budget")
    parser.add_argument("--batch", type=int, default=128)
    parser.add_argument("--eval-count", type=int, default=256)
    parser.add_argument("--eval-every", type=int, default=50, help="updates between evaluations")
    parser.add_argument("--embed-dim", type=int, default=128)
    parser.add_argument("--lr", type=float, default=1e-4)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("results/tsp_validation"))
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    args.out.mkdir(parents=True, exist_ok=True)

    evalset = envs.make_missions("paper", args.n, args.eval_count, seed=2024)
    ref = np.array([lkh_tour_length(m.centers) for m in evalset])
    check = np.array(
        [
            envs.plan_cost(m, envs.make_plan(m, np.arange(args.n), [0] * args.n, [0] * args.n), "tsp")
            for m in evalset[:4]
        ]
    )
    assert np.all(check >= ref[:4] - 1e-9)

    env = CoverageRoutingVecEnv(args.batch, n_areas=args.n, seed=0, cost_model="tsp")
    algo = REINFORCE(
        "RouteFormerPolicy",
        env,
        learning_rate=args.lr,
        baseline="rollout",
        baseline_kwargs={"n_eval": 1024},
        epoch_size=args.batch * 100,
        policy_kwargs=dict(embed_dim=args.embed_dim),
        seed=0,
    )
    curve = []

    def evaluate(elapsed: float) -> None:
        costs = algo.greedy_costs(algo.policy, evalset)
        gap = float((costs / ref - 1).mean())
        curve.append(
            {
                "minutes": elapsed / 60,
                "missions": algo._missions_done,
                "gap": gap,
                "cost": float(costs.mean()),
            }
        )
        print(json.dumps(curve[-1]), flush=True)
        (args.out / "curve.json").write_text(json.dumps(curve, indent=1))

    t0 = time.perf_counter()
    evaluate(0.0)
    while time.perf_counter() - t0 < args.minutes * 60:
        algo.learn(args.n * args.batch * args.eval_every, reset_num_timesteps=False)
        evaluate(time.perf_counter() - t0)
        algo.save(args.out / "model.zip")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot([c["minutes"] for c in curve], [100 * c["gap"] for c in curve], marker="o")
    ax.set_xlabel("training wall-clock minutes (2-core CPU)")
    ax.set_ylabel("greedy gap to LKH-3 (%)")
    ax.set_title(f"TSP validation, n = {args.n}, {curve[-1]['missions']:,} missions")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(args.out / "tsp_validation.png", dpi=120)
    summary = (
        f"TSP validation n={args.n}: {args.minutes:.0f} min, {curve[-1]['missions']} missions, "
        f"final greedy gap {100 * curve[-1]['gap']:.2f} % (LKH-3 reference mean {ref.mean():.4f}, "
        f"greedy mean {curve[-1]['cost']:.4f})"
    )
    (args.out / "summary.txt").write_text(summary + "\n")
    print(summary)


if __name__ == "__main__":
    main()
