"""Summary tables of a benchmark: markdown and CSV."""

from __future__ import annotations

import csv
import io
import os
from pathlib import Path

import numpy as np

from rf_sb3.benchmarking.runner import BenchmarkResult

COLUMNS = (
    "method",
    "instances",
    "mean_cost",
    "std_cost",
    "gap_mean_pct",
    "gap_max_pct",
    "best_count",
    "time_ms_mean",
    "proven_optimal",
)


def summarize(result: BenchmarkResult) -> list[dict]:
    """One row per method: mean and std of the cost, gap ``cost / best_known - 1`` per instance
    (mean and max, in %), instances where it matches the best known (to 1e-9), mean time per
    instance, and instances it proved optimal.
    """
    best = result.best_known()
    rows = []
    for label, res in result.results.items():
        cost = np.array([r.plan.cost for r in res])
        gap = cost / best - 1.0
        rows.append(
            {
                "method": label,
                "instances": len(res),
                "mean_cost": float(cost.mean()),
                "std_cost": float(cost.std(ddof=1)) if len(res) > 1 else 0.0,
                "gap_mean_pct": float(100 * gap.mean()),
                "gap_max_pct": float(100 * gap.max()),
                "best_count": int(np.sum(gap <= 1e-9)),
                "time_ms_mean": float(1000 * np.mean([r.time_s for r in res])),
                "proven_optimal": int(sum(r.optimal for r in res)),
            }
        )
    return rows


def markdown_table(result: BenchmarkResult, title: str | None = None) -> str:
    """A markdown table of :func:`summarize`, with a line on how the best known is certified."""
    rows = summarize(result)
    proven = int(result.proven_optimal().sum())
    head = title or f"{result.dataset} ({result.n_instances} instances, cost model `{result.cost_model}`)"
    lines = [
        f"**{head}** — best known proven optimal on {proven}/{result.n_instances} instances",
        "",
        "| method | mean cost | std | gap mean | gap max | = best | time / inst. | proven opt. |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['method']} | {r['mean_cost']:.4f} | {r['std_cost']:.4f} | {r['gap_mean_pct']:.3f} % "
            f"| {r['gap_max_pct']:.2f} % | {r['best_count']} | {_fmt_time(r['time_ms_mean'])} "
            f"| {r['proven_optimal']} |"
        )
    return "\n".join(lines) + "\n"


def _fmt_time(ms: float) -> str:
    return f"{ms:.2f} ms" if ms < 1000 else f"{ms / 1000:.2f} s"


def csv_table(result: BenchmarkResult) -> str:
    """The summary as CSV (one row per method, columns :data:`COLUMNS` plus the dataset)."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=["dataset", "cost_model", *COLUMNS], lineterminator="\n")
    w.writeheader()
    for r in summarize(result):
        w.writerow({"dataset": result.dataset, "cost_model": result.cost_model, **r})
    return buf.getvalue()


def per_instance_csv(result: BenchmarkResult) -> str:
    """Per-instance costs, times and optimality flags of every method (long format)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["instance", "method", "cost", "time_s", "optimal", "lower_bound"])
    for label, res in result.results.items():
        for i, r in enumerate(res):
            w.writerow([i, label, repr(r.plan.cost), f"{r.time_s:.6f}", int(r.optimal), r.lower_bound])
    return buf.getvalue()


def write_tables(
    result: BenchmarkResult, out_dir: str | os.PathLike, stem: str = "summary"
) -> dict[str, Path]:
    """Write ``<stem>.md``, ``<stem>.csv`` and ``<stem>_instances.csv`` into ``out_dir``.

    :return: kind → path
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {
        "markdown": out / f"{stem}.md",
        "csv": out / f"{stem}.csv",
        "instances": out / f"{stem}_instances.csv",
    }
    for kind, text in (
        ("markdown", markdown_table(result)),
        ("csv", csv_table(result)),
        ("instances", per_instance_csv(result)),
    ):
        tmp = paths[kind].with_suffix(paths[kind].suffix + ".tmp")
        tmp.write_text(text)
        os.replace(tmp, paths[kind])
    return paths


def write_rows_csv(rows: list[dict], path: str | os.PathLike) -> Path:
    """Write ``rows`` (dicts with the same keys, in column order) as a CSV file with a header.

    :param rows: at least one row
    :param path: the ``.csv`` file (its folder is created)
    :return: ``path``
    :raises ValueError: for no rows
    """
    path = Path(path)
    if not rows:
        raise ValueError(f"{path}: no rows to write")
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    return path
