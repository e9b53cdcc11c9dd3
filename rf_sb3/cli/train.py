"""``rf-sb3 train``: train RouteFormer with REINFORCE or MaskablePPO from an rl-zoo style YAML config."""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

from rf_sb3.train_config import ALGORITHMS, build_model, load_config, parse_overrides


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--algo", default="reinforce", help=f"one of {sorted(ALGORITHMS)} or a dotted class path"
    )
    parser.add_argument(
        "--conf", type=Path, default=None, help="YAML config (default zoo_configs/<algo>.yml)"
    )
    parser.add_argument(
        "--env-kwargs", nargs="*", default=[], metavar="KEY:VALUE", help="env keyword arguments"
    )
    parser.add_argument(
        "--params", nargs="*", default=[], metavar="KEY:VALUE", help="override hyper-parameters"
    )
    parser.add_argument("-n", "--n-timesteps", type=int, default=None, help="env steps (area decisions)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--device", default="auto")
    parser.add_argument("--out", type=Path, default=Path("models/routeformer.zip"), help="model zip to write")
    parser.add_argument("--log-dir", type=Path, default=None, help="stdout/csv logs and checkpoints")
    parser.add_argument(
        "--checkpoint-freq", type=int, default=0, help="env steps between checkpoints (0: none)"
    )
    parser.add_argument("--tensorboard", action="store_true", help="also log to tensorboard in --log-dir")
    parser.add_argument("-v", "--verbose", type=int, default=1)


def run(args: argparse.Namespace) -> int:
    from stable_baselines3.common.callbacks import CheckpointCallback
    from stable_baselines3.common.logger import configure

    config = {**load_config(args.conf, algo=args.algo), **parse_overrides(args.params)}
    model, n_timesteps = build_model(
        args.algo,
        config,
        env_kwargs=parse_overrides(args.env_kwargs),
        seed=args.seed,
        device=args.device,
        verbose=args.verbose,
    )
    if args.n_timesteps is not None:
        n_timesteps = args.n_timesteps
    if n_timesteps <= 0:
        raise ValueError("n_timesteps must be positive (set it in the config or with -n)")
    callbacks = []
    if args.log_dir is not None:
        formats = ["stdout", "csv"] + (["tensorboard"] if args.tensorboard else [])
        model.set_logger(configure(str(args.log_dir), formats))
        if args.checkpoint_freq:
            freq = max(1, args.checkpoint_freq // model.get_env().num_envs)
            callbacks.append(
                CheckpointCallback(freq, str(args.log_dir / "checkpoints"), name_prefix=args.algo)
            )
    model.learn(n_timesteps, callback=callbacks or None)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=args.out.parent, suffix=".zip")
    os.close(fd)
    try:
        model.save(tmp)
        os.replace(tmp, args.out)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    print(f"saved {args.algo} model to {args.out} after {model.num_timesteps} env steps")
    return 0
