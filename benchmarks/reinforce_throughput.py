"""Training throughput: REINFORCE (rollout baseline included) vs MaskablePPO with the same policy.

Both train ``RouteFormerPolicy`` (paper configuration unless told otherwise) on the batched
``CoverageRoutingVecEnv`` at ``n`` areas in the same process, one after the other; the figure is
missions per second of training (a mission = one whole episode of ``n`` area decisions), and the
ratio between the two. MaskablePPO runs with its default update (10 epochs over each rollout,
minibatches of 64) and with a single epoch, as the cheapest PPO update.

    python benchmarks/reinforce_throughput.py --n 20 --batch 128 --updates 4 --out results/reinforce_throughput.md
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch as th
from sb3_contrib import MaskablePPO

from envs.vec_env import CoverageRoutingVecEnv
from rf_sb3 import REINFORCE, RouteFormerPolicy


def reinforce_rate(n: int, batch: int, updates: int, policy_kwargs: dict) -> float:
    env = CoverageRoutingVecEnv(batch, n_areas=n, seed=0)
    algo = REINFORCE(
        "RouteFormerPolicy",
        env,
        baseline="rollout",
        baseline_kwargs={"n_eval": batch, "warmup_epochs": 0},
        epoch_size=batch * 10_000,
        policy_kwargs=policy_kwargs,
        seed=0,
    )
    algo.learn(n * batch)  # warm-up update (allocations, first-call overheads)
    t0 = time.perf_counter()
    algo.learn(n * batch * updates, reset_num_timesteps=False)
    return batch * updates / (time.perf_counter() - t0)


def ppo_rate(n: int, batch: int, rollouts: int, policy_kwargs: dict, n_epochs: int) -> float:
    env = CoverageRoutingVecEnv(batch, n_areas=n, seed=0)
    model = MaskablePPO(
        RouteFormerPolicy,
        env,
        n_steps=n,
        batch_size=64,
        n_epochs=n_epochs,
        policy_kwargs=policy_kwargs,
        seed=0,
    )
    model.learn(n * batch)
    t0 = time.perf_counter()
    model.learn(n * batch * rollouts, reset_num_timesteps=False)
    return batch * rollouts / (time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--n", type=int, default=20)
    parser.add_argument("--batch", type=int, default=128)
    parser.add_argument("--updates", type=int, default=4, help="timed REINFORCE updates")
    parser.add_argument("--ppo-rollouts", type=int, default=1, help="timed MaskablePPO rollouts+updates")
    parser.add_argument("--embed-dim", type=int, default=128)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("results/reinforce_throughput.md"))
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    kw = dict(embed_dim=args.embed_dim)
    rows = [("REINFORCE (rollout baseline)", reinforce_rate(args.n, args.batch, args.updates, kw))]
    rows.append(("MaskablePPO, n_epochs=1", ppo_rate(args.n, args.batch, args.ppo_rollouts, kw, 1)))
    rows.append(
        ("MaskablePPO, n_epochs=10 (default)", ppo_rate(args.n, args.batch, args.ppo_rollouts, kw, 10))
    )
    base = rows[0][1]
    lines = [
        f"Training throughput, n = {args.n}, {args.batch} missions per batch, embed_dim {args.embed_dim}, "
        f"{args.threads} torch threads ({time.strftime('%Y-%m-%d %H:%M')})",
        "",
        "| algorithm | missions/s | REINFORCE ÷ this |",
        "|---|---:|---:|",
    ]
    lines += [f"| {name} | {rate:.1f} | {base / rate:.1f}× |" for name, rate in rows]
    text = "\n".join(lines) + "\n"
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    print(text)


if __name__ == "__main__":
    main()
