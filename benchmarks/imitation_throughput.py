"""Imitation throughput: missions/s of label generation and of training updates, against REINFORCE.

At ``n`` areas (paper regime), ``batch`` missions per update, 1 torch thread, paper
configuration of the policy (L = 3, d = 128, 8 heads):

* label generation: ``two_stage`` and ``local_search`` solving fresh missions inline, one process
  (:class:`~rf_sb3.algos.labels.SolverLabels`);
* training: :class:`~rf_sb3.algos.imitation.Imitation` updates with labels from a label file
  (teacher forcing alone), with labels solved inline (``n_workers=0``: solving and training take
  turns) and with one background label process (``n_workers=1``: solving overlaps training);
  the baseline is a REINFORCE update (rollout baseline) measured in the same run, round by round
  alternating with the imitation runs, so the ratios see the same machine load.

    python benchmarks/imitation_throughput.py --n 20 --batch 128 --updates 3 --rounds 2

Writes ``imitation_throughput.md`` under ``--out`` (default ``results/imitation_throughput``).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import torch as th

ROOT = Path(__file__).resolve().parents[1]


def label_rate(solver: str, n: int, count: int) -> float:
    """Missions/s of ``solver`` labelling ``count`` fresh paper-regime missions inline (after one
    warm-up batch, so compilation and LKH start-up are not counted)."""
    from rf_sb3.algos.labels import SolverLabels

    source = SolverLabels(solver, n_areas=n, batch_size=count, seed=0)
    source.batch_at(10_000)  # warm-up
    t0 = time.perf_counter()
    source.next_batch()
    return count / (time.perf_counter() - t0)


def imitation_rate(n: int, batch: int, updates: int, n_workers: int, label_file: str | None) -> float:
    """Missions/s of ``updates`` imitation updates after one warm-up update; with workers, they are
    started and have a batch ready before the clock starts (as in the middle of one long
    ``learn``), and the clock stops after the last update (not counting the workers' shutdown)."""
    from stable_baselines3.common.callbacks import BaseCallback

    from envs.vec_env import CoverageRoutingVecEnv
    from rf_sb3 import Imitation

    class LastStep(BaseCallback):
        def _on_step(self) -> bool:
            self.t = time.perf_counter()  # the callback runs after each update's optimizer step
            return True

    env = CoverageRoutingVecEnv(batch, n_areas=n, seed=0)
    algo = Imitation(
        "RouteFormerPolicy",
        env,
        n_workers=n_workers,
        label_file=label_file,
        val_missions=0,
        eval_freq=0,
        seed=0,
    )
    algo.learn(n * batch)  # warm-up update
    if n_workers:
        algo.label_source.start()
        algo.label_source.next_batch()  # returns once the workers are up and a batch is solved
    clock = LastStep()
    t0 = time.perf_counter()
    algo.learn(n * batch * updates, callback=clock, reset_num_timesteps=False, log_interval=0)
    return batch * updates / (clock.t - t0)


def reinforce_rate(n: int, batch: int, updates: int) -> float:
    """Missions/s of ``updates`` REINFORCE updates (rollout baseline) after a warm-up update."""
    from envs.vec_env import CoverageRoutingVecEnv
    from rf_sb3 import REINFORCE

    env = CoverageRoutingVecEnv(batch, n_areas=n, seed=0)
    algo = REINFORCE(
        "RouteFormerPolicy",
        env,
        baseline="rollout",
        baseline_kwargs={"n_eval": batch, "warmup_epochs": 0},
        epoch_size=batch * 10_000,
        seed=0,
    )
    algo.learn(n * batch)
    t0 = time.perf_counter()
    algo.learn(n * batch * updates, reset_num_timesteps=False)
    return batch * updates / (time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--n", type=int, default=20)
    parser.add_argument("--batch", type=int, default=128)
    parser.add_argument("--updates", type=int, default=3, help="timed updates per run")
    parser.add_argument("--rounds", type=int, default=2, help="rounds of all training runs")
    parser.add_argument("--ls-missions", type=int, default=16, help="missions timed for local_search")
    parser.add_argument(
        "--out", type=Path, default=ROOT / "results" / "imitation_throughput", help="output folder"
    )
    args = parser.parse_args()
    th.set_num_threads(1)
    from rf_sb3.algos.labels import SolverLabels, generate_labels, save_labels

    loads = [os.getloadavg()[0]]
    labels = {
        "two_stage": label_rate("two_stage", args.n, args.batch),
        "local_search": label_rate("local_search", args.n, args.ls_missions),
    }
    loads.append(os.getloadavg()[0])
    print(f"labels/s: {labels} (load {loads[-1]:.2f})", flush=True)
    runs = [
        "REINFORCE (rollout baseline)",
        "imitation, label file",
        "imitation, inline labels",
        "imitation, 1 worker",
    ]
    rates: dict[str, list[float]] = {r: [] for r in runs}
    with tempfile.TemporaryDirectory(prefix="rf_bc_") as tmp:
        path = str(Path(tmp) / "labels.npz")
        save_labels(
            path,
            generate_labels(SolverLabels(n_areas=args.n, batch_size=args.batch, seed=1), 2 * args.batch),
            0.01,
            "transit",
        )
        for r in range(args.rounds):
            for name in runs:
                if name.startswith("REINFORCE"):
                    rate = reinforce_rate(args.n, args.batch, args.updates)
                elif name.endswith("file"):
                    rate = imitation_rate(args.n, args.batch, args.updates, 0, path)
                elif name.endswith("inline labels"):
                    rate = imitation_rate(args.n, args.batch, args.updates, 0, None)
                else:
                    rate = imitation_rate(args.n, args.batch, args.updates, 1, None)
                rates[name].append(rate)
                loads.append(os.getloadavg()[0])
                print(f"round {r}: {name} {rate:.1f} missions/s (load {loads[-1]:.2f})", flush=True)
    base = max(rates[runs[0]])
    fmt = ", ".join
    lines = [
        f"`python benchmarks/imitation_throughput.py --n {args.n} --batch {args.batch} --updates "
        f"{args.updates} --rounds {args.rounds}`: paper-regime missions of {args.n} areas, "
        f"{args.batch} missions per update, policy in the paper configuration (L = 3, d = 128, 8 heads), "
        "1 torch thread. A mission is one whole labelled (or sampled) episode. Each training figure is "
        f"the best of {args.rounds} rounds of {args.updates} timed updates after a warm-up update; the "
        "runs alternate round by round so they see the same load. 1-minute load average during the "
        f"run: {min(loads):.2f}-{max(loads):.2f} (on a shared machine absolute figures move between runs; "
        "the ratios are measured under the same load).",
        "",
        "| label generation (one process, inline) | missions/s |",
        "|---|---:|",
        f"| `two_stage` ({args.batch} missions) | {labels['two_stage']:,.1f} |",
        f"| `local_search` ({args.ls_missions} missions) | {labels['local_search']:,.1f} |",
        "",
        "| training update | missions/s, each round | best | ratio to REINFORCE |",
        "|---|---|---:|---:|",
    ]
    for name in runs:
        best = max(rates[name])
        lines.append(f"| {name} | {fmt(f'{x:.1f}' for x in rates[name])} | {best:.1f} | {best / base:.2f}× |")
    lines += [
        "",
        "An imitation update is one teacher-forced episode with its backward (no sampling, no "
        "baseline episode); REINFORCE also plays the rollout baseline's greedy episode. With inline "
        "labels the solver's time adds to every update; a background worker solves the next batches "
        "while the policy trains, which pays off only where a core is free for it (where none is, "
        "a worker takes its time from the training process, plus the cost of passing batches "
        "between processes). The timed "
        "`learn` call would start its worker anew; here it is started, with a batch ready, before "
        "the clock, as in the middle of one long `learn`.",
    ]
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_common import write_report

    write_report("\n".join(lines), args.out / "imitation_throughput.md")


if __name__ == "__main__":
    main()
