"""Shared pieces of the benchmark scripts: CPU timing, the machine line, and writing a report.

A benchmark writes its results under its ``--out`` folder (markdown for reading, CSV for data)
and prints the markdown; nothing here edits the documentation.
"""

from __future__ import annotations

import platform
import time
from collections.abc import Callable
from pathlib import Path

import torch as th

from rf_sb3.benchmarking.tables import write_rows_csv as write_csv  # noqa: F401 (the scripts' CSV writer)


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
