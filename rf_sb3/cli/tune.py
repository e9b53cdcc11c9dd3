"""``rf-sb3 tune``: Optuna search of REINFORCE or MaskablePPO hyper-parameters (the ``tuning`` package).

``tuning`` sits on top of ``rf_sb3``, so it is imported only inside :func:`run`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from rf_sb3.cli.train import add_override_arguments
from rf_sb3.train_config import parse_overrides


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--algo", default="reinforce", help="reinforce or ppo_mask")
    parser.add_argument("--n-trials", type=int, default=20, help="trials to run in this call")
    parser.add_argument("--timeout", type=float, default=None, help="seconds after which no new trial starts")
    parser.add_argument(
        "-n", "--n-timesteps", type=int, default=200_000, help="env steps of training per trial"
    )
    add_override_arguments(
        parser,
        "fixed hyper-parameters, deep-merged over --conf as in rf-sb3 train (they pin the search dimensions they name)",
    )
    parser.add_argument(
        "--conf", type=Path, default=None, help="base YAML config (default zoo_configs/<algo>.yml)"
    )
    parser.add_argument(
        "--study-name", default=None, help="study name and output file stem (default rf_<algo>)"
    )
    parser.add_argument(
        "--storage",
        default=None,
        help="where the study is kept (resumable, shared by workers): a database URL "
        "(sqlite:///tune.db, postgresql://user@host/db) or a journal file (journal:PATH or PATH.log)",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=1,
        help="worker processes on the study (> 1 needs --storage; --n-trials is shared between them)",
    )
    parser.add_argument(
        "--heartbeat-interval", type=int, default=30, help="seconds between a running trial's heartbeats"
    )
    parser.add_argument(
        "--grace-period",
        type=int,
        default=120,
        help="seconds without a heartbeat after which a trial (its worker died) is failed and retried",
    )
    parser.add_argument(
        "--max-retry", type=int, default=2, help="retries of a trial whose worker died (-1: no limit)"
    )
    parser.add_argument("--sampler", default="tpe", help="tpe or random")
    parser.add_argument("--pruner", default="median", help="median, halving or none")
    parser.add_argument("--n-evaluations", type=int, default=5, help="validation reports per trial")
    parser.add_argument("--n-val", type=int, default=128, help="validation missions")
    parser.add_argument("--val-seed", type=int, default=None, help="seed of the validation missions")
    parser.add_argument(
        "--reference",
        default="local_search",
        help="solver of the gap the study minimizes ('none': minimize the mean cost)",
    )
    parser.add_argument(
        "--seed",
        type=int,
        default=0,
        help="seed of every trial's model; the samplers' seeds are derived from it per worker and call",
    )
    parser.add_argument("--device", default="auto")
    parser.add_argument("--out", type=Path, default=Path("tuning_results"), help="output folder")
    parser.add_argument(
        "-v", "--verbose", type=int, default=1, help="0 quiet, 1 one line per trial, 2 also the training logs"
    )


def run(args: argparse.Namespace) -> int:
    import signal
    import sys

    import optuna

    from tuning.reports import markdown_table
    from tuning.study import run_study

    optuna.logging.set_verbosity(optuna.logging.INFO if args.verbose else optuna.logging.WARNING)
    try:
        result = _run_study(args, run_study)
    except KeyboardInterrupt as exc:
        print(f"rf-sb3 tune: {exc or 'interrupted'}; the running trials are marked failed", file=sys.stderr)
        return 128 + (signal.SIGTERM if "SIGTERM" in str(exc) else signal.SIGINT)
    counts = ", ".join(f"{n} {state.lower()}" for state, n in sorted(result.counts().items()))
    print(f"study {result.study.study_name!r}: {counts}; trials in {result.csv_path}")
    if result.best_trial is None:
        print("no trial completed: no YAML written")
        return 1
    print(markdown_table(result.study.trials, top=5))
    best = result.best_trial
    print(f"best: trial {best.number}, {result.metric} = {best.value:.6g}; config in {result.yaml_path}")
    print(f"train it: rf-sb3 train --algo {args.algo} --conf {result.yaml_path} -n <env steps>")
    return 0


def _run_study(args: argparse.Namespace, run_study):
    return run_study(
        args.algo,
        n_trials=args.n_trials,
        timeout=args.timeout,
        n_timesteps=args.n_timesteps,
        storage=args.storage,
        study_name=args.study_name,
        sampler=args.sampler,
        pruner=args.pruner,
        seed=args.seed,
        env_kwargs=parse_overrides(args.env_kwargs),
        out_dir=args.out,
        conf=args.conf,
        params=parse_overrides(args.params),
        n_evaluations=args.n_evaluations,
        n_val=args.n_val,
        val_seed=args.val_seed,
        reference=None if args.reference.lower() == "none" else args.reference,
        device=args.device,
        verbose=max(0, args.verbose - 1),
        workers=args.workers,
        heartbeat_interval=args.heartbeat_interval,
        grace_period=args.grace_period,
        max_retry=None if args.max_retry < 0 else args.max_retry,
    )
