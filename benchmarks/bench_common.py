"""Shared pieces of the benchmark scripts: CPU timing, the machine line, and writing a report.

A benchmark writes its results under its ``--out`` folder (markdown for reading, CSV for data)
and prints the markdown; nothing here edits the documentation.
"""

from __future__ import annotations

import csv
import platform
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import torch as th


def best_cpu_seconds(fn: Callable[[], object], repeats: int) -> float:
    """The smallest process CPU time of ``repeats`` calls of ``fn``, after one untimed warm-up call.

    :param fn: the work to time
    :param repeats: timed calls
    """
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.process_time()
        fn()
        times.append(time.process_time() - t0)
    return min(times)


def machine() -> str:
    """One line describing where a benchmark ran."""
    return f"{platform.processor() or platform.machine()}, torch {th.__version__}, {th.get_num_threads()} threads"


def write_report(text: str, out: Path) -> None:
    """Write a benchmark's markdown ``text`` to ``out`` (its folder created) and print it.

    :param text: the report
    :param out: the ``.md`` file to write
    """
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text.rstrip("\n") + "\n")
    print(text)


def write_csv(rows: Sequence[dict], out: Path) -> None:
    """Write ``rows`` (dicts with the same keys, in order) as a CSV file with a header.

    :param rows: at least one row
    :param out: the ``.csv`` file to write
    """
    if not rows:
        raise ValueError(f"{out}: no rows to write")
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
