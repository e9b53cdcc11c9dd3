"""Expert labels for imitation learning: missions solved by a learning-free solver.

A label batch is ``B`` missions of one size with one expert plan each, as arrays
(:class:`LabelBatch`). Two label sources hand out batches one after another, each batch a pure
function of ``(seed, position)``, so a source restarted at a saved position continues exactly
where it stopped:

* :class:`SolverLabels` draws missions of a regime and solves them (``two_stage`` by default,
  or ``local_search``, any name of ``rf_sb3.solvers.SOLVERS``); with ``n_workers > 0`` the
  batches are solved ahead in background processes (a bounded number in flight), so on a small
  machine solving overlaps training. Inline and background sources give the same batches.
* :class:`FileLabels` reads a label file (:func:`save_labels`: an ``.npz`` of missions and plans
  as arrays) and deals its rows out in a fresh seeded permutation every pass.

Write a label file from the command line (here 30,000 ``two_stage`` labels solved by two
background processes)::

    python -m rf_sb3.algos.labels --out labels.npz --count 30000 --n-areas 20 --workers 2
"""

from __future__ import annotations

from pathlib import Path

from rf_sb3.algos.label_file import LABEL_KEYS, LabelBatch, load_labels, save_labels
from rf_sb3.algos.label_sources import (
    FileLabels,
    LabelSource,
    SolverLabels,
    SolveSpec,
    check_solver,
    generate_labels,
    solve_batch,
)


def main(argv: list[str] | None = None) -> int:
    """Command line: solve fresh missions and write a label file (see the module docstring)."""
    import argparse

    parser = argparse.ArgumentParser(description="Write an imitation label file (missions + solver plans).")
    parser.add_argument("--out", type=Path, required=True, help="label file to write (.npz)")
    parser.add_argument("--count", type=int, required=True, help="labelled missions")
    parser.add_argument("--solver", default="two_stage")
    parser.add_argument("--regime", default="paper")
    parser.add_argument("--n-areas", type=int, default=20)
    parser.add_argument("--sweep-width", type=float, default=0.01)
    parser.add_argument("--cost-model", default="transit")
    parser.add_argument("--batch", type=int, default=128, help="missions per solved batch")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=1, help="background processes (0: inline)")
    args = parser.parse_args(argv)
    source = SolverLabels(
        args.solver,
        regime=args.regime,
        n_areas=args.n_areas,
        sweep_width=args.sweep_width,
        cost_model=args.cost_model,
        batch_size=args.batch,
        seed=args.seed,
        n_workers=args.workers,
    )
    labels = generate_labels(source, args.count)
    save_labels(args.out, labels, args.sweep_width, args.cost_model)
    print(f"wrote {len(labels)} {args.solver} labels (mean cost {labels.costs.mean():.4f}) to {args.out}")
    return 0


__all__ = [
    "LABEL_KEYS",
    "FileLabels",
    "LabelBatch",
    "LabelSource",
    "SolveSpec",
    "SolverLabels",
    "check_solver",
    "generate_labels",
    "load_labels",
    "save_labels",
    "solve_batch",
]


if __name__ == "__main__":
    raise SystemExit(main())
