"""Size-generalization study: candidates graded on validation missions at n = 20, 50, 100 (run by hand).

    python benchmarks/size_study.py --run "shipped=paper" \\
        --run "reinforce_n50=runs/n50/checkpoints/*.zip" --out results/size_study

Every ``--run LABEL=GLOB`` is a training run (its checkpoints, or one model): each file is graded
with ``--decodes`` on the validation missions ``envs.make_missions("paper", n, count, seed=77000 +
n)`` (used for choosing decode options and checkpoints only, never reported: the reported sets of
``benchmarks/scaling.py`` use other seeds). Gap = cost / best known - 1, best known = the cheaper
of ``two_stage`` and ``local_search`` on the mission (cached in ``<out>/reference_n<n>.npz``).

A checkpoint's training minutes are read from its run's ``progress.csv`` (SB3's logger, in the
``--log-dir`` of ``rf-sb3 train``): ``time/time_elapsed`` at the first row with at least the
checkpoint's steps (``*_<steps>_steps.zip``), one core per run, so it is wall time on that core
and counts any load beside it; ``--cpu-minutes-offset`` adds the cost of the weights it started
from (0 counts a fine-tune on its own).

Writes ``<out>/size_study.csv`` (run, file, CPU-minutes, n, decode, gap, time per mission, load)
and ``<out>/size_study.png`` (gap against training CPU-minutes, one panel per size); unless
``--no-docs`` also copies both into ``docs/`` (``docs/size_study.csv``, ``docs/img/size_study.png``).
"""

from __future__ import annotations

import argparse
import csv
import glob
import os
import time
from pathlib import Path

import numpy as np

import envs

ROOT = Path(__file__).resolve().parents[1]
SIZES = (20, 50, 100)
COUNTS = {20: 64, 50: 32, 100: 16}
#: validation missions: ``make_missions("paper", n, count, seed=VALIDATION_SEED + n)``
VALIDATION_SEED = 77000
#: decodes by name: Planner.plan keyword arguments
DECODES: dict[str, dict] = {
    "greedy": {"decode": "greedy", "refine": "mode_dp"},
    "symmetry4": {"decode": "symmetry", "starts": 4, "refine": "mode_dp"},
    "clusters_redecode": {"decode": "clusters", "refine": "redecode"},
    "local_view": {"decode": "local_view"},
}


def validation_missions(n: int, count: int) -> list[envs.Mission]:
    return envs.make_missions("paper", n, count, seed=VALIDATION_SEED + n)


def reference(n: int, count: int, out: Path) -> np.ndarray:
    """Best known cost per validation mission (``two_stage`` and ``local_search``), cached."""
    from rf_sb3.solvers import solve

    path = out / f"reference_n{n}_c{count}.npz"
    if path.exists():
        return np.load(path)["best"]
    missions = validation_missions(n, count)
    best = np.array([min(solve(m, "two_stage").cost, solve(m, "local_search").cost) for m in missions])
    out.mkdir(parents=True, exist_ok=True)
    np.savez(path, best=best)
    return best


def cpu_minutes(path: Path, offset: float) -> float:
    """Training minutes of a checkpoint ``<log-dir>/checkpoints/*_<steps>_steps.zip`` from its run's
    ``<log-dir>/progress.csv``, interpolated linearly in steps between the log rows around it (a
    run logs every few updates; imitation every 100); ``offset`` for a file that is not such a
    checkpoint."""
    import re

    hit = re.search(r"_(\d+)_steps\.zip$", path.name)
    progress = path.parent.parent / "progress.csv"
    if hit is None or path.parent.name != "checkpoints" or not progress.exists():
        return offset
    steps = int(hit.group(1))
    before = (0.0, 0.0)  # (steps, seconds) of the last row below the checkpoint
    with progress.open() as f:
        for row in csv.DictReader(f):
            if not row.get("time/total_timesteps"):
                continue
            s, t = float(row["time/total_timesteps"]), float(row["time/time_elapsed"])
            if s >= steps:
                share = (steps - before[0]) / max(s - before[0], 1.0)
                return offset + (before[1] + share * (t - before[1])) / 60.0
            before = (s, t)
    return offset


