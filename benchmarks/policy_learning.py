"""MaskablePPO + RouteFormerPolicy on a fixed budget of env steps, greedy cost vs ``nearest`` and random.

Trains on generated paper-regime missions of ``n`` areas with the batched VecEnv, evaluates the
greedy policy on the first ``--eval-count`` missions of the fixed set ``paper_n<n>`` every
``--eval-every`` steps (checkpoint + CSV row each time, so a run can be stopped and resumed), and
at the end writes ``### Learning`` of the ``## Policy`` section of ``docs/benchmarks.md``.

    nohup python benchmarks/policy_learning.py --steps 200000 > logs/policy_learning.log 2>&1 &
    python benchmarks/policy_learning.py --steps 200000 --resume   # continue from the last checkpoint
"""

from __future__ import annotations

import argparse
import csv
import json
import time
from pathlib import Path

import numpy as np
import torch as th
from policy_common import greedy_costs, machine, random_valid_costs, write_subsection
from sb3_contrib import MaskablePPO
from stable_baselines3.common.callbacks import BaseCallback

from envs import CoverageRoutingVecEnv
from rf_sb3.benchmarking import eval_set
from rf_sb3.policy import RouteFormerPolicy
from rf_sb3.solvers import solve

PPO_DEFAULTS = {
    "n_envs": 32,
    "n_steps": 32,
    "batch_size": 256,
    "n_epochs": 4,
    "learning_rate": 3e-4,
    "gamma": 1.0,
    "gae_lambda": 1.0,
    "ent_coef": 0.0,
}


class GreedyEval(BaseCallback):
    """Every ``every`` env steps: greedy cost on the evaluation missions, a CSV row, a checkpoint."""

    def __init__(
        self, missions: list, every: int, out: Path, start_wall: float, max_minutes: float | None = None
    ):
        super().__init__()
        self.missions, self.every, self.out = missions, every, out
        self.next = every
        self.wall0 = start_wall
        self.max_s = None if max_minutes is None else 60.0 * max_minutes

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.next:
            self.next += self.every
            record(self.model, self.missions, self.out, time.time() - self.wall0)
            self.model.policy.set_training_mode(False)
        return self.max_s is None or time.time() - self.wall0 < self.max_s


def record(model: MaskablePPO, missions: list, out: Path, wall: float) -> float:
    """Evaluate, append to ``curve.csv`` and save ``ckpt.zip``; returns the greedy mean cost."""
    cost = float(greedy_costs(model.policy, missions).mean())
    new = not (out / "curve.csv").exists()
    with open(out / "curve.csv", "a", newline="") as f:
        w = csv.writer(f)
        if new:
            w.writerow(["steps", "wall_s", "greedy_cost"])
        w.writerow([model.num_timesteps, round(wall, 1), round(cost, 5)])
    model.save(out / "ckpt.zip")
    (out / "state.json").write_text(json.dumps({"steps": model.num_timesteps, "wall_s": wall}))
    print(f"steps {model.num_timesteps:>8d}  wall {wall:7.0f}s  greedy {cost:.4f}", flush=True)
    return cost


