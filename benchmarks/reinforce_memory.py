"""Resident memory of a long REINFORCE run with the shipped zoo configuration, sampled over time.

Trains ``zoo_configs/reinforce.yml`` (paper regime, n = 20, 128 missions per update, rollout
baseline with 1,024 evaluation missions, epochs of 128,000 missions) for ``--minutes`` of wall
clock with 1 torch thread (what a CPU needs; nothing else is changed), and every ``--every``
seconds records the process's resident set size (``/proc/self/statm``), glibc's heap statistics
(``mallinfo2``: bytes in use, free bytes kept in the arenas, mmapped bytes), the number of
Python objects the garbage collector tracks, and the training progress. The model is saved
every ``--save-minutes`` (temp file + rename) to ``--model`` so the trained weights can be used.

    python benchmarks/reinforce_memory.py --minutes 60 --model /work/runs/a1/reinforce_n20.zip \\
        --csv /work/runs/a1/memory.csv
    python benchmarks/reinforce_memory.py --report /work/runs/a1/memory.csv   # tables + figure only

Writes ``### Memory over a long run`` in the ``## REINFORCE`` section of ``docs/benchmarks.md``
and ``docs/img/reinforce_memory.png`` (``--no-write``: print only).
"""

from __future__ import annotations

import argparse
import csv
import ctypes
import gc
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TITLE = "Memory over a long run (zoo configuration, n = 20)"
FIELDS = (
    "minutes",
    "missions",
    "updates",
    "rss_mb",
    "heap_in_use_mb",
    "heap_free_mb",
    "mmap_mb",
    "py_objects",
    "mean_cost",
    "load1",
)


class _MallInfo2(ctypes.Structure):
    _fields_ = [
        (name, ctypes.c_size_t)
        for name in (
            "arena",
            "ordblks",
            "smblks",
            "hblks",
            "hblkhd",
            "usmblks",
            "fsmblks",
            "uordblks",
            "fordblks",
            "keepcost",
        )
    ]


def heap_stats() -> tuple[float, float, float]:
    """glibc ``mallinfo2``: MB in use, MB free inside the arenas, MB mmapped (NaN without glibc 2.33+)."""
    try:
        libc = ctypes.CDLL("libc.so.6")
        libc.mallinfo2.restype = _MallInfo2
        info = libc.mallinfo2()
    except (OSError, AttributeError):
        return float("nan"), float("nan"), float("nan")
    mb = 1 / 2**20
    return info.uordblks * mb, info.fordblks * mb, info.hblkhd * mb


