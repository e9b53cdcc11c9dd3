"""``local_search`` against its previous implementation, same missions, same run (run by hand).

    python benchmarks/local_search_before.py          # writes its subsection in docs/benchmarks.md

The previous implementation (iterated local search from a nearest-neighbour tour, every move scored
by the exact mode DP, ``O(n²)`` per pass) is read from git at commit :data:`BEFORE` (``git show``)
and imported from a temporary file, so this script needs a git checkout. Both run on the same
``Problem`` (the cost tensor is built once per mission, outside the timing) one mission at a time,
1 thread. Gap = cost / best known - 1 with best known = the cheapest row per mission (not proven).
Times are wall-clock per mission; the ratio column is new / previous default, measured in the same
run; the 1-minute load average is printed beside each size (2 logical cores shared with others).
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import envs
from rf_sb3.benchmarking import eval_set
from rf_sb3.solvers._common import make_problem
from rf_sb3.solvers.local_search import local_search, reverse_modes
from rf_sb3.solvers.two_stage import solve_two_stage

ROOT = Path(__file__).resolve().parents[1]
BEFORE = "5edbcd5"
#: (n, missions, run the previous implementation with 100 rounds too)
SIZES = [(20, 32, True), (50, 16, True), (100, 3, False), (200, 3, False)]


def load_before():
    """The previous ``rf_sb3.solvers.local_search`` module, from git."""
    src = subprocess.run(
        ["git", "show", f"{BEFORE}:rf_sb3/solvers/local_search.py"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    path = Path(tempfile.mkdtemp()) / "local_search_before.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location("local_search_before", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def missions_for(n: int, count: int) -> tuple[list, str]:
    try:
        es = eval_set(f"paper_n{n}")
    except ValueError:
        return envs.make_missions(
            "paper", n, count, seed=4000 + n
        ), f"make_missions('paper', {n}, {count}, seed={4000 + n})"
    return es.missions(count=count), f"paper_n{n}[:{count}]"


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--no-docs", action="store_true")
    args = parser.parse_args()
    before = load_before()
    warm = envs.make_missions("paper", 8, 1, seed=0)[0]
    wp = make_problem(warm)
    before.local_search(wp, restarts=1)
    local_search(wp, restarts=1, rev=reverse_modes(warm, wp))
    lines = [
        "| n | missions | method | mean cost | gap mean | gap max | time / mission | time ratio | load |",
        "|---:|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for n, count, long_run in SIZES:
        missions, where = missions_for(n, count)
        rows: dict[str, list[tuple[float, float]]] = {}
        load = os.getloadavg()[0]
        for m in missions:
            problem = make_problem(m)
            rev = reverse_modes(m, problem)
            rows.setdefault("two_stage", []).append((solve_two_stage(m)[0].cost, np.nan))
            runs = [("previous default (restarts=20)", lambda p=problem: before.local_search(p, restarts=20))]
            if long_run:
                runs.append(("previous restarts=100", lambda p=problem: before.local_search(p, restarts=100)))
            runs.append(("new default", lambda p=problem, r=rev: local_search(p, rev=r)))
            for label, fn in runs:
                t0 = time.perf_counter()
                cost = fn()[0]
                rows.setdefault(label, []).append((float(cost), time.perf_counter() - t0))
        load = (load + os.getloadavg()[0]) / 2
        best = np.min([[c for c, _ in v] for v in rows.values()], axis=0)
        base_t = np.mean([t for _, t in rows["previous default (restarts=20)"]])
        for label, v in rows.items():
            c = np.array([x for x, _ in v])
            t = np.mean([x for _, x in v])
            gap = 100 * (c / best - 1)
            ts = "-" if np.isnan(t) else (f"{t:.2f} s" if t >= 1 else f"{1000 * t:.1f} ms")
            ratio = "-" if np.isnan(t) else f"{t / base_t:.2f}"
            lines.append(
                f"| {n} | {where} | {label} | {c.mean():.4f} | {gap.mean():.3f} % | {gap.max():.2f} % | {ts} | {ratio} | {load:.1f} |"
            )
            print(lines[-1], flush=True)
    body = (
        f"`python benchmarks/local_search_before.py`: the new `local_search` against the implementation at "
        f"commit `{BEFORE}`, on the same `Problem` per mission (tensor built outside the timing), same run, "
        "1 thread; `two_stage` is shown for its cost only (its time is not comparable: it builds the tensor). "
        "Best known = cheapest row per mission (not proven). 2 logical cores shared with other jobs.\n\n"
        + "\n".join(lines)
    )
    print(body)
    if not args.no_docs:
        sys.path.insert(0, str(ROOT / "benchmarks"))
        from scaling import write_docs

        write_docs(body, title="### local_search against its previous implementation")


if __name__ == "__main__":
    main()
