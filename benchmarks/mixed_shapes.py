"""Mixed shapes: the learned planner (a model trained on quadrilaterals) against the solvers on
missions whose areas have 3 to 8 corners (run by hand; not a test).

    python benchmarks/mixed_shapes.py                     # n = 20 and 50, writes docs/mixed_shapes.csv
    python benchmarks/mixed_shapes.py --sizes 20 --count 8 --out /tmp/mixed

Missions: the areas of ``envs.make_missions("paper", n, count, seed=6000 + n)`` (non-overlapping
squares) each replaced by a convex polygon of K corners inscribed in the square's incircle (so
they still do not overlap), K drawn from 3, 4, 5, 6, 8, turned at random; no training, validation
or selection draw uses these seeds. The shipped model reads an area of more than 4 corners
through 4 of them (``envs.corner_view``); the mode DP then chooses entries and patterns over
every corner.

Rows: ``two_stage``, ``local_search`` (full problem), the learned planner greedy and
``symmetry`` × 4 starts + ``mode_dp``, and a ``local_search`` reference with 1,000 rounds; gap =
cost / best known − 1 (best known: the cheapest plan of any row). Time per mission is wall time,
one mission at a time, torch on one thread; the CSV has the load average around each row.
"""

from __future__ import annotations

import argparse
import csv
import os
import time
from pathlib import Path

import numpy as np

import envs
from envs import Mission, plan_cost

ROOT = Path(__file__).resolve().parents[1]
CORNER_CHOICES = (3, 4, 5, 6, 8)
REFERENCE_ROUNDS = 1000


def mixed_shape_missions(n: int, count: int, seed: int) -> list[Mission]:
    """``count`` missions of ``n`` convex areas of 3 to 8 corners (see the module docstring)."""
    rng = np.random.default_rng(seed)
    out = []
    for square in envs.make_missions("paper", n, count, seed=seed):
        polygons = []
        for i in range(n):
            corners = square.polygon(i)
            center = corners.mean(axis=0)
            radius = 0.5 * float(np.min(corners.max(axis=0) - corners.min(axis=0)))
            k = int(rng.choice(CORNER_CHOICES))
            angles = rng.uniform(0, 2 * np.pi) + 2 * np.pi * np.arange(k) / k
            polygons.append(center + radius * np.stack([np.cos(angles), np.sin(angles)], axis=1))
        out.append(Mission.from_polygons(polygons, sweep_width=square.sweep_width))
    return out


def methods() -> list[tuple[str, object]]:
    """``(label, plan function)`` of every row."""
    import torch

    from rf_sb3.planner import Planner

    torch.set_num_threads(1)
    model = Planner.load()
    return [
        ("two_stage", Planner(method="two_stage").plan),
        ("local_search", Planner(method="local_search", seed=0).plan),
        ("learned greedy", lambda m: model.plan(m)),
        (
            "learned symmetry x 4 starts + mode_dp",
            lambda m: model.plan(m, decode="symmetry", starts=4, refine="mode_dp"),
        ),
        (
            f"local_search:restarts={REFERENCE_ROUNDS} (reference)",
            Planner(method="local_search", seed=0, solver_options={"restarts": REFERENCE_ROUNDS}).plan,
        ),
    ]


def run(sizes: list[int], count: int) -> list[dict]:
    rows = []
    for n in sizes:
        missions = mixed_shape_missions(n, count, seed=6000 + n)
        costs: dict[str, np.ndarray] = {}
        times: dict[str, float] = {}
        loads: dict[str, float] = {}
        for label, plan in methods():
            plan(missions[0])  # warm-up (model load, numba compile)
            load = os.getloadavg()[0]
            c, t = [], []
            for m in missions:
                t0 = time.perf_counter()
                p = plan(m)
                t.append(time.perf_counter() - t0)
                c.append(plan_cost(m, p))  # priced again from the geometry
            costs[label], times[label] = np.array(c), float(np.mean(t))
            loads[label] = (load + os.getloadavg()[0]) / 2
            print(f"[n={n}] {label}: mean {np.mean(c):.4f}, {1000 * times[label]:.1f} ms", flush=True)
        best = np.min(np.stack(list(costs.values())), axis=0)
        for label, c in costs.items():
            gap = c / best - 1
            rows.append(
                {
                    "n": n,
                    "missions": count,
                    "method": label,
                    "mean_cost": float(c.mean()),
                    "gap_mean_pct": 100 * float(gap.mean()),
                    "gap_max_pct": 100 * float(gap.max()),
                    "time_ms_mean": 1000 * times[label],
                    "load1": loads[label],
                }
            )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--sizes", default="20,50", help="comma-separated n")
    parser.add_argument("--count", type=int, default=16, help="missions per size")
    parser.add_argument("--out", default=str(ROOT / "docs" / "mixed_shapes.csv"), help="CSV to write")
    args = parser.parse_args()
    rows = run([int(s) for s in args.sizes.split(",")], args.count)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".tmp")
    with tmp.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    tmp.replace(out)  # no partial file
    for r in rows:
        print(
            f"| {r['n']} | {r['method']} | {r['gap_mean_pct']:.2f} % | {r['gap_max_pct']:.2f} % | "
            f"{r['time_ms_mean']:.1f} ms |"
        )


if __name__ == "__main__":
    main()
