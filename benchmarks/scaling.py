"""Scaling table: every planner at the paper's sizes n = 20 ... 200 (run by hand; writes tables, not a test).

    python benchmarks/scaling.py --out results/scaling                  # the solvers
    python benchmarks/scaling.py --out results/scaling --model m.zip    # + RouteFormer rows

Missions: regime ``paper``; the first ``count`` missions of the fixed evaluation sets
``paper_n20`` ... ``paper_n50`` (``rf_sb3.benchmarking.EVAL_SETS``), and for n = 100 and 200
``envs.make_missions("paper", n, count, seed=4000 + n)``. Per size and method: mean cost, gap to
the best known (the cheapest plan any row found on the instance, the long reference run
included), worst gap, wall time per mission, and peak memory (the rise of the process's peak
resident set over its size before the solve, reset per mission through ``/proc/self/clear_refs``;
so it counts C/LKH and torch memory too; Linux only, else ``n/a``).

Writes ``<out>/scaling.csv`` (one row per size and method) and ``<out>/scaling.md``; unless
``--no-docs`` also ``docs/scaling.csv`` (the same CSV; ``results/`` is not committed), the
``### Scaling`` subsection of ``## Solvers`` in ``docs/benchmarks.md`` and ``docs/img/scaling.png``
(mean cost against n, one line per method). Per-(size, method) results
are checkpointed in ``<out>/cache`` so an interrupted run resumes.

``--model PATH`` adds RouteFormer rows through ``rf_sb3.Planner``: greedy, and the 8 symmetries
with exact modes (``decode="symmetry", refine="mode_dp"``); above ``--dense-max-n`` areas the
encoder uses its k-nearest-neighbour graph (``knn=--knn``) instead of the dense one
(``--dense-also``: and the dense one too, to tell the graph's effect from the size's). The model is
loaded per size with ``Planner.load(PATH, max_areas=n)`` (same weights, policy rebuilt for N = n),
so a model trained at n = 20 plans every size. ``--model-label`` names its rows (default
"RouteFormer"); the label is part of the cache key.
"""

from __future__ import annotations

import argparse
import csv
import itertools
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
DOCS = ROOT / "docs" / "benchmarks.md"
PLOT = ROOT / "docs" / "img" / "scaling.png"
SIZES = (20, 30, 40, 50, 100, 200)
#: missions per size (the machine is small: 2 shared cores)
COUNTS = {20: 8, 30: 8, 40: 8, 50: 8, 100: 4, 200: 3}
#: rounds of the long reference run (the best known at these sizes is not proven)
REFERENCE_ROUNDS = 4000
#: LKH-3 on the Noon-Bean transform: trials, and TIME_LIMIT (s) per instance by size
LKH_TRIALS = 100
LKH_TIME_LIMIT = {20: None, 30: None, 40: None, 50: None, 100: 30.0, 200: 30.0}
FIXED_ENTRY_LABEL = "fixed_entry (paper setup, modes fixed)"


def scaling_missions(n: int, count: int) -> tuple[list[Mission], str]:
    """The missions of one size and a line saying where they come from."""
    name = f"paper_n{n}"
    try:
        es = eval_set(name)
    except ValueError:
        seed = 4000 + n
        return envs.make_missions(
            "paper", n, count, seed=seed
        ), f"make_missions('paper', {n}, {count}, seed={seed})"
    return es.missions(count=count), f"{name}[:{count}] (seed {es.seed})"


LKH_LABEL = f"lkh ({LKH_TRIALS} trials; TIME_LIMIT 30 s at n >= 100)"


def solver_specs(n: int) -> list[tuple[str, str]]:
    """``(label, method spec)`` of the solver rows at size ``n``."""
    limit = LKH_TIME_LIMIT.get(n, 30.0)
    lkh = f"lkh:max_trials={LKH_TRIALS}" + ("" if limit is None else f":time_limit={limit}")
    return [
        ("nearest", "nearest"),
        ("two_stage", "two_stage"),
        ("local_search", "local_search"),
        (LKH_LABEL, lkh),
        (FIXED_ENTRY_LABEL, "fixed_entry"),
        (
            f"local_search:restarts={REFERENCE_ROUNDS} (reference)",
            f"local_search:restarts={REFERENCE_ROUNDS}",
        ),
    ]