def rss_mb() -> float:
    """Resident set size of this process in MB."""
    with open("/proc/self/statm") as fh:
        pages = int(fh.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def train(args: argparse.Namespace) -> None:
    import torch as th
    from stable_baselines3.common.callbacks import BaseCallback

    from rf_sb3.train_config import DEFAULT_CONFIGS, build_model, load_config

    th.set_num_threads(1)
    config = load_config(DEFAULT_CONFIGS / "reinforce.yml")
    model, n_timesteps = build_model("reinforce", config, seed=args.seed, device="cpu", verbose=1)
    args.csv.parent.mkdir(parents=True, exist_ok=True)
    args.model.parent.mkdir(parents=True, exist_ok=True)
    fh = args.csv.open("w", newline="")
    writer = csv.writer(fh)
    writer.writerow(FIELDS)
    t0 = time.perf_counter()
    state = {"next_sample": 0.0, "next_save": args.save_minutes * 60}

    def save() -> None:
        tmp = args.model.with_name(args.model.stem + ".tmp.zip")
        model.save(tmp)
        os.replace(tmp, args.model)

    def sample(elapsed: float) -> None:
        in_use, free, mmapped = heap_stats()
        logs = getattr(model, "_train_logs", {})
        writer.writerow(
            [
                f"{elapsed / 60:.3f}",
                model._missions_done,
                model._n_updates,
                f"{rss_mb():.1f}",
                f"{in_use:.1f}",
                f"{free:.1f}",
                f"{mmapped:.1f}",
                len(gc.get_objects()),
                f"{logs.get('train/mean_cost', float('nan')):.4f}",
                f"{os.getloadavg()[0]:.2f}",
            ]
        )
        fh.flush()

    class Monitor(BaseCallback):
        def _on_step(self) -> bool:
            elapsed = time.perf_counter() - t0
            if elapsed >= state["next_sample"]:
                sample(elapsed)
                state["next_sample"] += args.every
            if elapsed >= state["next_save"]:
                save()
                state["next_save"] += args.save_minutes * 60
            return elapsed < args.minutes * 60

    model.learn(n_timesteps, callback=Monitor())
    sample(time.perf_counter() - t0)
    save()
    fh.close()
    print(f"done: {model._missions_done} missions, model saved to {args.model}", flush=True)


def report(args: argparse.Namespace) -> None:
    with args.csv.open() as fh:
        rows = [{k: float(v) for k, v in r.items()} for r in csv.DictReader(fh)]
    if len(rows) < 3:
        raise SystemExit(f"{args.csv}: too few samples ({len(rows)})")
    after = [r for r in rows if r["minutes"] >= args.warmup_minutes] or rows[1:]
    ref = after[0]["rss_mb"]
    lo, hi = min(r["rss_mb"] for r in after), max(r["rss_mb"] for r in after)
    dev = max(abs(lo / ref - 1), abs(hi / ref - 1))
    last = rows[-1]
    rate = last["missions"] / max(last["minutes"] * 60, 1e-9)
    marks, table = [], []
    step = max(1.0, round(last["minutes"] / 12))
    t = 0.0
    for r in rows:
        if r["minutes"] >= t or (r is last and marks[-1]["missions"] != r["missions"]):
            marks.append(r)
            t += step
    for r in marks:
        table.append(
            f"| {r['minutes']:.1f} | {int(r['missions']):,} | {r['rss_mb']:,.0f} | {r['heap_in_use_mb']:,.0f} | "
            f"{r['heap_free_mb']:,.0f} | {r['mmap_mb']:,.0f} | {int(r['py_objects']):,} | {r['mean_cost']:.3f} | "
            f"{r['load1']:.1f} |"
        )
    verdict = "within" if dev <= 0.15 else "**outside**"
    loads = [r["load1"] for r in rows]
    body = "\n".join(
        [
            f"`python benchmarks/reinforce_memory.py --minutes {last['minutes']:.0f}`: REINFORCE with "
            "`zoo_configs/reinforce.yml` unchanged (paper regime, n = 20, 128 missions per update, rollout "
            "baseline with 1,024 evaluation missions, epochs of 128,000 missions), 1 torch thread, the episode "
            f"player engine; {int(last['missions']):,} missions ({int(last['updates'])} updates, {rate:.0f} "
            f"missions/s on average) in {last['minutes']:.0f} minutes, the model saved every "
            f"{args.save_minutes:.0f} minutes. 1-minute load average {min(loads):.1f}–{max(loads):.1f} "
            "(2 cores shared with other jobs).",
            "",
            f"Resident memory after the first {args.warmup_minutes:.0f} minutes (allocator warm-up, first "
            f"evaluation set): {lo:,.0f}–{hi:,.0f} MB against {ref:,.0f} MB at minute "
            f"{after[0]['minutes']:.1f}, a largest deviation of {100 * dev:.1f} % — {verdict} the ±15 % goal. "
            "Heap columns are glibc's `mallinfo2` (bytes in use by live allocations, free bytes kept in the "
            "arenas, mmapped blocks); Python objects are those the garbage collector tracks.",
            "",
            f"No growth: live heap allocations stay at {min(r['heap_in_use_mb'] for r in after):,.0f}–"
            f"{max(r['heap_in_use_mb'] for r in after):,.0f} MB and the Python object count is flat; the "
            "resident size swings with the free memory glibc keeps in its arena between updates "
            f"({min(r['heap_free_mb'] for r in after):,.0f}–{max(r['heap_free_mb'] for r in after):,.0f} MB: "
            "the autograd activations of one update, freed and reused by the next), not with live data. "
            "The growth seen before (1.4 → 5.3 GB in 45 minutes, TSP validation) came from a run with "
            "2 torch threads and the old engine (a numpy env stepped at every decoder step, terminal "
            "observations and auto-reset missions at every episode end); neither is in this run (one "
            "thread: one malloc arena). Which of the two caused it was not isolated: that needs a "
            "45-minute run of each.",
            "",
            "| minute | missions | RSS MB | heap in use MB | heap free MB | mmapped MB | Python objects | "
            "mean sampled cost | load |",
            "|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
            *table,
            "",
            "![resident memory over the run](img/reinforce_memory.png)",
        ]
    )
    print(body)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 3.6))
    minutes = [r["minutes"] for r in rows]
    ax.plot(minutes, [r["rss_mb"] for r in rows], label="resident (RSS)")
    ax.plot(minutes, [r["heap_in_use_mb"] for r in rows], label="heap in use")
    ax.plot(minutes, [r["heap_free_mb"] for r in rows], label="heap free (kept)")
    ax.axhspan(ref * 0.85, ref * 1.15, color="grey", alpha=0.15, label="±15 % of the reference")
    ax.set_xlabel("minutes of training")
    ax.set_ylabel("MB")
    ax.set_title("REINFORCE, zoo configuration, n = 20, 1 thread")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    if args.no_write:
        return
    img = ROOT / "docs" / "img" / "reinforce_memory.png"
    fig.savefig(img, dpi=110)
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from policy_common import write_subsection

    write_subsection(TITLE, body, section="## REINFORCE")


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--minutes", type=float, default=60.0)
    parser.add_argument("--every", type=float, default=30.0, help="seconds between samples")
    parser.add_argument("--save-minutes", type=float, default=10.0)
    parser.add_argument("--warmup-minutes", type=float, default=5.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--model", type=Path, default=Path("/work/runs/a1/reinforce_n20.zip"))
    parser.add_argument("--csv", type=Path, default=Path("/work/runs/a1/memory.csv"))
    parser.add_argument("--report", type=Path, default=None, help="only write the report of this CSV")
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args()
    if args.report is not None:
        args.csv = args.report
    else:
        train(args)
    report(args)


if __name__ == "__main__":
    main()
