"""Old against new solver code in one run: the same seeded missions, alternating, same machine.

    python benchmarks/solvers.py --old 4671114 --out results/refactor     # via the solver benchmark
    python benchmarks/solver_refactor_check.py --old 4671114 --out results/refactor --tests

The old revision is extracted with ``git archive`` into ``<out>/tree-<rev>`` (kept, so its numba
cache is reused by the next run). Each round times every workload row in two subprocesses, one
per tree, back to back (which goes first alternates), whose ``PYTHONPATH`` is that tree, so a
change of the machine's load hits both alike; a worker warms its solver up (numba cache load or
compilation), then times it on fixed evaluation-set missions, and reports process CPU time, wall
time and a digest of the plans (equal digests: bit-identical plans and costs). The ratio is the
median new time over the median old time. ``--tests`` also times the solver tests
(``tests/test_solvers_*.py`` of each tree) the same way. The table goes to ``<out>/refactor.md``
and, with ``--docs``, into the ``### Refactor check (issue 11)`` subsection of
``docs/benchmarks.md``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import statistics
import subprocess
import sys
import tarfile
import time
from io import BytesIO
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
#: (method spec, evaluation set, missions): what each worker times
WORKLOAD: list[tuple[str, str, int]] = [
    ("exact", "paper_n10", 16),
    ("mode_dp", "paper_n50", 32),
    ("nearest", "paper_n20", 32),
    ("two_stage", "paper_n20", 32),
    ("local_search", "paper_n20", 16),
    ("local_search", "polygons_n20", 8),
    ("local_search", "paper_n50", 2),
    ("lkh:max_trials=100", "paper_n20", 3),
    ("fixed_entry", "paper_n20", 16),
    ("ortools:time_limit=None:solution_limit=100", "paper_n10", 2),
]
HEADING = "### Refactor check (issue 11)"


def worker(only: int | None = None) -> None:
    """Time every workload row (or only row ``only``) with the ``rf_sb3`` on ``PYTHONPATH``; print
    one JSON line."""
    import numba

    import rf_sb3.solvers as solvers_pkg
    from rf_sb3.benchmarking import eval_set, parse_spec
    from rf_sb3.solvers import solve

    compiled = [  # njit dispatchers already compiled right after import (should be none)
        f"{mod}.{name}"
        for mod, m in list(sys.modules.items())
        if mod.startswith(solvers_pkg.__name__)
        for name, obj in vars(m).items()
        if isinstance(obj, numba.core.registry.CPUDispatcher) and obj.signatures
    ]
    rows = {}
    for k, (spec, set_name, count) in enumerate(WORKLOAD):
        if only is not None and k != only:
            continue
        name, options = parse_spec(spec)
        missions = eval_set(set_name).missions(count=count)
        solve(missions[0], name, **options)  # warm-up: numba cache, imports
        digest = hashlib.sha256()
        c0, w0 = time.process_time(), time.perf_counter()
        for m in missions:
            plan = solve(m, name, **options)
            for a in (plan.order, plan.corners, plan.patterns):
                digest.update(a.tobytes())
            digest.update(repr(plan.cost).encode())
        rows[f"{spec} on {set_name}[:{count}]"] = {
            "cpu": (time.process_time() - c0) / count,
            "wall": (time.perf_counter() - w0) / count,
            "digest": digest.hexdigest()[:16],
        }
    print(json.dumps({"rows": rows, "compiled_at_import": compiled}))


def old_tree(rev: str, out: Path) -> Path:
    """``<out>/tree-<rev>``: the revision's files (extracted once)."""
    dest = out / f"tree-{rev}"
    if not (dest / "rf_sb3").is_dir():
        data = subprocess.run(["git", "archive", rev], cwd=ROOT, check=True, capture_output=True).stdout
        dest.mkdir(parents=True, exist_ok=True)
        with tarfile.open(fileobj=BytesIO(data)) as tar:
            tar.extractall(dest, filter="data")
    return dest


def _env(tree: Path) -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(tree), "OMP_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}


def run_worker(tree: Path, row: int | None = None) -> dict:
    load = os.getloadavg()[0]
    res = subprocess.run(
        [sys.executable, __file__, "--worker", *([] if row is None else ["--row", str(row)])],
        cwd=tree,
        env=_env(tree),
        check=True,
        capture_output=True,
        text=True,
    )
    out = json.loads(res.stdout.strip().splitlines()[-1])
    out["load"] = (load + os.getloadavg()[0]) / 2
    return out


def run_tests(tree: Path) -> dict:
    files = sorted(str(p.relative_to(tree)) for p in (tree / "tests").glob("test_solvers_*.py"))
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    res = subprocess.run(
        [sys.executable, "-m", "pytest", "-p", "no:cacheprovider", *files],  # "-q" from pyproject
        cwd=tree,
        env=_env(tree),
        capture_output=True,
        text=True,
    )
    wall = time.perf_counter() - t0
    summary = res.stdout.strip().splitlines()[-1] if res.stdout.strip() else res.stderr[-200:]
    return {"wall": wall, "load": (load + os.getloadavg()[0]) / 2, "summary": summary, "files": len(files)}


def _median(runs: list[dict], row: str, key: str) -> float:
    return statistics.median(r["rows"][row][key] for r in runs)


