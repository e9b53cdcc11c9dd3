"""Turn a training checkpoint into a shipped weights-only model zip (and so register it).

    python benchmarks/export_model.py runs/paper/checkpoints/reinforce_123_steps.zip --name paper \\
        --regime paper --n 20 --recipe "REINFORCE, rollout baseline" \\
        --command "rf-sb3 train --algo reinforce ..." --zoo-config zoo_configs/reinforce.yml \\
        --cpu-hours 4.0 --missions 1500000 --learning-curve docs/img/paper_curve.png \\
        --selection "best greedy gap on 256 validation missions (seed 4020)"

writes ``rf_sb3/models/<name>.zip`` (or ``--out``): the policy's state dict, the spaces and policy
keyword arguments that rebuild it, and the metadata above (``rf_sb3.models.ModelInfo``); no
optimizer, no baseline. The zip must stay within 5 MiB. Every shipped zip is a registered model:
``Planner.load("<name>")`` loads it, ``benchmarks/model_card.py --model <name>`` fills its card.

The checkpoint is loaded trusted (SB3 unpickles it, which can run code stored in it): this is the
maintainer's tool for checkpoints of their own training runs. To export a file of unknown origin,
do not; ``rf-sb3 model export`` asks for ``--trust-checkpoint`` explicitly (``docs/security.md``).
The written zip is pure data (format 2, :mod:`rf_sb3.models.file_format`).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("checkpoint", help="training checkpoint zip (REINFORCE or MaskablePPO model.save)")
    p.add_argument("--name", required=True, help="registry name (the zip's stem), e.g. paper or dense")
    p.add_argument("--out", default=None, help="destination zip (default rf_sb3/models/NAME.zip)")
    p.add_argument("--algo", default=None, help="maskable_ppo or reinforce (default: detected)")
    p.add_argument("--regime", default="paper")
    p.add_argument("--n", type=int, default=20, help="areas per training mission")
    p.add_argument("--recipe", default="", help="the recipe in words")
    p.add_argument("--command", default="", help="the exact training command")
    p.add_argument("--zoo-config", default="", help="the rl-zoo YAML used (repository path)")
    p.add_argument("--cpu-hours", type=float, default=None, help="training budget in CPU-hours")
    p.add_argument("--missions", type=int, default=None, help="training missions played")
    p.add_argument("--learning-curve", default="", help="learning-curve PNG (repository path)")
    p.add_argument("--selection", default="", help="how the checkpoint was chosen (validation set)")
    p.add_argument("--env-kwargs", default=None, help="JSON: env kwargs the planner needs (e.g. fixed_heads)")
    p.add_argument("--train-env-kwargs", default=None, help="JSON: the training env kwargs, for the record")
    p.add_argument("--notes", default="")
    return p


def main(argv: list[str] | None = None) -> int:
    from rf_sb3.cli.model import json_object as _json_dict
    from rf_sb3.models.registry import MODELS_DIR, ModelInfo
    from rf_sb3.models.weights import export_checkpoint

    args = build_parser().parse_args(argv)
    try:
        checkpoint = Path(args.checkpoint)
        if not checkpoint.is_file():
            raise ValueError(f"checkpoint {str(checkpoint)!r} does not exist")
        if not args.name or Path(args.name).name != args.name or args.name.endswith(".zip"):
            raise ValueError(f"--name {args.name!r}: a plain name without folder or .zip")
        info = ModelInfo(
            name=args.name,
            regime=args.regime,
            n=args.n,
            recipe=args.recipe,
            command=args.command,
            zoo_config=args.zoo_config,
            cpu_hours=args.cpu_hours,
            missions=args.missions,
            learning_curve=args.learning_curve,
            selection=args.selection,
            env_kwargs=_json_dict("--env-kwargs", args.env_kwargs),
            train_env_kwargs=_json_dict("--train-env-kwargs", args.train_env_kwargs),
            notes=args.notes,
        )
        out = Path(args.out) if args.out else MODELS_DIR / f"{args.name}.zip"
        path = export_checkpoint(checkpoint, out, info, algo=args.algo, trusted=True)  # your own run
    except ValueError as exc:  # ModelNotFoundError included
        print(f"export_model: error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {path} ({path.stat().st_size / 1024:.0f} KiB), model {args.name!r}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
