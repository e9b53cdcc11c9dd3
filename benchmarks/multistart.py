"""Multi-start decoding of the shipped models: gap and time against the number of starts (run by hand).

    python benchmarks/multistart.py --missions 512 --out results/multistart    # multistart.md + .csv
    python benchmarks/multistart.py --models paper --missions 256 --starts 1,4 --out /tmp/ms

For each model (its own regime, n = 20) the first ``--missions`` missions of its fixed evaluation
set (``rf_sb3.benchmarking.EVAL_SETS``: ``paper_n20``, ``dense_n20``; never used in training or
checkpoint selection) are planned by ``Planner.plan(decode, starts=k, refine="mode_dp")`` for
``decode`` greedy and symmetry and every ``k`` of ``--starts``. Gap = cost / ``local_search``'s cost
- 1 per mission, averaged (``local_search`` with its defaults, one mission at a time, same run).
Time: process CPU time and wall time per mission, in batches of ``--batch-size`` missions (every
batch of the set, after one warm-up batch) and one mission per call (the first ``--alone``
missions). 1 torch thread. The table, with the load average, goes to ``--out``/``multistart.md``,
one CSV row per model, decode and number of starts to ``multistart.csv``.
"""

from __future__ import annotations

import argparse
import datetime
import os
import sys
import time
from pathlib import Path

import numpy as np


def _timed(planner, missions, decode: str, starts: int) -> tuple[list, float, float]:
    """The plans of ``missions`` (one call) and its process CPU and wall seconds."""
    c0, w0 = time.process_time(), time.perf_counter()
    out = planner.plan(missions, decode=decode, starts=starts, refine="mode_dp")
    return out, time.process_time() - c0, time.perf_counter() - w0


def main(argv: list[str] | None = None) -> int:
    import torch as th

    from rf_sb3 import Planner
    from rf_sb3.benchmarking import eval_set
    from rf_sb3.models.registry import info as model_info
    from rf_sb3.models.registry import resolve
    from rf_sb3.solvers import solve

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--models", default="paper,dense")
    p.add_argument("--missions", type=int, default=256)
    p.add_argument("--starts", default="1,2,4,8")
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--alone", type=int, default=16, help="missions planned one per call for the alone column")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    args = p.parse_args(argv)
    th.set_num_threads(1)
    starts = [int(k) for k in args.starts.split(",")]
    load = [os.getloadavg()[0]]
    rows: list[dict] = []
    lines = [
        "| model | set | decode | starts | rollouts | gap mean | gap max | CPU ms / mission, batched | "
        "wall ms, batched | CPU ms, alone | wall ms, alone |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name in args.models.split(","):
        meta = model_info(resolve(name))
        s = eval_set(f"{meta.regime}_n{meta.n}")
        missions = s.missions(args.missions)
        ref = np.array([solve(m, "local_search").cost for m in missions])
        planner = Planner.load(name)
        b = args.batch_size
        for decode in ("greedy", "symmetry"):
            for k in starts:
                _timed(planner, missions[:b], decode, k)  # warm-up: TorchScript, caches
                plans, cpu, wall = [], 0.0, 0.0
                for i in range(0, len(missions), b):
                    out, c, w = _timed(planner, missions[i : i + b], decode, k)
                    plans += out
                    cpu, wall = cpu + c, wall + w
                alone = [_timed(planner, m, decode, k) for m in missions[: args.alone]]
                gap = np.array([q.cost for q in plans]) / ref - 1
                rollouts = (8 if decode == "symmetry" else 1) * k
                lines.append(
                    f"| `{name}` | {s.name}[:{len(missions)}] | {decode} | {k} | {rollouts} "
                    f"| {gap.mean() * 100:.2f} % | {gap.max() * 100:.2f} % "
                    f"| {cpu / len(missions) * 1e3:.1f} | {wall / len(missions) * 1e3:.1f} "
                    f"| {np.mean([a[1] for a in alone]) * 1e3:.1f} | {np.mean([a[2] for a in alone]) * 1e3:.1f} |"
                )
                rows.append(
                    {
                        "model": name,
                        "set": f"{s.name}[:{len(missions)}]",
                        "decode": decode,
                        "starts": k,
                        "rollouts": rollouts,
                        "gap_mean_pct": gap.mean() * 100,
                        "gap_max_pct": gap.max() * 100,
                        "cpu_ms_batched": cpu / len(missions) * 1e3,
                        "wall_ms_batched": wall / len(missions) * 1e3,
                        "cpu_ms_alone": np.mean([a[1] for a in alone]) * 1e3,
                        "wall_ms_alone": np.mean([a[2] for a in alone]) * 1e3,
                    }
                )
                load.append(os.getloadavg()[0])
                print(lines[-1], flush=True)
    now = datetime.datetime.now(datetime.timezone.utc)
    head = (
        f"`python benchmarks/multistart.py {' '.join(argv if argv is not None else sys.argv[1:])}` "
        f'({now:%Y-%m-%d}): `Planner.plan(missions, decode, starts=k, refine="mode_dp")` of '
        f"the shipped models on the first {args.missions} missions of their fixed evaluation set, gap "
        f"to `local_search`; batches of {args.batch_size} missions, alone = the first {args.alone} "
        "missions one per call; 1 torch thread. 1-minute load average during the run: "
        f"{min(load):.2f}-{max(load):.2f}."
    )
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_common import write_csv, write_report

    write_report(head + "\n\n" + "\n".join(lines), args.out / "multistart.md")
    write_csv(rows, args.out / "multistart.csv")
    return 0


if __name__ == "__main__":
    sys.exit(main())
