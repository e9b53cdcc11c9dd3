"""Scaling: every planner at n = 20 ... 200, the learned planner included (run by hand; not a test).

    python benchmarks/scaling.py                       # the solvers and the shipped model; writes docs/scaling.csv + PNG
    python benchmarks/scaling.py --model m.zip --model-label "my model"   # another model's rows

Missions: regime ``paper`` (``--regime dense`` for the dense one); the first ``count`` missions of the fixed evaluation sets
``paper_n20`` ... ``paper_n50`` (``rf_sb3.benchmarking.EVAL_SETS``), and for the other sizes
``envs.make_missions("paper", n, count, seed=4000 + n)``; no training, validation or selection
draw uses these seeds. Per size and method: mean cost, gap to the best known (the cheapest plan
any row found on the instance; the long ``local_search`` reference run is one of the rows), worst
gap, wall and CPU time per mission (one mission at a time, one thread, the model included), and
with ``--memory`` peak memory (the rise of the process's peak resident set during one solve,
reset per mission through ``/proc/self/clear_refs``; Linux only, else ``n/a``). ``--memory``
re-runs the script with glibc's mmap threshold fixed, so that freed memory leaves the resident
set; every large block is then mapped and unmapped, which slows the learned planner's tensors far
more than the solvers: its times are only comparable without ``--memory`` (the default), and a
cached row is re-run when it was measured in the other mode (the long reference run excepted:
it only fixes the best known).

Rows: ``nearest``, ``two_stage``, ``local_search`` (the full problem: entry corners and patterns
free), the paper's fixed-entry setup (``fixed_entry``: every area's mode fixed in advance, then
LKH-3 on the order; kept to reproduce the paper's tables, not a real baseline), the reference
``local_search`` with :data:`REFERENCE_ROUNDS` perturbation rounds, and the learned planner
(``rf_sb3.Planner``): greedy, ``symmetry`` x 4 starts + ``mode_dp`` (the recommended decode at the
training size), ``local_view`` (greedy on a view re-encoded at every step) and ``local_view_symmetry``, ``clusters`` + ``redecode`` (the model alone at any size) and the hybrid
``two_stage`` start + ``redecode``.

``--interleave 50,100,200`` instead times the fast hybrid and ``local_search`` alternately, mission
by mission on the same missions (two passes, after a warm-up), and writes their ratio with the
load to ``<out>/interleaved.csv`` (and ``docs/scaling_interleaved.csv`` unless ``--no-docs``): the
machine's load then falls on both alike, which the row-by-row table cannot promise.

Writes ``<out>/scaling.csv`` and ``<out>/scaling.md`` (one row per size and method); unless
``--no-docs`` also ``docs/scaling.csv`` and ``docs/img/scaling.png`` (mean cost and gap against
n). Per-(size, method) results are cached in ``<out>/cache``, so an interrupted run resumes.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

import envs
from envs import Mission
from rf_sb3.benchmarking import BenchmarkResult, Method, MethodResult, eval_set, make_method, summarize
from rf_sb3.benchmarking.tables import COLUMNS

ROOT = Path(__file__).resolve().parents[1]
PLOT = ROOT / "docs" / "img" / "scaling.png"
SIZES = (20, 30, 40, 50, 75, 100, 150, 200)
#: missions per size (the machine is small: 2 shared cores)
COUNTS = {20: 32, 30: 32, 40: 32, 50: 32, 75: 16, 100: 16, 150: 8, 200: 8}
#: rounds of the long reference run (the best known at these sizes is not proven)
REFERENCE_ROUNDS = 4000
FIXED_ENTRY_LABEL = "fixed_entry (paper setup, modes fixed)"
REFERENCE_LABEL = f"local_search:restarts={REFERENCE_ROUNDS} (reference)"
#: the learned planner's rows: (tag, Planner.plan options)
MODEL_ROWS: tuple[tuple[str, dict], ...] = (
    ("greedy", {"decode": "greedy"}),
    ("symmetry x 4 starts + mode_dp", {"decode": "symmetry", "starts": 4, "refine": "mode_dp"}),
    ("local view", {"decode": "local_view"}),
    ("local view, 8 symmetries", {"decode": "local_view_symmetry"}),
    ("clusters + redecode", {"decode": "clusters", "refine": "redecode"}),
    ("two_stage start + redecode (hybrid)", {"decode": "two_stage", "refine": "redecode"}),
    (
        "two_stage start + redecode, fast rounds (hybrid)",
        {"decode": "two_stage", "refine": "redecode", "rounds": "fast"},
    ),
)


def scaling_missions(n: int, count: int, regime: str = "paper") -> tuple[list[Mission], str]:
    """The missions of one size and a line saying where they come from."""
    name = f"{regime}_n{n}"
    try:
        es = eval_set(name)
    except ValueError:
        seed = 4000 + n
        return envs.make_missions(
            regime, n, count, seed=seed
        ), f"make_missions({regime!r}, {n}, {count}, seed={seed})"
    return es.missions(count=count), f"{name}[:{count}] (seed {es.seed})"


def solver_specs(n: int) -> list[tuple[str, str]]:
    """``(label, method spec)`` of the solver rows at size ``n``."""
    return [
        ("nearest", "nearest"),
        ("two_stage", "two_stage"),
        ("local_search", "local_search"),
        (FIXED_ENTRY_LABEL, "fixed_entry"),
        (REFERENCE_LABEL, f"local_search:restarts={REFERENCE_ROUNDS}"),
    ]


class PlannerMethod(Method):
    """The learned planner through ``rf_sb3.Planner``, one mission at a time, one torch thread.

    :param path: a shipped model's name or a model zip
    :param options: ``Planner.plan`` keyword arguments (``decode``, ``refine``, ``starts``, ``rounds``)
    :param label: table label
    :param cost_model: what the planner optimizes
    """

    name = "routeformer"

    def __init__(self, path: str, options: dict, label: str, cost_model: str) -> None:
        import torch

        from rf_sb3.planner import Planner

        super().__init__(label)
        torch.set_num_threads(1)  # like the solvers: 1 thread
        self.planner = Planner.load(path, cost_model=cost_model)
        self.options = dict(options)

    def warmup(self, mission: Mission, cost_model: str) -> None:
        self.solve_one(mission, cost_model)

    def solve_one(self, mission: Mission, cost_model: str) -> MethodResult:
        t0 = time.perf_counter()
        plan = self.planner.plan(mission, **self.options)
        return MethodResult(plan, time.perf_counter() - t0)


def _status_kb(field: str) -> int | None:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(field + ":"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def _reset_peak() -> int | None:
    """Reset the peak resident set to the current one; return the current one (kB)."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        return None
    return _status_kb("VmRSS")


