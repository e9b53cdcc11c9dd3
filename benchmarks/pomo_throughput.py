"""REINFORCE with POMO's shared baseline: one encoding per distinct mission frame, against one per row.

A POMO update plays every drawn mission from ``n_rollouts`` first areas (and, with ``augment``,
in each of its symmetric frames): rows that are the same mission in the same frame share one
encoder pass (``REINFORCE.play`` encodes each distinct mission once and repeats the encoding,
as POMO's reference code does). ``every row`` is the same update with each row a copy of its
mission, so nothing is shared (the work before encodings were shared). Both run in this process
on the same model size and batch, alternating round by round so they see the same load; each
figure is the best round.

    python benchmarks/pomo_throughput.py --updates 3 --rounds 3

Writes ``results/pomo_throughput.md`` and ``### POMO training throughput (n = 20, paper
configuration)`` in the ``## REINFORCE`` section of ``docs/benchmarks.md`` (``--no-write``: print only).
"""

from __future__ import annotations

import argparse
import copy
import os
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from rf_sb3 import REINFORCE

ROOT = Path(__file__).resolve().parents[1]
TITLE = "POMO training throughput (n = 20, paper configuration)"
#: label → (n_rollouts, augment): the zoo configs reinforce_pomo.yml and reinforce_pomo_aug8.yml
CONFIGS: dict[str, tuple[int, int]] = {
    "pomo (16 missions x 8 starts)": (8, 1),
    "pomo_aug8 (2 missions x 8 starts x 8 symmetries)": (8, 8),
}


def make_model(n: int, rows: int, n_rollouts: int, augment: int, share: bool) -> REINFORCE:
    """REINFORCE with the shared baseline on ``rows`` env rows of ``n``-area paper missions, paper
    policy (L = 3, d = 128, 8 heads), seed 0; ``share=False`` plays each row as its own copy."""
    import torch as th

    from envs.vec_env import CoverageRoutingVecEnv
    from rf_sb3 import REINFORCE

    th.set_num_threads(1)
    model = REINFORCE(
        "RouteFormerPolicy",
        CoverageRoutingVecEnv(rows, n_areas=n, seed=0),
        learning_rate=3e-4,
        baseline="shared",
        baseline_kwargs={"n_rollouts": n_rollouts, "augment": augment},
        seed=0,
    )
    if not share:
        expand = model.baseline.expand
        model.baseline.expand = lambda missions: [copy.copy(m) for m in expand(missions)]
    return model


def timed(model: REINFORCE, rows: int, n: int, updates: int) -> tuple[float, float]:
    """Episodes (rows) per second of wall-clock and of this process's CPU time over ``updates``."""
    t0, c0 = time.perf_counter(), time.process_time()
    model.learn(updates * rows * n, reset_num_timesteps=False, log_interval=0)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return updates * rows / wall, updates * rows / cpu


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--n", type=int, default=20)
    parser.add_argument("--rows", type=int, default=128, help="env rows (episodes) per update")
    parser.add_argument("--updates", type=int, default=3, help="timed updates per round")
    parser.add_argument("--rounds", type=int, default=3, help="alternating rounds")
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "pomo_throughput.md")
    parser.add_argument("--no-write", action="store_true", help="do not edit docs/benchmarks.md")
    args = parser.parse_args()

    loads = [os.getloadavg()[0]]
    results: dict[tuple[str, str], list[tuple[float, float]]] = {}
    models = {}
    for label, (starts, augment) in CONFIGS.items():
        for mode, share in (("every row", False), ("shared", True)):
            models[label, mode] = model = make_model(args.n, args.rows, starts, augment, share)
            model.learn(args.rows * args.n, log_interval=0)  # warm-up update
    for r in range(args.rounds):
        for key, model in models.items():
            results.setdefault(key, []).append(timed(model, args.rows, args.n, args.updates))
            loads.append(os.getloadavg()[0])
            print(f"round {r}: {key[0]}, {key[1]}: {results[key][-1][0]:.1f} episodes/s", flush=True)

    stamp = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    fmt = ", ".join
    lines = [
        f"`python benchmarks/pomo_throughput.py --updates {args.updates} --rounds {args.rounds}` ({stamp}): "
        f"REINFORCE with POMO's shared baseline, paper configuration (L = 3, d = 128, 8 attention heads), "
        f"{args.rows} episodes of {args.n}-area paper-regime missions per update, 1 torch thread, in one "
        "process. `shared`: each distinct mission frame is encoded once and its encoding repeated for its "
        "starts (this checkout); `every row`: the same update with every row a copy of its mission, so "
        "every row is encoded (the work before). The modes alternate round by round, "
        f"{args.updates} timed updates per round after a warm-up update, best round kept. Episodes per "
        "second of wall-clock time and per second of the process's own CPU time. 1-minute load average "
        f"during the run: {fmt(f'{x:.2f}' for x in loads)} (2 cores shared with other engineers' jobs "
        "and training runs: absolute figures are inflated and noisy, the ratio is measured under the same "
        "load).",
        "",
        "| config | encodings | episodes/s (wall), each round | best | ratio | per CPU-second, each round "
        "| best | ratio |",
        "|---|---|---|---:|---:|---|---:|---:|",
    ]
    for label, (starts, _augment) in CONFIGS.items():
        base_wall = max(w for w, _ in results[label, "every row"])
        base_cpu = max(c for _, c in results[label, "every row"])
        for mode in ("every row", "shared"):
            runs = results[label, mode]
            wall, cpu = max(w for w, _ in runs), max(c for _, c in runs)
            count = args.rows if mode == "every row" else args.rows // starts
            lines.append(
                f"| {label} | {mode}: {count} per update | {fmt(f'{w:.1f}' for w, _ in runs)} | {wall:.1f} | "
                f"{wall / base_wall:.2f}× | {fmt(f'{c:.1f}' for _, c in runs)} | {cpu:.1f} | {cpu / base_cpu:.2f}× |"
            )
    text = "\n".join(lines) + "\n"
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from policy_common import write_report

    write_report(text, args.out, TITLE, "## REINFORCE", docs=not args.no_write)


if __name__ == "__main__":
    main()