def table(rev: str, old: list[dict], new: list[dict], tests: dict[str, list[dict]] | None) -> str:
    """The markdown subsection (heading included)."""
    loads = [r["load"] for r in old + new]
    lines = [
        HEADING,
        "",
        f"`python benchmarks/solver_refactor_check.py --old {rev} --tests --docs`: the solver code "
        f"before the reorganisation (`{rev}`: one `_kernels.py`, solver-name lists in three places) "
        f"against this tree, {len(old)} rounds, every row timed in one subprocess per tree, old and new "
        "back to back (order alternating), 1 thread, on 2 "
        "logical cores shared with other engineers' jobs (1-minute load average "
        f"{min(loads):.1f}-{max(loads):.1f} during the timed runs, so absolute times are inflated; "
        "compare the ratios). Time per mission after a warm-up solve, median over the rounds; "
        "ratio = new / old (below 1: faster). Plans: whether both trees returned the same orders, "
        "corners, patterns and costs on every mission (digest of all plans).",
        "",
        "| solver on missions | old CPU ms | new CPU ms | ratio CPU | old wall ms | new wall ms | ratio wall | plans | load |",
        "|---|---:|---:|---:|---:|---:|---:|---|---:|",
    ]
    for row in old[0]["rows"]:
        oc, nc = _median(old, row, "cpu"), _median(new, row, "cpu")
        ow, nw = _median(old, row, "wall"), _median(new, row, "wall")
        same = all(r["rows"][row]["digest"] == old[0]["rows"][row]["digest"] for r in old + new)
        load = statistics.median(r["load"] for r in old + new)
        lines.append(
            f"| `{row}` | {1e3 * oc:.2f} | {1e3 * nc:.2f} | {nc / oc:.3f} | {1e3 * ow:.2f} | "
            f"{1e3 * nw:.2f} | {nw / ow:.3f} | {'identical' if same else '**differ**'} | {load:.1f} |"
        )
    compiled = sorted({c for r in old + new for c in r["compiled_at_import"]})
    lines += ["", f"numba kernels compiled at `import rf_sb3.solvers`: {len(compiled)} (old and new)."]
    if tests:
        lines += ["", "Solver tests (`python -m pytest tests/test_solvers_*.py` of each tree, wall):", ""]
        lines += ["| tree | files | result | wall s | load |", "|---|---:|---|---:|---:|"]
        for name, runs in tests.items():
            for t in runs:
                lines.append(
                    f"| {name} | {t['files']} | {t['summary']} | {t['wall']:.1f} | {t['load']:.1f} |"
                )
    return "\n".join(lines) + "\n"


def write_docs(section: str) -> None:
    """Put ``section`` into ``docs/benchmarks.md`` (replacing an earlier one, else before the
    ``### Learned planner beyond its training size`` subsection of the solver section)."""
    path = ROOT / "docs" / "benchmarks.md"
    text = path.read_text()
    if HEADING in text:
        start = text.index(HEADING)
        end = text.index("\n### ", start + len(HEADING))
        text = text[:start] + section + text[end + 1 :]
    else:
        anchor = text.index("### Learned planner beyond its training size")
        text = text[:anchor] + section + "\n" + text[anchor:]
    path.write_text(text)


def refactor_check(rev: str, out: Path, rounds: int = 3, tests: bool = False, docs: bool = False) -> str:
    """Run the check (see the module docstring); return the markdown subsection."""
    out.mkdir(parents=True, exist_ok=True)
    trees = {"old": old_tree(rev, out), "new": ROOT}  # a worker warms each solver up before timing it
    runs: dict[str, list[dict]] = {"old": [], "new": []}
    for r in range(rounds):  # one subprocess per (round, row, tree), old and new back to back
        merged = {name: {"rows": {}, "compiled_at_import": [], "load": 0.0} for name in ("old", "new")}
        for row in range(len(WORKLOAD)):
            for name in ("old", "new") if (r + row) % 2 == 0 else ("new", "old"):
                res = run_worker(trees[name], row)
                merged[name]["rows"].update(res["rows"])
                merged[name]["compiled_at_import"] = res["compiled_at_import"]
                merged[name]["load"] += res["load"] / len(WORKLOAD)
        for name in ("old", "new"):
            runs[name].append(merged[name])
        print(f"round {r + 1}: load {merged['old']['load']:.1f}", flush=True)
    (out / "refactor.md").write_text(table(rev, runs["old"], runs["new"], None))  # before the tests
    test_runs = None
    if tests:
        test_runs = {f"old ({rev})": [], "new": []}
        for name, key in ((f"old ({rev})", "old"), ("new", "new"), (f"old ({rev})", "old"), ("new", "new")):
            test_runs[name].append(run_tests(trees[key]))
            print(f"tests {name}: {test_runs[name][-1]}", flush=True)
    section = table(rev, runs["old"], runs["new"], test_runs)
    (out / "refactor.md").write_text(section)
    (out / "refactor.json").write_text(
        json.dumps({"old": runs["old"], "new": runs["new"], "tests": test_runs})
    )
    if docs:
        write_docs(section)
    return section


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--row", type=int, default=None, help=argparse.SUPPRESS)
    parser.add_argument("--old", default="4671114", help="the revision to compare against")
    parser.add_argument("--out", default="results/refactor", help="output directory")
    parser.add_argument("--rounds", type=int, default=3, help="timing rounds per tree")
    parser.add_argument("--tests", action="store_true", help="also time the solver tests of each tree")
    parser.add_argument("--docs", action="store_true", help="write the table into docs/benchmarks.md")
    args = parser.parse_args()
    if args.worker:
        worker(args.row)
        return
    print(refactor_check(args.old, Path(args.out), args.rounds, args.tests, args.docs))


if __name__ == "__main__":
    main()