def grade(model: str, decodes: list[str], out: Path, trusted: bool) -> list[dict]:
    import torch

    from rf_sb3 import Planner

    torch.set_num_threads(1)
    planner = Planner.load(model, trusted=trusted, env_kwargs=None)
    rows = []
    for n in SIZES:
        missions = validation_missions(n, COUNTS[n])
        best = reference(n, COUNTS[n], out)
        for name in decodes:
            load = os.getloadavg()[0]
            t0 = time.perf_counter()
            costs = np.array([p.cost for p in planner.plan(missions, **DECODES[name])])
            per = (time.perf_counter() - t0) / len(missions)
            rows.append(
                {
                    "n": n,
                    "decode": name,
                    "gap_pct": float(100 * (costs / best - 1).mean()),
                    "ms_per_mission": 1000 * per,
                    "load1": (load + os.getloadavg()[0]) / 2,
                }
            )
            print(f"  n={n} {name}: {rows[-1]['gap_pct']:.2f} %", flush=True)
    return rows


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n_lines = len({(r["run"], r["decode"]) for r in rows})
    runs = sorted({r["run"] for r in rows})
    colors = {run: plt.get_cmap("tab10" if len(runs) <= 10 else "tab20")(i) for i, run in enumerate(runs)}
    styles = {"greedy": "o-", "symmetry4": "s--", "clusters_redecode": "^:", "local_view": "D-."}
    fig, axes = plt.subplots(1, len(SIZES), figsize=(4.2 * len(SIZES), 3.8 + 0.12 * n_lines))
    for ax, n in zip(axes, SIZES):
        keys = sorted({(r["run"], r["decode"]) for r in rows if int(r["n"]) == n})
        for run, decode in keys:
            pts = sorted(
                (float(r["cpu_minutes"]), float(r["gap_pct"]))
                for r in rows
                if int(r["n"]) == n and r["run"] == run and r["decode"] == decode
            )
            ax.plot([p[0] for p in pts], [p[1] for p in pts], styles.get(decode, "o-"), color=colors[run],
                    label=f"{run} {decode}")  # fmt: skip
        ax.set_title(f"validation n = {n}")
        ax.set_xlabel("training CPU-minutes")
        ax.set_ylabel("mean gap to best known, %")
        ax.grid(alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=2, fontsize=7, frameon=False)
    fig.tight_layout(rect=(0, 0.03 * n_lines / 2 + 0.03, 1, 1))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--run", action="append", required=True, help="LABEL=GLOB of model files (no '=' in LABEL)"
    )
    parser.add_argument("--decodes", default="greedy", help=f"comma-separated, of {sorted(DECODES)}")
    parser.add_argument("--cpu-minutes-offset", type=float, default=0.0)
    parser.add_argument("--trust-checkpoint", action="store_true", help="the checkpoints are your own runs")
    parser.add_argument("--out", default="results/size_study")
    parser.add_argument("--no-docs", action="store_true")
    args = parser.parse_args()
    decodes = args.decodes.split(",")
    unknown = [d for d in decodes if d not in DECODES]
    if unknown:
        parser.error(f"unknown decodes {unknown}; choose from {sorted(DECODES)}")
    out = Path(args.out)
    csv_path = out / "size_study.csv"
    rows: list[dict] = []
    if csv_path.exists():  # resume: files already graded are kept
        with csv_path.open() as f:
            rows = list(csv.DictReader(f))
    done = {(r["run"], r["file"], r["decode"]) for r in rows}
    for spec in args.run:
        label, _, pattern = spec.partition("=")
        if not label or not pattern:
            parser.error(f"--run {spec!r}: expected LABEL=GLOB (the label without '=')")
        files = sorted(glob.glob(pattern), key=os.path.getmtime) or [pattern]  # a shipped name
        for file in files:
            todo = [d for d in decodes if (label, file, d) not in done]  # resume: only what is missing
            if not todo:
                continue
            print(f"{label}: {file}", flush=True)
            minutes = cpu_minutes(Path(file), args.cpu_minutes_offset) if Path(file).exists() else 0.0
            for r in grade(file, todo, out, args.trust_checkpoint):
                rows.append({"run": label, "file": file, "cpu_minutes": round(minutes, 1), **r})
            out.mkdir(parents=True, exist_ok=True)
            with csv_path.open("w", newline="") as f:
                w = csv.DictWriter(f, fieldnames=list(rows[0]))
                w.writeheader()
                w.writerows(rows)
    plot(rows, out / "size_study.png")
    if not args.no_docs:
        (ROOT / "docs" / "size_study.csv").write_text(csv_path.read_text())
        plot(rows, ROOT / "docs" / "img" / "size_study.png")


if __name__ == "__main__":
    main()
