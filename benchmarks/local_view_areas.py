"""The view size of ``decode="local_view"``, chosen on validation missions (run by hand).

    python benchmarks/local_view_areas.py --out results/size_study

Decodes the validation missions of ``benchmarks/size_study.py`` (``make_missions("paper", n,
count, seed=77000 + n)``, never reported) with :class:`rf_sb3.local_view.LocalViewDecoder` for
every ``--areas`` ``k`` (unvisited areas per view; the sub-missions have ``k + 2``) with the
shipped model, and writes the gap (best known as in ``size_study.py``, cached in ``--out``) and
the time per mission (all missions of a size decoded together, one thread) to
``<out>/local_view_areas.csv`` and, unless ``--no-docs``, ``docs/local_view_areas.csv``.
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

from size_study import COUNTS, SIZES, reference, validation_missions  # noqa: E402

from rf_sb3.benchmarking.tables import write_rows_csv  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--areas", default="10,14,18,22,26", help="comma-separated view sizes k")
    parser.add_argument("--model", default=None, help="model (default: the shipped one)")
    parser.add_argument("--out", default="results/size_study")
    parser.add_argument("--no-docs", action="store_true")
    args = parser.parse_args()
    import torch

    from envs.mode_dp import mode_dp
    from rf_sb3 import Planner
    from rf_sb3.local_view import LocalViewDecoder
    from rf_sb3.solvers import make_problem

    torch.set_num_threads(1)
    out = Path(args.out)
    backend = Planner.load(args.model).backend
    rows = []
    for n in SIZES:
        missions = validation_missions(n, COUNTS[n])
        best = reference(n, COUNTS[n], out)
        tensors = [make_problem(m, "transit").D for m in missions]
        for k in (int(a) for a in args.areas.split(",")):
            load = os.getloadavg()[0]
            t0 = time.perf_counter()
            orders = LocalViewDecoder(backend, view_areas=k).orders(missions)
            per = (time.perf_counter() - t0) / len(missions)
            costs = np.array([mode_dp(D, o)[0] for D, o in zip(tensors, orders)])
            rows.append(
                {"n": n, "view_areas": k, "gap_pct": float(100 * (costs / best - 1).mean()),
                 "ms_per_mission": 1000 * per, "load1": (load + os.getloadavg()[0]) / 2}
            )  # fmt: skip
            print(f"n={n} k={k}: {rows[-1]['gap_pct']:.2f} % {rows[-1]['ms_per_mission']:.0f} ms", flush=True)
    path = write_rows_csv(rows, out / "local_view_areas.csv")
    if not args.no_docs:
        (ROOT / "docs" / "local_view_areas.csv").write_text(path.read_text())


if __name__ == "__main__":
    main()
