"""Solver benchmark on the fixed evaluation sets (run by hand; writes tables, not a test).

    python benchmarks/solvers.py --out results/solvers            # the scaled-down plan below
    python benchmarks/solvers.py --out results/solvers --only paper_n10

Each stage runs some methods on the first ``count`` missions of a fixed evaluation set
(``rf_sb3.benchmarking.EVAL_SETS``) through the cached harness, and writes
``<out>/<stage>.md|.csv``; ``<out>/solvers.md`` collects every table. The full sizes (1280 missions, LKH with 20 candidates x 5 runs at
18 s per instance) do not fit a session on 2 shared cores, so the counts and LKH's budget are
reduced here; the counts are printed in every table title.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from rf_sb3.benchmarking import eval_set, make_method, markdown_table, run_benchmark, write_tables

CHEAP = ["local_search", "two_stage", "nearest", "fixed_entry"]
LKH = "lkh:max_trials=100"
LS_STRONG = "local_search:restarts=100"

#: (stage name, evaluation set, missions, method specs)
STAGES: list[tuple[str, str, int, list[str]]] = [
    ("paper_n10", "paper_n10", 256, ["exact", *CHEAP, LKH]),
    ("paper_n10_ortools", "paper_n10", 32, ["exact", "local_search", "ortools:time_limit=0.5"]),
    ("large_n10", "large_n10", 256, ["exact", *CHEAP, LKH]),
    ("dense_n10", "dense_n10", 256, ["exact", *CHEAP, LKH]),
    ("paper_n15", "paper_n15", 64, ["exact", *CHEAP, LKH]),
    ("paper_n20", "paper_n20", 128, [*CHEAP, LS_STRONG, LKH]),
    ("large_n20", "large_n20", 128, [*CHEAP, LS_STRONG, LKH]),
    ("dense_n20", "dense_n20", 128, [*CHEAP, LS_STRONG, LKH]),
    ("polygons_n20", "polygons_n20", 128, [*CHEAP, LS_STRONG, LKH]),
    ("paper_n20_exact", "paper_n20", 8, ["exact:max_n=20", *CHEAP, LS_STRONG, LKH, "ortools:time_limit=2.0"]),
    ("dense_n20_exact", "dense_n20", 8, ["exact:max_n=20", *CHEAP, LS_STRONG, LKH]),
    ("paper_n30", "paper_n30", 32, [*CHEAP, LS_STRONG, LKH]),
    ("paper_n40", "paper_n40", 32, [*CHEAP, LS_STRONG, LKH]),
    ("paper_n50", "paper_n50", 32, [*CHEAP, LS_STRONG, LKH]),
]


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--out", default="results/solvers", help="output directory (tables and cache)")
    parser.add_argument("--only", default=None, help="comma-separated stage names")
    parser.add_argument("--cost-model", default="transit")
    args = parser.parse_args()
    out = Path(args.out)
    wanted = None if args.only is None else set(args.only.split(","))
    sections = []
    for stage, set_name, count, specs in STAGES:
        if wanted is not None and stage not in wanted:
            continue
        es = eval_set(set_name)
        missions = es.missions(count=count)
        t0 = time.perf_counter()
        result = run_benchmark(
            missions,
            [make_method(s) for s in specs],
            cost_model=args.cost_model,
            cache_dir=out / "cache",
            dataset=f"{set_name}[:{count}]",
        )
        write_tables(result, out, stem=stage)
        title = (
            f"{set_name}: regime {es.regime}, n = {es.n}, first {count} of {es.count} missions "
            f"(seed {es.seed}), cost model `{args.cost_model}`"
        )
        table = markdown_table(result, title=title)
        sections.append(table)
        print(table, flush=True)
        print(f"[{stage}] {time.perf_counter() - t0:.0f} s wall", flush=True)
    (out / "solvers.md").write_text("\n".join(sections))


if __name__ == "__main__":
    main()
