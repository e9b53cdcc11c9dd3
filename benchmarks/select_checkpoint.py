"""Choose a checkpoint on a validation set that no evaluation table uses (run by hand).

    python benchmarks/select_checkpoint.py runs/a.zip runs/b.zip --out results/selection.md

Validation missions: ``envs.make_missions(regime, n, count, seed)`` with ``--seed`` (default 5020;
the fixed evaluation sets use seeds 3000 + index and training draws come from the algorithms' own
seeded streams, so none of them is these missions). Every checkpoint plans them with the
``rf_sb3.Planner`` three ways — greedy, greedy + exact modes (``refine="mode_dp"``), the 8
symmetries each refined with exact modes — and the gap is ``cost / reference − 1`` per mission
against ``--reference`` (default ``local_search``), averaged. The rule: the lowest mean gap of
``--rule`` (default the symmetry + mode_dp decode, what ``rf-sb3 plan`` uses), among the
checkpoints that meet every ``--cap DECODE:PERCENT`` (e.g. ``--rule greedy+mode_dp --cap
symmetry+mode_dp:0.5``: the best greedy order among those whose symmetry decode meets its target);
when none meets the caps, the table says so and the rule picks among all. Writes a markdown table
with the load average to ``--out`` and prints it.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

DECODES = {
    "greedy": {"decode": "greedy"},
    "greedy+mode_dp": {"decode": "greedy", "refine": "mode_dp"},
    "symmetry+mode_dp": {"decode": "symmetry", "refine": "mode_dp"},
}


def _cap(text: str) -> tuple[str, float]:
    """``"symmetry+mode_dp:0.5"`` → ``("symmetry+mode_dp", 0.5)`` (a decode of :data:`DECODES`, percent)."""
    decode, sep, value = text.rpartition(":")
    if not sep or decode not in DECODES:
        raise argparse.ArgumentTypeError(
            f"--cap {text!r}: expected DECODE:PERCENT with DECODE one of {sorted(DECODES)}"
        )
    try:
        return decode, float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--cap {text!r}: {value!r} is not a number") from None


def main(argv: list[str] | None = None) -> int:
    import torch as th

    import envs
    from rf_sb3 import Planner
    from rf_sb3.solvers import solve

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("checkpoints", nargs="+", type=Path)
    p.add_argument("--regime", default="paper")
    p.add_argument("--n", type=int, default=20)
    p.add_argument("--count", type=int, default=256)
    p.add_argument("--seed", type=int, default=5020)
    p.add_argument("--reference", default="local_search")
    p.add_argument("--rule", default="symmetry+mode_dp", choices=sorted(DECODES))
    p.add_argument("--cap", action="append", default=[], metavar="DECODE:PERCENT", type=_cap)
    p.add_argument("--out", type=Path, default=Path("results/selection.md"))
    args = p.parse_args(argv)
    th.set_num_threads(1)
    for path in args.checkpoints:
        if not path.is_file():
            raise SystemExit(f"select_checkpoint: {path} does not exist")
    missions = envs.make_missions(args.regime, args.n, args.count, seed=args.seed)
    load0 = os.getloadavg()[0]
    ref = np.array([solve(m, args.reference, seed=0).cost for m in missions])
    rows, gaps = [], {}
    for path in args.checkpoints:
        planner = Planner.load(path, trusted=True)  # checkpoints of your own runs (docs/security.md)
        for label, opts in DECODES.items():
            t0 = time.perf_counter()
            plans = planner.plan(missions, **opts)
            ms = (time.perf_counter() - t0) / len(missions) * 1e3
            gap = np.array([pl.cost for pl in plans]) / ref - 1.0
            gaps[(path, label)] = float(gap.mean())
            rows.append(
                f"| `{path.name}` | {label} | {100 * gap.mean():.2f} % | {100 * gap.max():.2f} % | {ms:.1f} |"
            )
    capped = [q for q in args.checkpoints if all(gaps[(q, d)] <= pct / 100 for d, pct in args.cap)]
    caps = ", ".join(f"{d} ≤ {pct:g} %" for d, pct in args.cap)
    best = min(capped or args.checkpoints, key=lambda q: gaps[(q, args.rule)])
    among = f" among those with {caps}" if capped and caps else ""
    none_met = f"No checkpoint meets {caps}; chosen among all. " if caps and not capped else ""
    load1 = os.getloadavg()[0]
    text = "\n".join(
        [
            f"Validation: {args.count} `{args.regime}` missions, n = {args.n}, seed {args.seed}; gap to "
            f"`{args.reference}`; batched planning, ms per mission; 1 torch thread; load {load0:.1f} → {load1:.1f}.",
            "",
            "| checkpoint | decode | mean gap | worst gap | ms / mission |",
            "|---|---|---:|---:|---:|",
            *rows,
            "",
            f"{none_met}Chosen by the lowest mean {args.rule} gap{among}: `{best.name}` "
            f"({100 * gaps[(best, args.rule)]:.2f} %).",
        ]
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
