"""``rf-sb3 data``: seeded mission datasets (``make``), the fixed evaluation sets (``eval``), ``info``."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``data`` sub-subcommands."""
    sub = parser.add_subparsers(dest="data_command", metavar="ACTION", required=True)
    make = sub.add_parser("make", help="generate one seeded dataset file (.npz)")
    make.add_argument("--regime", required=True, help="paper, large, dense or polygons")
    make.add_argument("--n", type=int, required=True, help="areas per mission")
    make.add_argument("--count", type=int, required=True, help="number of missions")
    make.add_argument("--seed", type=int, required=True, help="generator seed (same seed, same file)")
    make.add_argument("--sweep-width", type=float, default=0.01, help="sensor footprint w")
    make.add_argument("--out", required=True, help="output .npz (written atomically)")
    ev = sub.add_parser("eval", help="regenerate the fixed evaluation sets of docs/results.md")
    ev.add_argument("--dir", default="data", help="output directory (one <name>.npz per set)")
    ev.add_argument("--names", default=None, help="comma-separated set names (default: all)")
    ev.add_argument("--list", action="store_true", help="only list the sets")
    info = sub.add_parser("info", help="describe a dataset file")
    info.add_argument("path")


def _make(args: argparse.Namespace) -> int:
    import envs

    out = Path(args.out)
    if out.suffix != ".npz":
        raise ValueError(f"--out must end in .npz, got {str(out)!r}")
    if not out.parent.exists():
        raise ValueError(f"--out directory {str(out.parent)!r} does not exist")
    missions = envs.make_missions(
        args.regime, args.n, args.count, seed=args.seed, sweep_width=args.sweep_width
    )
    if not missions:
        raise ValueError("--count must be at least 1 to write a dataset")
    envs.save_missions(out, missions)
    print(f"wrote {out}: {len(missions)} missions, regime {args.regime}, n={args.n}, seed={args.seed}")
    return 0


def _eval(args: argparse.Namespace) -> int:
    import envs
    from rf_sb3.benchmarking.datasets import EVAL_SETS, eval_set

    sets = EVAL_SETS if args.names is None else tuple(eval_set(x.strip()) for x in args.names.split(","))
    if args.list:
        print("name regime n count seed")
        for s in sets:
            print(s.name, s.regime, s.n, s.count, s.seed)
        return 0
    d = Path(args.dir)
    d.mkdir(parents=True, exist_ok=True)
    for s in sets:
        envs.save_missions(d / f"{s.name}.npz", s.missions())
        print(f"wrote {d / (s.name + '.npz')}: {s.count} missions, regime {s.regime}, n={s.n}, seed={s.seed}")
    return 0


def _info(args: argparse.Namespace) -> int:
    import numpy as np

    import envs

    missions = envs.load_missions(args.path)
    ns = np.array([m.n_areas for m in missions])
    print(f"{args.path}: {len(missions)} missions, n_areas {ns.min()}..{ns.max()}, K={missions[0].n_corners}")
    return 0


def run(args: argparse.Namespace) -> int:
    """Dispatch ``data make`` / ``data eval`` / ``data info``."""
    return {"make": _make, "eval": _eval, "info": _info}[args.data_command](args)