def _memory_mode() -> bool:
    """Whether this process runs with the fixed mmap threshold of ``--memory``."""
    return os.environ.get("MALLOC_MMAP_THRESHOLD_") is not None


def run_method(method: Method, missions: list[Mission], cost_model: str) -> tuple[list[dict], float | None]:
    """Solve every mission; ``(per-mission records, peak memory in MB or None)`` (the peak only in
    ``--memory`` mode)."""
    method.warmup(missions[0], cost_model)
    records, peaks = [], []
    for m in missions:
        before = _reset_peak() if _memory_mode() else None
        cpu = time.process_time()
        r = method.solve_one(m, cost_model)
        cpu = time.process_time() - cpu
        hwm = _status_kb("VmHWM")
        if before is not None and hwm is not None:
            peaks.append((hwm - before) / 1024)
        records.append(
            {
                "order": r.plan.order.tolist(),
                "corners": r.plan.corners.tolist(),
                "patterns": r.plan.patterns.tolist(),
                "time_s": r.time_s,
                "cpu_s": cpu,
            }
        )
    return records, (max(peaks) if peaks else None)


def load_records(mission: Mission, rec: dict, cost_model: str) -> MethodResult:
    plan = envs.make_plan(mission, rec["order"], rec["corners"], rec["patterns"], cost_model=cost_model)
    return MethodResult(plan, rec["time_s"])


def run_size(
    n: int, count: int, methods: list[tuple[str, object]], cost_model: str, cache: Path, regime: str = "paper"
) -> tuple[list[dict], str]:
    """All rows of one size: ``(rows, missions line)``."""
    missions, where = scaling_missions(n, count, regime)
    result = BenchmarkResult(f"{regime} n={n}", cost_model, len(missions))
    memory: dict[str, float | None] = {}
    loads: dict[str, float] = {}
    cpus: dict[str, float] = {}
    for label, make in methods:
        tag = "" if regime == "paper" else f"{regime}_"
        path = cache / f"{tag}n{n}_c{count}_{cost_model}_{label.replace('/', '_').replace(' ', '_')}.json"
        saved = json.loads(path.read_text()) if path.exists() else None
        if (
            saved is not None
            and label != REFERENCE_LABEL
            and saved.get("memory_mode", True) != _memory_mode()
        ):
            saved = None  # timed in the other mode: not comparable with this run's rows
        if saved is None:
            method = make() if callable(make) else make_method(str(make))
            method.label = label
            load = os.getloadavg()[0]
            t0 = time.perf_counter()
            records, peak = run_method(method, missions, cost_model)
            saved = {
                "records": records,
                "peak_mb": peak,
                "load1": (load + os.getloadavg()[0]) / 2,
                "memory_mode": _memory_mode(),
            }
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(saved))
            print(f"[n={n}] {label}: {time.perf_counter() - t0:.1f} s wall", flush=True)
        result.results[label] = [load_records(m, r, cost_model) for m, r in zip(missions, saved["records"])]
        memory[label] = saved["peak_mb"]
        loads[label] = saved["load1"]
        cpus[label] = float(np.mean([r.get("cpu_s", np.nan) for r in saved["records"]]))
    rows = summarize(result)
    for row in rows:
        label = row["method"]
        row.update(n=n, peak_mb=memory[label], load1=loads[label], cpu_ms_mean=1000 * cpus[label])
    return rows, where


