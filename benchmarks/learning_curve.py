"""Plot a learning curve from a training CSV (run by hand; the model cards show the result).

    python benchmarks/learning_curve.py runs/a/memory.csv --x minutes --y mean_cost \\
        --title "REINFORCE, paper n = 20" --out docs/img/paper_curve.png

Any CSV with a header works: SB3's ``progress.csv`` (e.g. ``--x time/time_elapsed --y
eval/val_cost``) or ``benchmarks/reinforce_memory.py``'s samples. ``--y a,b`` draws one line per
column; rows whose value is empty or NaN are skipped; ``--reference VALUE:LABEL`` draws horizontal
lines (e.g. a solver's mean cost on the same validation set).
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path


def read_xy(path: Path, x: str, y: str) -> tuple[list[float], list[float]]:
    """The ``(x, y)`` columns of a CSV, skipping rows with an empty or NaN ``y``."""
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        for col in (x, y):
            if col not in (reader.fieldnames or []):
                raise ValueError(f"{path}: no column {col!r}; columns: {reader.fieldnames}")
        xs, ys = [], []
        for row in reader:
            if row[y] in ("", None) or math.isnan(float(row[y])):
                continue
            xs.append(float(row[x]))
            ys.append(float(row[y]))
    if not xs:
        raise ValueError(f"{path}: column {y!r} has no values")
    return xs, ys


def main(argv: list[str] | None = None) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("csv", type=Path)
    p.add_argument("--x", required=True)
    p.add_argument("--y", required=True, help="a column, or several separated by commas (one line each)")
    p.add_argument("--xlabel", default=None)
    p.add_argument("--ylabel", default=None)
    p.add_argument("--title", default="")
    p.add_argument("--reference", action="append", default=[], metavar="VALUE:LABEL")
    p.add_argument("--out", type=Path, required=True)
    args = p.parse_args(argv)
    series = {y: read_xy(args.csv, args.x, y) for y in args.y.split(",")}
    fig, ax = plt.subplots(figsize=(6, 3.6))
    for y, (xs, ys) in series.items():
        ax.plot(xs, ys, marker=".", label=y)
    x0 = min(xs[0] for xs, _ in series.values())
    for ref in args.reference:
        value, _, label = ref.partition(":")
        ax.axhline(float(value), linestyle="--", linewidth=1, color="grey")
        ax.annotate(label or value, (x0, float(value)), fontsize=8, va="bottom")
    ax.set_xlabel(args.xlabel or args.x)
    ax.set_ylabel(args.ylabel or args.y)
    ax.set_title(args.title, fontsize=10)
    if len(series) > 1:
        ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out} ({sum(len(xs) for xs, _ in series.values())} points)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