def train(
    out: Path,
    n: int,
    steps: int,
    policy_kwargs: dict,
    eval_missions: list,
    eval_every: int,
    seed: int = 0,
    resume: bool = False,
    ppo: dict | None = None,
    max_minutes: float | None = None,
) -> MaskablePPO:
    """Train (or resume) one MaskablePPO run into ``out``; returns the model."""
    ppo = {**PPO_DEFAULTS, **(ppo or {})}
    out.mkdir(parents=True, exist_ok=True)
    venv = CoverageRoutingVecEnv(ppo["n_envs"], n_areas=n, seed=seed)
    wall0 = time.time()
    if resume and (out / "ckpt.zip").exists():
        model = MaskablePPO.load(out / "ckpt.zip", env=venv)
        wall0 -= json.loads((out / "state.json").read_text())["wall_s"]
        print(f"resumed at {model.num_timesteps} steps", flush=True)
    else:
        if (out / "curve.csv").exists():
            (out / "curve.csv").unlink()
        model = MaskablePPO(
            RouteFormerPolicy,
            venv,
            policy_kwargs=policy_kwargs,
            seed=seed,
            verbose=0,
            **{k: v for k, v in ppo.items() if k != "n_envs"},
        )
        record(model, eval_missions, out, 0.0)
    left = steps - model.num_timesteps
    out_of_time = max_minutes is not None and time.time() - wall0 >= 60.0 * max_minutes
    if left > 0 and not out_of_time:
        cb = GreedyEval(eval_missions, eval_every, out, wall0, max_minutes)
        cb.next = (model.num_timesteps // eval_every + 1) * eval_every
        model.learn(left, callback=cb, reset_num_timesteps=False)
        if model.num_timesteps % eval_every:
            record(model, eval_missions, out, time.time() - wall0)
    return model


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=10)
    ap.add_argument("--steps", type=int, default=200_000)
    ap.add_argument("--norm", default=None, help="policy norm (default: the policy's default)")
    ap.add_argument("--eval-every", type=int, default=20_000)
    ap.add_argument("--eval-count", type=int, default=256, help="missions of the learning-curve evaluation")
    ap.add_argument("--max-minutes", type=float, default=None, help="stop training after this wall time")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path("runs/policy_learning"))
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    th.set_num_threads(args.threads)

    data = eval_set(f"paper_n{args.n}").missions()
    kwargs = {} if args.norm is None else {"norm": args.norm}
    model = train(
        args.out,
        args.n,
        args.steps,
        kwargs,
        data[: args.eval_count],
        args.eval_every,
        args.seed,
        args.resume,
        max_minutes=args.max_minutes,
    )
    wall = json.loads((args.out / "state.json").read_text())["wall_s"]

    results = {"RouteFormer (MaskablePPO, greedy)": greedy_costs(model.policy, data)}
    t_policy = time_it(lambda: greedy_costs(model.policy, data)) / len(data)
    times = {"RouteFormer (MaskablePPO, greedy)": t_policy}
    for method in ("nearest", "two_stage"):
        t = time.perf_counter()
        results[method] = np.array([solve(m, method).cost for m in data])
        times[method] = (time.perf_counter() - t) / len(data)
    results["random valid plan"] = random_valid_costs(data, seed=args.seed)
    times["random valid plan"] = float("nan")
    write_table(args, model, results, times, wall, data)


def time_it(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def write_table(args, model, results: dict, times: dict, wall: float, data: list) -> None:
    best = np.minimum.reduce([v for k, v in results.items() if k != "random valid plan"])
    curve = list(csv.DictReader(open(args.out / "curve.csv")))
    policy = model.policy
    lines = [
        f"MaskablePPO (sb3-contrib, unchanged) with `RouteFormerPolicy` (norm `{policy.norm}`, paper configuration, "
        f"{sum(p.numel() for p in policy.parameters()):,} parameters with the critic), trained on generated "
        f"paper-regime missions, n = {args.n}, for **{model.num_timesteps:,} env steps** (budget: "
        f"{args.steps:,} steps or {args.max_minutes} min, whichever came first) "
        f"({model.num_timesteps // args.n:,} missions) in {wall / 60:.0f} min on {args.threads} torch thread(s) "
        f"of the shared 2-core CPU ({machine()}); PPO settings {PPO_DEFAULTS}. Evaluated on the fixed set "
        f"`paper_n{args.n}` ({len(data)} missions), greedy decoding. Gap = cost / best of the listed methods "
        "per mission - 1 (two_stage is within 0.07 % of the proven optimum on this set, see Solvers). Time: "
        "the policy decodes batches of 256 missions, the solvers run one mission at a time.",
        "",
        "| method | mean cost | std | mean gap | time / mission |",
        "|---|---:|---:|---:|---:|",
    ]
    for name, c in results.items():
        gap = float((c / best - 1).mean()) * 100
        t = times[name]
        ts = "-" if not np.isfinite(t) else f"{t * 1e3:.2f} ms"
        lines.append(f"| {name} | {c.mean():.4f} | {c.std():.4f} | {gap:.2f} % | {ts} |")
    lines += [
        "",
        f"Learning curve (greedy mean cost on the first {args.eval_count} missions of `paper_n{args.n}`):",
        "",
        "| env steps | wall min | greedy cost |",
        "|---:|---:|---:|",
    ]
    lines += [
        f"| {int(r['steps']):,} | {float(r['wall_s']) / 60:.1f} | {float(r['greedy_cost']):.4f} |"
        for r in curve
    ]
    text = "\n".join(lines)
    print(text)
    if not args.no_write:
        write_subsection(f"Learning (MaskablePPO, n = {args.n})", text)


if __name__ == "__main__":
    main()