def _ms(t: float) -> str:
    if not np.isfinite(t):
        return "n/a"
    return f"{t / 1000:.2f} s" if t >= 1000 else f"{t:.1f} ms"


def markdown(rows: list[dict], wheres: dict[int, str]) -> str:
    out = [
        "| n | method | mean cost | gap mean | gap max | wall / mission | CPU / mission | peak memory | load |",
        "|---:|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        mem = "n/a" if r["peak_mb"] is None else f"{r['peak_mb']:.1f} MB"
        out.append(
            f"| {r['n']} | {r['method']} | {r['mean_cost']:.4f} | {r['gap_mean_pct']:.3f} % | "
            f"{r['gap_max_pct']:.2f} % | {_ms(r['time_ms_mean'])} | {_ms(r['cpu_ms_mean'])} | {mem} | "
            f"{r['load1']:.1f} |"
        )
    out.append("")
    out.append("Missions: " + "; ".join(f"n = {n}: {w}" for n, w in wheres.items()) + ".")
    return "\n".join(out)


def plot(rows: list[dict], path: Path, learned: str | None = None, regime: str = "paper") -> None:
    """Mean cost and gap against n, one line per method (dashed: labels starting with ``learned``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = list(dict.fromkeys(r["method"] for r in rows))
    fig, (ax, gx) = plt.subplots(1, 2, figsize=(11, 5.0 + 0.16 * len(labels)))
    for label in labels:
        pts = sorted((r["n"], r["mean_cost"], r["gap_mean_pct"]) for r in rows if r["method"] == label)
        style = "--" if learned and label.startswith(learned) else "-"
        marker = "s" if len(pts) == 1 else "o"
        ax.plot([p[0] for p in pts], [p[1] for p in pts], style, marker=marker, label=label)
        gx.plot([p[0] for p in pts], [max(p[2], 1e-3) for p in pts], style, marker=marker, label=label)
    ax.set_xlabel("areas n")
    ax.set_ylabel("mean cost (transit, unit square)")
    ax.set_title(f"Mean cost against mission size ({regime} regime)")
    gx.set_xlabel("areas n")
    gx.set_ylabel("mean gap to best known, % (0 drawn at 0.001)")
    gx.set_yscale("log")
    gx.set_title("Gap to the best known")
    for a in (ax, gx):
        a.grid(alpha=0.3)
    handles, names = ax.get_legend_handles_labels()
    fig.legend(handles, names, loc="lower center", ncol=2, fontsize=7, frameon=False)
    fig.tight_layout(rect=(0, 0.035 * len(labels) / 2 + 0.02, 1, 1))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _fixed_malloc_thresholds() -> None:
    """Re-run this script with glibc's dynamic mmap threshold off: large blocks are then always
    mapped and unmapped, so a freed tensor leaves the resident set and every solve's peak rise is
    its own (otherwise memory freed by an earlier solve is reused unseen and reads as 0 MB)."""
    if os.environ.get("MALLOC_MMAP_THRESHOLD_") is None and platform.system() == "Linux":
        env = {**os.environ, "MALLOC_MMAP_THRESHOLD_": "131072", "MALLOC_TRIM_THRESHOLD_": "131072"}
        os.execve(sys.executable, [sys.executable, *sys.argv], env)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--out", default="results/scaling", help="output directory (tables and cache)")
    parser.add_argument("--sizes", default=",".join(map(str, SIZES)), help="comma-separated n")
    parser.add_argument("--cost-model", default="transit")
    parser.add_argument("--regime", default="paper", choices=envs.REGIMES, help="mission regime")
    parser.add_argument(
        "--model",
        default="paper",
        help="the learned planner's model, or several comma-separated (default: shipped 'paper')",
    )
    parser.add_argument("--model-label", default="RouteFormer", help="name of the model's rows")
    parser.add_argument("--no-model", action="store_true", help="the solvers only")
    parser.add_argument("--no-docs", action="store_true", help="do not write docs/scaling.csv and the PNG")
    parser.add_argument(
        "--memory", action="store_true", help="measure peak memory (slows the learned rows: see above)"
    )
    parser.add_argument(
        "--interleave", help="comma-separated n: time the fast hybrid against local_search alternately"
    )
    args = parser.parse_args()
    if args.interleave:
        interleaved([int(s) for s in args.interleave.split(",")], args.model.split(",")[0], Path(args.out),
                    not args.no_docs, args.regime)  # fmt: skip
        return
    if args.memory:
        _fixed_malloc_thresholds()
    out = Path(args.out)
    sizes = [int(s) for s in args.sizes.split(",")]
    all_rows: list[dict] = []
    wheres: dict[int, str] = {}
    for n in sizes:
        methods: list[tuple[str, object]] = list(solver_specs(n))
        models = [] if args.no_model else args.model.split(",")
        for model in models:
            name = args.model_label if len(models) == 1 else f"{args.model_label} ({model})"
            for tag, options in MODEL_ROWS:
                label = f"{name} {tag}"
                methods.append(
                    (label, lambda o=options, lab=label, m=model: PlannerMethod(m, o, lab, args.cost_model))
                )
        rows, wheres[n] = run_size(n, COUNTS.get(n, 8), methods, args.cost_model, out / "cache", args.regime)
        all_rows.extend(rows)
        write_outputs(
            all_rows, wheres, out, docs=not args.no_docs, learned=args.model_label, regime=args.regime
        )


def interleaved(sizes: list[int], model: str, out: Path, docs: bool, regime: str = "paper") -> None:
    """The fast hybrid and ``local_search`` timed alternately per mission (see the module docstring)."""
    import torch

    from rf_sb3 import Planner

    torch.set_num_threads(1)
    hybrid, solver = Planner.load(model), Planner(method="local_search")
    options = dict(MODEL_ROWS)["two_stage start + redecode, fast rounds (hybrid)"]
    rows = []
    for n in sizes:
        missions, where = scaling_missions(n, COUNTS.get(n, 8), regime)
        hybrid.plan(missions[0], **options)  # warm-up
        solver.plan(missions[0])
        times: dict[str, list[float]] = {"hybrid": [], "local_search": []}
        loads = [os.getloadavg()[0]]
        for _ in range(2):
            for m in missions:
                for name, plan in (
                    ("hybrid", lambda m=m: hybrid.plan(m, **options)),
                    ("local_search", lambda m=m: solver.plan(m)),
                ):
                    t0 = time.perf_counter()
                    plan()
                    times[name].append(time.perf_counter() - t0)
            loads.append(os.getloadavg()[0])
        h, ls = 1000 * float(np.mean(times["hybrid"])), 1000 * float(np.mean(times["local_search"]))
        rows.append({"n": n, "missions": where, "hybrid_fast_ms": round(h, 1), "local_search_ms": round(ls, 1),
                     "ratio": round(h / ls, 3), "load1": round(float(np.mean(loads)), 2)})  # fmt: skip
        print(rows[-1], flush=True)
    out.mkdir(parents=True, exist_ok=True)
    with (out / "interleaved.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    if docs:
        suffix = "" if regime == "paper" else f"_{regime}"
        (ROOT / "docs" / f"scaling{suffix}_interleaved.csv").write_text((out / "interleaved.csv").read_text())


def write_outputs(
    rows: list[dict], wheres: dict[int, str], out: Path, docs: bool, learned: str, regime: str = "paper"
) -> None:
    """The CSV and markdown table in ``out`` (and ``docs/scaling.csv`` + the PNG with ``docs``;
    ``docs/scaling_<regime>.csv`` and ``docs/img/scaling_<regime>.png`` for another regime)."""
    out.mkdir(parents=True, exist_ok=True)
    keys = ["n", *(c for c in COLUMNS if c != "proven_optimal"), "cpu_ms_mean", "peak_mb", "load1"]
    with (out / "scaling.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    table = markdown(rows, wheres)
    (out / "scaling.md").write_text(table + "\n")
    print(table, flush=True)
    if docs:
        suffix = "" if regime == "paper" else f"_{regime}"
        (ROOT / "docs" / f"scaling{suffix}.csv").write_text((out / "scaling.csv").read_text())
        plot(rows, PLOT.with_name(f"scaling{suffix}.png"), learned=learned, regime=regime)


if __name__ == "__main__":
    main()