class PlannerMethod(Method):
    """RouteFormer through ``rf_sb3.Planner`` (a trained model zip).

    :param path: the model zip
    :param decode: ``"greedy"`` or ``"symmetry"``
    :param refine: ``None`` or ``"mode_dp"``
    :param knn: the encoder's k-NN graph size for this row (``None``: as trained)
    :param label: table label
    :param cost_model: what the planner picks candidates by
    :param max_areas: the size the policy is rebuilt for (``None``: as trained)
    """

    name = "routeformer"

    def __init__(
        self,
        path: str,
        decode: str,
        refine: str | None,
        knn: int | None,
        label: str,
        cost_model: str,
        max_areas: int | None = None,
    ) -> None:
        import torch

        from rf_sb3.planner import Planner

        super().__init__(label)
        torch.set_num_threads(1)  # like the solvers: 1 thread
        self.planner = Planner.load(path, cost_model=cost_model, max_areas=max_areas)
        self.decode, self.refine = decode, refine
        if knn is not None:
            encoder = getattr(getattr(self.planner.backend.model, "policy", None), "encoder", None)
            if encoder is None or not hasattr(encoder, "knn"):
                raise ValueError(f"{path}: the model's policy has no RouteFormer encoder to set knn on")
            encoder.knn = int(knn)

    def warmup(self, mission: Mission, cost_model: str) -> None:
        self.solve_one(mission, cost_model)

    def solve_one(self, mission: Mission, cost_model: str) -> MethodResult:
        t0 = time.perf_counter()
        plan = self.planner.plan(mission, decode=self.decode, refine=self.refine)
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


def run_method(method: Method, missions: list[Mission], cost_model: str) -> tuple[list[dict], float | None]:
    """Solve every mission; ``(per-mission records, peak memory in MB or None)``."""
    method.warmup(missions[0], cost_model)
    records, peaks = [], []
    for m in missions:
        before = _reset_peak()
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
    n: int, count: int, methods: list[tuple[str, object]], cost_model: str, cache: Path
) -> tuple[list[dict], str]:
    """All rows of one size: ``(rows, missions line)``."""
    missions, where = scaling_missions(n, count)
    result = BenchmarkResult(f"paper n={n}", cost_model, len(missions))
    memory: dict[str, float | None] = {}
    loads: dict[str, float] = {}
    cpus: dict[str, float] = {}
    for label, make in methods:
        path = cache / f"n{n}_c{count}_{cost_model}_{label.replace('/', '_').replace(' ', '_')}.json"
        if path.exists():
            saved = json.loads(path.read_text())
        else:
            method = make() if callable(make) else make_method(str(make))
            method.label = label
            load = os.getloadavg()[0]
            t0 = time.perf_counter()
            records, peak = run_method(method, missions, cost_model)
            saved = {"records": records, "peak_mb": peak, "load1": (load + os.getloadavg()[0]) / 2}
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


def plot(rows: list[dict], path: Path, learned: str | None = None) -> None:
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
    ax.set_title("Mean cost against mission size (paper regime)")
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


def write_docs(body: str, title: str = "### Scaling (n = 20 to 200)") -> None:
    """Replace (or add) the subsection ``title`` inside ``## Solvers`` of ``docs/benchmarks.md``."""
    from rf_sb3.benchmarking.docs_section import write_subsection

    write_subsection(DOCS, title.removeprefix("### "), body, "## Solvers")


def _fixed_malloc_thresholds() -> None:
    """Re-run this script with glibc's dynamic mmap threshold off: large blocks are then always
    mapped and unmapped, so a freed tensor leaves the resident set and every solve's peak rise is
    its own (otherwise memory freed by an earlier solve is reused unseen and reads as 0 MB)."""
    if os.environ.get("MALLOC_MMAP_THRESHOLD_") is None and platform.system() == "Linux":
        env = {**os.environ, "MALLOC_MMAP_THRESHOLD_": "131072", "MALLOC_TRIM_THRESHOLD_": "131072"}
        os.execve(sys.executable, [sys.executable, *sys.argv], env)


