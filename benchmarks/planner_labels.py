"""Imitation labels from a trained model's own best plans (self-improvement; run by hand).

    python benchmarks/planner_labels.py --model paper --chunks 40 --first-chunk 0 --out labels/a.npz
    python benchmarks/planner_labels.py --merge labels/self.npz labels/a.npz labels/b.npz

Each chunk ``c`` draws ``--chunk-size`` missions with ``envs.generators.make_corners(regime, n,
size, default_rng([--seed, c]))`` (the label stream of ``Imitation``'s solver labels, with its own
seed: default 9100, apart from the validation seeds 5020/5220 and the evaluation sets' 3000 + i),
plans them with ``Planner.plan(decode=--decode, starts=--starts, refine="mode_dp")`` and keeps the
plan, rotated so that it starts at the area the model's greedy rollout visits first (a closed tour
costs the same from any start; with ``Imitation(rotate=False)`` the first decision taught is the
one the model already makes, and the rest of the tour is its best plan from there). The file is
rewritten atomically after every chunk, so an interrupted run leaves the chunks done so far.
``--merge OUT IN...`` concatenates label files of the same regime. Labels in the same format as
``rf-sb3 train --algo imitation``'s solver labels (``Imitation(label_file=...)``).

Self-improvement of neural routing policies by imitating their own best sampled or multi-start
solutions: e.g. Pirnay & Grimm 2024 ("Self-Improvement for Neural Combinatorial Optimization"),
Luo et al. 2024 (SIL).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np


def _rotate_to(plan, first: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``plan``'s order, entries and patterns started at area ``first`` (a closed tour)."""
    shift = int(np.flatnonzero(plan.order == first)[0])
    roll = lambda a: np.roll(np.asarray(a, dtype=np.int64), -shift)  # noqa: E731
    return roll(plan.order), roll(plan.corners), roll(plan.patterns)


def make_labels(args: argparse.Namespace) -> int:
    import torch as th

    from envs import Mission
    from envs.generators import make_corners
    from rf_sb3 import Planner
    from rf_sb3.algos.label_file import LabelBatch, save_labels

    th.set_num_threads(args.threads)
    planner = Planner.load(args.model)
    if not planner.backend.solved_heads:
        raise SystemExit("--model: the labels rotate plans freely, which needs a model with solved heads")
    batches: list[LabelBatch] = []
    t0 = time.time()
    for c in range(args.first_chunk, args.first_chunk + args.chunks):
        corners = np.asarray(
            make_corners(args.regime, args.n, args.chunk_size, np.random.default_rng([args.seed, c])),
            dtype=np.float64,
        )
        missions = [Mission(x, sweep_width=args.sweep_width, validate=False) for x in corners]
        greedy = planner.plan(missions)
        best = planner.plan(missions, decode=args.decode, starts=args.starts, refine="mode_dp")
        rows = [_rotate_to(p, int(g.order[0])) for p, g in zip(best, greedy)]
        batches.append(
            LabelBatch(
                corners,
                np.stack([r[0] for r in rows]),
                np.stack([r[1] for r in rows]),
                np.stack([r[2] for r in rows]),
                np.array([p.cost for p in best]),
            )
        )
        save_labels(args.out, LabelBatch.concat(batches), args.sweep_width, planner.cost_model)
        done = len(batches) * args.chunk_size
        gain = np.mean([g.cost / p.cost - 1 for g, p in zip(greedy, best)]) * 100
        print(
            f"chunk {c}: {done} labels, {(time.time() - t0) / done * 1e3:.1f} ms/label, greedy is "
            f"{gain:.2f} % above the label on average, load {os.getloadavg()[0]:.2f}",
            flush=True,
        )
    return 0


def merge(out: str, inputs: list[str]) -> int:
    from rf_sb3.algos.label_file import LabelBatch, load_labels, save_labels

    loaded = [load_labels(p) for p in inputs]
    if len({(s, c) for _, s, c in loaded}) != 1:
        raise SystemExit("--merge: the files differ in sweep width or cost model")
    labels = LabelBatch.concat([b for b, _, _ in loaded])
    save_labels(out, labels, loaded[0][1], loaded[0][2])
    print(f"{out}: {len(labels)} labels from {len(inputs)} files")
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--model", default="paper", help="shipped model name or model zip (solved heads)")
    p.add_argument("--regime", default="paper")
    p.add_argument("--n", type=int, default=20)
    p.add_argument("--seed", type=int, default=9100)
    p.add_argument("--sweep-width", type=float, default=0.01, help="as the env's and make_missions' default")
    p.add_argument("--chunks", type=int, default=10)
    p.add_argument("--first-chunk", type=int, default=0)
    p.add_argument("--chunk-size", type=int, default=1024)
    p.add_argument("--decode", default="symmetry", choices=["greedy", "symmetry"])
    p.add_argument("--starts", type=int, default=4)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--out", type=Path)
    p.add_argument("--merge", nargs="+", metavar=("OUT", "IN"), help="concatenate label files")
    args = p.parse_args(argv)
    if args.merge:
        if len(args.merge) < 2:
            p.error("--merge OUT IN [IN ...]")
        return merge(args.merge[0], args.merge[1:])
    if args.out is None:
        p.error("--out is required")
    return make_labels(args)


if __name__ == "__main__":
    sys.exit(main())
