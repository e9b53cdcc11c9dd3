"""``rf-sb3 train``: train RouteFormer with REINFORCE or MaskablePPO from an rl-zoo style YAML config.

Long runs are safe: checkpoints are written atomically (``--checkpoint-freq`` updates,
``--checkpoint-minutes``), SIGTERM and SIGINT save a final checkpoint and exit, ``--resume PATH``
or ``--resume latest`` continues a run, ``--max-minutes`` bounds its wall-clock time. See
``docs/training.md``.
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import signal
import sys
from pathlib import Path

from rf_sb3.train_config import (
    ALGORITHMS,
    build_model,
    deep_merge,
    load_config,
    parse_overrides,
    steps_per_update,
)

#: exit status after a signal stopped training (the shell convention 128 + signal number)
SIGNAL_EXIT = 128
#: checkpoints kept by default (a 20-area REINFORCE checkpoint is about 7 MB)
KEEP_CHECKPOINTS = 5


def add_override_arguments(parser: argparse.ArgumentParser, params_help: str) -> None:
    """Add ``--env-kwargs`` and ``--params`` (``KEY:VALUE`` lists, read by
    :func:`~rf_sb3.train_config.parse_overrides`), shared by ``rf-sb3 train`` and ``rf-sb3 tune``.

    :param parser: the sub-command's parser
    :param params_help: the ``--params`` help text (what the overrides do in that command)
    """
    parser.add_argument(
        "--env-kwargs", nargs="*", default=[], metavar="KEY:VALUE", help="env keyword arguments"
    )
    parser.add_argument("--params", nargs="*", default=[], metavar="KEY:VALUE", help=params_help)


def _config_steps() -> str:
    """The shipped configs' ``n_timesteps``, for ``--help`` (``reinforce: 256,000,000, ...``)."""
    from rf_sb3.train_config import DEFAULT_CONFIGS, load_config

    out = []
    for name in ("reinforce", "ppo_mask", "imitation"):
        try:
            steps = int(float(load_config(DEFAULT_CONFIGS / f"{name}.yml").get("n_timesteps", 0)))
        except (OSError, ValueError):
            continue
        out.append(f"{name}: {steps:,}".replace("%", "%%"))
    return ", ".join(out) or "see the YAML"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--algo", default="reinforce", help=f"one of {sorted(ALGORITHMS)} or a dotted class path"
    )
    parser.add_argument(
        "--conf", type=Path, default=None, help="YAML config (default zoo_configs/<algo>.yml)"
    )
    add_override_arguments(
        parser,
        "override hyper-parameters (deep merge: 'policy_kwargs:{embed_dim: 64}' keeps the other policy_kwargs)",
    )
    parser.add_argument(
        "-n",
        "--n-timesteps",
        type=int,
        default=None,
        help="total env steps (area decisions), rounded up to whole updates; with --resume the run's total "
        f"(default: the config's n_timesteps, {_config_steps()})",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the model and the missions")
    parser.add_argument("--device", default="auto", help="torch device: auto (CUDA when present), cpu, cuda")
    parser.add_argument("--out", type=Path, default=Path("models/routeformer.zip"), help="model zip to write")
    parser.add_argument(
        "--log-dir", type=Path, default=None, help="stdout/csv logs, and checkpoints in <log-dir>/checkpoints"
    )
    parser.add_argument(
        "--checkpoint-freq",
        type=int,
        default=0,
        help="updates between checkpoints (0: none; needs --log-dir)",
    )
    parser.add_argument(
        "--checkpoint-minutes",
        type=float,
        default=0.0,
        help="minutes between checkpoints (0: none; needs --log-dir)",
    )
    parser.add_argument(
        "--keep-checkpoints",
        type=int,
        default=KEEP_CHECKPOINTS,
        metavar="K",
        help="keep only the newest K checkpoints of this run's name in the checkpoint folder, older "
        f"calls' included (default {KEEP_CHECKPOINTS}; 0: keep all)",
    )
    parser.add_argument(
        "--resume",
        default=None,
        metavar="PATH|latest",
        help="continue from a saved model or checkpoint; 'latest': the newest readable checkpoint",
    )
    parser.add_argument(
        "--max-minutes", type=float, default=None, help="wall-clock budget of this call (default: none)"
    )
    parser.add_argument("--progress", action="store_true", help="show SB3's progress bar (tqdm + rich)")
    parser.add_argument(
        "--tensorboard", action="store_true", help="also log to tensorboard in --log-dir (needs --log-dir)"
    )
    parser.add_argument("-v", "--verbose", type=int, default=1, help="0: quiet, 1: progress lines and logs")


def _check_options(args: argparse.Namespace) -> None:
    """Options that depend on each other: reject what would otherwise be silently ignored."""
    if args.log_dir is None:
        for flag, given in (
            ("--checkpoint-freq", args.checkpoint_freq),
            ("--checkpoint-minutes", args.checkpoint_minutes),
            ("--tensorboard", args.tensorboard),
        ):
            if given:
                raise ValueError(f"{flag} needs --log-dir (where the logs and checkpoints go)")
    if args.checkpoint_freq < 0 or args.checkpoint_minutes < 0:
        raise ValueError("--checkpoint-freq and --checkpoint-minutes must be >= 0")
    if args.keep_checkpoints < 0:
        raise ValueError(f"--keep-checkpoints must be >= 0 (0: keep all), got {args.keep_checkpoints}")
    if args.max_minutes is not None and not args.max_minutes > 0:
        raise ValueError(f"--max-minutes must be positive, got {args.max_minutes}")
    if args.n_timesteps is not None and args.n_timesteps <= 0:
        raise ValueError(f"-n must be positive, got {args.n_timesteps}")
    if args.tensorboard and importlib.util.find_spec("tensorboard") is None:
        raise ValueError("--tensorboard needs the tensorboard package: pip install 'rf-sb3[tensorboard]'")
    if args.progress and (
        importlib.util.find_spec("tqdm") is None or importlib.util.find_spec("rich") is None
    ):
        raise ValueError("--progress needs tqdm and rich: pip install tqdm rich")


def checkpoint_location(args: argparse.Namespace) -> tuple[Path, str]:
    """Where checkpoints go: ``(<log-dir>/checkpoints, <algo>)``, or without ``--log-dir`` next to
    ``--out`` as ``<out stem>_<steps>_steps.zip``."""
    if args.log_dir is not None:
        return args.log_dir / "checkpoints", args.algo.rpartition(".")[2].lower()
    return args.out.parent, args.out.stem


def _existing_checkpoints(folder: Path, prefix: str) -> list[Path]:
    """``<prefix>_<steps>_steps.zip`` files in ``folder``, fewest steps first."""
    from rf_sb3.callbacks import checkpoint_steps

    if not folder.is_dir():
        return []
    found = []
    for path in folder.glob(f"{prefix}_*_steps.zip"):
        steps = checkpoint_steps(path)
        if steps is not None and path.name == f"{prefix}_{steps}_steps.zip":  # not 'prefix_other_...'
            found.append((steps, path))
    return [path for _, path in sorted(found)]


def _resume_path(args: argparse.Namespace) -> Path | None:
    from rf_sb3.callbacks import latest_checkpoint

    if args.resume is None:
        return None
    if args.resume == "latest":
        folder, prefix = checkpoint_location(args)
        return latest_checkpoint(folder, prefix)
    path = Path(args.resume)
    if not path.is_file():
        raise ValueError(f"--resume: {path} does not exist")
    return path


def _logger(args: argparse.Namespace, resumed_at: int | None):
    """stdout + csv (+ tensorboard) in ``--log-dir``; a resumed run writes ``progress_from_<steps>.csv``
    when ``progress.csv`` exists, so the first part's log is kept."""
    from stable_baselines3.common.logger import CSVOutputFormat, Logger, make_output_format

    folder = args.log_dir
    folder.mkdir(parents=True, exist_ok=True)
    csv = folder / "progress.csv"
    if resumed_at is not None and csv.exists():
        csv = folder / f"progress_from_{resumed_at}.csv"
    formats = [make_output_format("stdout", str(folder)), CSVOutputFormat(str(csv))]
    if args.tensorboard:
        formats.append(make_output_format("tensorboard", str(folder)))
    return Logger(str(folder), formats)


def run(args: argparse.Namespace) -> int:
    from rf_sb3.callbacks import CheckpointCallback, TimeBudgetCallback
    from rf_sb3.io.atomic import save_model_atomic

    _check_options(args)
    config = deep_merge(load_config(args.conf, algo=args.algo), parse_overrides(args.params))
    env_kwargs = parse_overrides(args.env_kwargs)
    resume = _resume_path(args)
    model, n_timesteps = build_model(
        args.algo,
        config,
        env_kwargs=env_kwargs,
        seed=args.seed,
        device=args.device,
        verbose=args.verbose,
        load_path=resume,
    )
    if args.n_timesteps is not None:
        n_timesteps = args.n_timesteps
    if n_timesteps <= 0:
        raise ValueError("n_timesteps must be positive (set it in the config or with -n)")
    done = int(model.num_timesteps) if resume is not None else 0
    per_update = steps_per_update(model)
    remaining = n_timesteps - done
    planned = done + math.ceil(max(remaining, 0) / per_update) * per_update
    if args.verbose:
        if resume is not None:
            print(f"resuming {resume} at {done} env steps")
        if planned != n_timesteps and remaining > 0:
            print(
                f"-n {n_timesteps} is not a whole number of updates ({per_update} env steps each): "
                f"training to {planned} env steps"
            )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    if remaining <= 0:
        print(f"{resume} already has {done} >= {n_timesteps} env steps: nothing to train")
        save_model_atomic(model, args.out)
        print(f"saved {args.algo} model to {args.out} after {model.num_timesteps} env steps")
        return 0
    if args.log_dir is not None:
        model.set_logger(_logger(args, done if resume is not None else None))
    folder, prefix = checkpoint_location(args)
    checkpoints = CheckpointCallback(
        folder,
        name_prefix=prefix,
        save_freq=args.checkpoint_freq,
        save_minutes=args.checkpoint_minutes,
        keep_last=args.keep_checkpoints or None,
        verbose=args.verbose,
    )
    if checkpoints.keep_last is not None:  # earlier calls' checkpoints count towards K too
        checkpoints.saved = _existing_checkpoints(folder, prefix)
    callbacks = [checkpoints]
    budget = None
    if args.max_minutes is not None:
        budget = TimeBudgetCallback(args.max_minutes, verbose=args.verbose)
        callbacks.append(budget)
    try:
        model.learn(
            planned - done,  # whole updates: the progress bar's total is what is trained
            callback=callbacks,
            reset_num_timesteps=resume is None,
            progress_bar=args.progress,
        )
    except KeyboardInterrupt:  # a second signal while the first one's checkpoint was pending
        last = f"; last checkpoint {checkpoints.saved[-1]}" if checkpoints.saved else ""
        print(f"interrupted twice: stopped without saving{last}", file=sys.stderr)
        return SIGNAL_EXIT + (checkpoints.received_signal or signal.SIGINT)
    if checkpoints.received_signal is not None:
        name = signal.Signals(checkpoints.received_signal).name
        print(
            f"{name}: stopped at {model.num_timesteps} env steps; checkpoint {checkpoints.saved[-1]} "
            f"(continue with --resume {'latest' if args.log_dir is not None else checkpoints.saved[-1]})",
            file=sys.stderr,
        )
        return SIGNAL_EXIT + checkpoints.received_signal
    save_model_atomic(model, args.out)
    note = (
        f" (time budget of {args.max_minutes:g} min reached)" if budget is not None and budget.stopped else ""
    )
    print(f"saved {args.algo} model to {args.out} after {model.num_timesteps} env steps{note}")
    return 0
