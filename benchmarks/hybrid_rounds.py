"""Rounds and symmetries of the recommended large-mission decode, chosen on validation missions (run by hand).

    python benchmarks/hybrid_rounds.py --out results/hybrid_rounds

The hybrid (``Planner.plan(decode="two_stage", refine="redecode")``: the ``two_stage`` tour, then
windows of 18 areas re-decoded by the shipped model) is timed against ``local_search`` on the
validation missions of ``benchmarks/size_study.py`` (``make_missions("paper", n, count, seed=77000
+ n)``, never reported) at n = 50, 100 and 200, for every pair of ``--transforms`` (the
symmetries each window is decoded in) and ``--rounds-factors`` (rounds = factor x
``rf_sb3.redecode.fast_rounds(n)``, at least 1). Each mission is planned one at a time by
``local_search`` and then by every setting in turn (one thread), so the machine's load falls on
all alike; the hybrid's time includes its cost tensor and ``two_stage`` tour, as in the planner.

Gap = cost / best known - 1, best known = the cheapest of a long ``local_search`` run
(``restarts=4000``, as the reported sets' reference; cached in ``<out>/reference_n<n>.npz``) and
every plan of the run. Writes ``<out>/hybrid_rounds.csv`` (n, transforms, rounds, gap, time per
mission, ``local_search``'s, their ratio, load) and, unless ``--no-docs``,
``docs/hybrid_rounds.csv``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from size_study import VALIDATION_SEED  # noqa: E402

import envs  # noqa: E402
from rf_sb3.benchmarking.tables import write_rows_csv  # noqa: E402

SIZES = (50, 100, 200)
COUNTS = {50: 32, 100: 16, 200: 8}
REFERENCE_RESTARTS = 4000


def missions_of(n: int) -> list[envs.Mission]:
    return envs.make_missions("paper", n, COUNTS[n], seed=VALIDATION_SEED + n)


def reference(n: int, out: Path) -> np.ndarray:
    """The long ``local_search`` run's cost per validation mission (cached)."""
    from rf_sb3.solvers import solve

    path = out / f"reference_n{n}.npz"
    if path.exists():
        return np.load(path)["cost"]
    cost = np.array([solve(m, "local_search", restarts=REFERENCE_RESTARTS).cost for m in missions_of(n)])
    out.mkdir(parents=True, exist_ok=True)
    np.savez(path, cost=cost)
    return cost


def hybrid(backend, mission: envs.Mission, transforms: int, rounds: int) -> float:
    """The planner's hybrid with ``transforms`` symmetries per window: its cost."""
    from envs.mode_dp import mode_dp
    from rf_sb3.planner import REDECODE_WINDOW
    from rf_sb3.redecode import SegmentRedecoder
    from rf_sb3.solvers import make_problem
    from rf_sb3.solvers.two_stage import two_stage_order

    problem = make_problem(mission, "transit")
    order = two_stage_order(mission.centers, problem.D, seed=0)[0]
    redecoder = SegmentRedecoder(backend, window=REDECODE_WINDOW, transforms=transforms)
    start_cost = float(mode_dp(problem.D, order)[0])  # the planner prices its start plan first, as here
    result = redecoder.improve([mission], [order], rounds=rounds, cost_tensors=[problem.D])[0]
    return min(result.cost, start_cost)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--transforms", default="2,4,8")
    parser.add_argument("--rounds-factors", default="0.5,1,1.5,2,3")
    parser.add_argument("--sizes", default=",".join(map(str, SIZES)))
    parser.add_argument("--out", default="results/hybrid_rounds")
    parser.add_argument("--reference-only", action="store_true", help="only compute the cached references")
    parser.add_argument("--no-docs", action="store_true")
    args = parser.parse_args()
    import torch

    from rf_sb3 import Planner
    from rf_sb3.redecode import fast_rounds
    from rf_sb3.solvers import solve

    torch.set_num_threads(1)
    out = Path(args.out)
    sizes = [int(s) for s in args.sizes.split(",")]
    refs = {n: reference(n, out) for n in sizes}
    if args.reference_only:
        return
    backend = Planner.load().backend
    settings = [
        (int(t), max(1, round(float(f) * fast_rounds(n))), n)
        for n in sizes
        for t in args.transforms.split(",")
        for f in args.rounds_factors.split(",")
    ]
    rows = []
    for n in sizes:
        mine = sorted({(t, r) for t, r, size in settings if size == n})
        missions = missions_of(n)
        hybrid(backend, missions[0], 8, 1)  # warm-up
        ls_t, ls_c = [], []
        times = {s: [] for s in mine}
        costs = {s: [] for s in mine}
        loads = []
        for m in missions:
            loads.append(os.getloadavg()[0])
            t0 = time.perf_counter()
            ls_c.append(solve(m, "local_search").cost)
            ls_t.append(time.perf_counter() - t0)
            for s in mine:
                t0 = time.perf_counter()
                costs[s].append(hybrid(backend, m, *s))
                times[s].append(time.perf_counter() - t0)
        best = np.minimum(refs[n], np.min([ls_c, *costs.values()], axis=0))
        ls_ms = 1000 * float(np.mean(ls_t))
        rows.append(
            {"n": n, "method": "local_search", "transforms": "", "rounds": "",
             "gap_pct": 100 * float((np.array(ls_c) / best - 1).mean()), "ms_per_mission": ls_ms,
             "local_search_ms": ls_ms, "ratio": 1.0, "load1": float(np.mean(loads))}
        )  # fmt: skip
        for (t, r), c in costs.items():
            ms = 1000 * float(np.mean(times[(t, r)]))
            rows.append(
                {"n": n, "method": "hybrid", "transforms": t, "rounds": r,
                 "gap_pct": 100 * float((np.array(c) / best - 1).mean()), "ms_per_mission": ms,
                 "local_search_ms": ls_ms, "ratio": ms / ls_ms, "load1": float(np.mean(loads))}
            )  # fmt: skip
        for row in rows[-len(mine) - 1 :]:
            print(
                f"n={row['n']} {row['method']} T={row['transforms']} R={row['rounds']}: {row['gap_pct']:.2f} % "
                f"{row['ms_per_mission']:.0f} ms ({row['ratio']:.2f}x)",
                flush=True,
            )
    path = write_rows_csv(rows, out / "hybrid_rounds.csv")
    if not args.no_docs:
        (ROOT / "docs" / "hybrid_rounds.csv").write_text(path.read_text())


if __name__ == "__main__":
    main()
