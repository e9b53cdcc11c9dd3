"""``rf-sb3 benchmark``: run methods on a dataset file and write markdown + CSV tables."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``benchmark`` options."""
    parser.add_argument("--data", required=True, help="dataset .npz (rf-sb3 data make / data eval)")
    from rf_sb3.benchmarking.methods import METHODS

    parser.add_argument(
        "--methods",
        required=True,
        help="comma-separated specs name[:key=value...], e.g. exact,local_search:restarts=40,lkh:runs=5; "
        "names: " + ", ".join(sorted(METHODS)) + ". exact above 18 areas runs CP-SAT for up to time_limit "
        "(60 s) a mission, with workers = OMP_NUM_THREADS threads when that is set (else 2)",
    )
    parser.add_argument("--out", required=True, help="output directory for summary.md/.csv (created)")
    parser.add_argument(
        "--cost-model", default="transit", help="transit, mission or tsp (default: %(default)s)"
    )
    parser.add_argument(
        "--limit", type=int, default=None, help="use only the first LIMIT missions (default: all)"
    )
    parser.add_argument("--cache-dir", default=None, help="result cache (default OUT/cache)")
    parser.add_argument("--no-cache", action="store_true", help="neither read nor write the cache")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")


def run(args: argparse.Namespace) -> int:
    """Run the benchmark and print the markdown table."""
    import envs
    from rf_sb3.benchmarking import make_method, run_benchmark, write_tables

    path = Path(args.data)
    if not path.exists():
        raise ValueError(f"--data file {str(path)!r} does not exist")
    missions = envs.load_missions(path)
    if args.limit is not None:
        if args.limit < 1:
            raise ValueError(f"--limit must be positive, got {args.limit}")
        missions = missions[: args.limit]
    specs = [s for s in args.methods.split(",") if s.strip()]
    if not specs:
        raise ValueError("--methods names no method")
    methods = [make_method(s) for s in specs]  # all validated before anything runs
    out = Path(args.out)
    cache_dir = None if args.no_cache else Path(args.cache_dir) if args.cache_dir else out / "cache"
    result = run_benchmark(
        missions,
        methods,
        cost_model=args.cost_model,
        cache_dir=cache_dir,
        dataset=path.stem if args.limit is None else f"{path.stem}[:{len(missions)}]",
        progress=not args.no_progress,
    )
    paths = write_tables(result, out)
    print(paths["markdown"].read_text())
    print(f"tables: {paths['markdown']}, {paths['csv']}, {paths['instances']}")
    return 0