def main() -> None:
    _fixed_malloc_thresholds()
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--out", default="results/scaling", help="output directory (tables and cache)")
    parser.add_argument("--sizes", default=",".join(map(str, SIZES)), help="comma-separated n")
    parser.add_argument("--cost-model", default="transit")
    parser.add_argument("--model", help="RouteFormer model zip: adds the learned planner's rows")
    parser.add_argument(
        "--model-label", default="RouteFormer", help="name of the model's rows (e.g. which checkpoint)"
    )
    parser.add_argument("--knn", type=int, default=16, help="k-NN encoder graph above --dense-max-n")
    parser.add_argument("--dense-max-n", type=int, default=100, help="largest n encoded with the dense graph")
    parser.add_argument(
        "--dense-also", action="store_true", help="above --dense-max-n, also the dense encoder's rows"
    )
    parser.add_argument("--no-docs", action="store_true", help="do not touch docs/")
    args = parser.parse_args()
    out = Path(args.out)
    sizes = [int(s) for s in args.sizes.split(",")]
    all_rows: list[dict] = []
    wheres: dict[int, str] = {}
    for n in sizes:
        methods: list[tuple[str, object]] = list(solver_specs(n))
        if args.model is not None:
            graphs: list[int | None] = [None]
            if n > args.dense_max_n:
                graphs = [args.knn, None] if args.dense_also else [args.knn]
            for knn, (decode, refine, tag) in itertools.product(
                graphs, (("greedy", None, "greedy"), ("symmetry", "mode_dp", "symmetry + mode_dp"))
            ):
                graph = "dense" if knn is None else f"knn={knn}"
                label = f"{args.model_label} {tag} ({graph})"
                methods.append(
                    (
                        label,
                        lambda d=decode, r=refine, k=knn, lab=label, n=n: PlannerMethod(
                            args.model, d, r, k, lab, args.cost_model, max_areas=n
                        ),
                    )
                )
        rows, wheres[n] = run_size(n, COUNTS.get(n, 3), methods, args.cost_model, out / "cache")
        all_rows.extend(rows)
    out.mkdir(parents=True, exist_ok=True)
    keys = ["n", *(c for c in COLUMNS if c != "proven_optimal"), "peak_mb", "load1"]
    with (out / "scaling.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys, extrasaction="ignore")
        w.writeheader()
        w.writerows(all_rows)
    table = markdown(all_rows, wheres)
    (out / "scaling.md").write_text(table + "\n")
    print(table)
    if not args.no_docs:
        (ROOT / "docs" / "scaling.csv").write_text((out / "scaling.csv").read_text())
        plot(all_rows, PLOT, learned=args.model_label if args.model is not None else None)
        command = f"python benchmarks/scaling.py --out {args.out}"
        if args.model is not None:
            command += f' --model {Path(args.model).name} --model-label "{args.model_label}"'
            command += " --dense-also" if args.dense_also else ""
        note = (
            f"`{command}` ({platform.machine()}, 1 thread per solver and for torch; "
            "2 logical cores shared with other engineers' jobs, so times are inflated and noisy: the "
            "`load` column is the 1-minute load average while the row ran). Regime `paper`, cost model "
            f"`{args.cost_model}`. Gap = cost / best known - 1 per instance, best known = the cheapest plan of "
            f"any row (at these sizes it is not proven optimal; the reference is `local_search` with "
            f"{REFERENCE_ROUNDS} rounds). `{FIXED_ENTRY_LABEL}` fixes every area's entry corner and pattern "
            f"in advance (the paper's comparison) and is not a real baseline. `lkh` is LKH-3 on the "
            f"Noon-Bean transform with {LKH_TRIALS} trials and, at n >= 100, TIME_LIMIT = 30 s. Peak memory: "
            "rise of the process's peak resident set during one solve (largest over the missions; glibc's "
            "mmap threshold fixed so freed memory leaves the resident set). CPU = process CPU time of the "
            "solve (1 thread), less sensitive to the load than wall time."
        )
        if args.model is None:
            note += (
                " No RouteFormer rows: no trained model is shipped yet; rerun with `--model PATH` to add "
                "them (greedy, and symmetry + mode_dp; k-NN encoder above n = 100)."
            )
        else:
            from rf_sb3.policy_backend import load_model

            trained = int(load_model(args.model).observation_space["area_mask"].shape[0])
            note += (
                f" `{args.model_label}` rows: the model `{Path(args.model).name}` (trained with "
                f"max_areas = {trained}) loaded per size with `Planner.load(path, max_areas=n)`, the same "
                "weights in a policy rebuilt for N = n; `greedy` is one greedy rollout, `symmetry + mode_dp` "
                "the best of the 8 square symmetries' greedy rollouts, each with its modes re-chosen "
                f"exactly; above n = {args.dense_max_n} the encoder uses its k-NN graph (k = {args.knn}; "
                "the model was trained with the dense one)"
                + (", and the `(dense)` rows there the dense graph." if args.dense_also else ".")
            )
        write_docs(note + "\n\n" + table + "\n\n![mean cost against n](img/scaling.png)")


if __name__ == "__main__":
    main()
