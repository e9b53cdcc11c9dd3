"""``rf-sb3 model``: model files. ``export`` writes a weights-only zip, ``check`` reads one.

``rf-sb3 model export SOURCE OUT.zip`` turns a training checkpoint (a ``MaskablePPO`` /
``REINFORCE`` / ``Imitation`` ``model.save``) or a weights-only zip of the old format 1 into a
weights-only zip of format 2: pure data (``docs/security.md``), what to share and to load from
others. Reading a checkpoint or a format-1 zip unpickles it (SB3's loader can run code stored in
the file), so it needs ``--trust-checkpoint``: export only files you trained or otherwise trust,
once, and share the export. A format-2 ``SOURCE`` is written again (no flag needed).

The metadata (``rf_sb3.models.ModelInfo``) of a weights-only ``SOURCE`` is kept; ``--name`` and
``--env-kwargs`` replace those fields. A checkpoint gets ``name`` = ``--name`` (default: the
stem of ``OUT``). ``benchmarks/export_model.py`` records a shipped model's full card.

``rf-sb3 model check FILE`` reads a weights-only zip as the planner would (every field checked,
the policy rebuilt on the CPU) and prints its metadata; it exits with status 2 and one line
naming the problem otherwise (a checkpoint is named as one and not loaded).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def json_object(flag: str, text: str | None) -> dict:
    """The JSON object of an option's text (``{}`` for ``None``).

    :raises ValueError: naming the flag for text that is not JSON or not an object
    """
    if text is None:
        return {}
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{flag}: not JSON ({exc})") from exc
    if not isinstance(value, dict):
        raise ValueError(f"{flag}: expected a JSON object, got {type(value).__name__}")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the ``model`` subcommand and its ``export`` / ``check`` actions."""
    sub = parser.add_subparsers(dest="model_command", metavar="ACTION", required=True)
    export = sub.add_parser(
        "export",
        help="write a weights-only zip (format 2) from a checkpoint or an old weights-only zip",
        description="write a weights-only zip (format 2) from a checkpoint or an old weights-only zip",
    )
    export.add_argument("source", help="training checkpoint .zip, or a weights-only .zip")
    export.add_argument("out", help="destination weights-only .zip (written atomically)")
    export.add_argument(
        "--trust-checkpoint",
        action="store_true",
        help="SOURCE is a checkpoint (or an old weights-only zip) you trust: reading it unpickles it, "
        "which can run code stored in the file",
    )
    export.add_argument(
        "--name", default=None, help="model name in the metadata (default: kept, else OUT's stem)"
    )
    export.add_argument(
        "--algo", default=None, help="maskable_ppo, reinforce or imitation (default: detected)"
    )
    export.add_argument(
        "--env-kwargs", default=None, help="JSON: env kwargs the planner needs (e.g. fixed_heads)"
    )
    check = sub.add_parser(
        "check",
        help="read a weights-only zip as the planner would and print its metadata",
        description="read a weights-only zip as the planner would and print its metadata",
    )
    check.add_argument("file", help="weights-only .zip")


def _export(args: argparse.Namespace) -> int:
    from rf_sb3.models.file_format import read_data, zip_kind
    from rf_sb3.models.registry import ModelInfo, read_info
    from rf_sb3.models.weights import export_checkpoint

    source, out = Path(args.source), Path(args.out)
    if not source.is_file():
        raise ValueError(f"{source}: no such file")
    env_kwargs = json_object("--env-kwargs", args.env_kwargs)
    kind = zip_kind(read_data(source))
    info = read_info(source) if kind != "checkpoint" else ModelInfo(name=args.name or out.stem)
    if args.name is not None or args.env_kwargs is not None:
        meta = info.to_dict()
        meta["name"] = args.name or meta["name"]
        meta["env_kwargs"] = env_kwargs if args.env_kwargs is not None else meta["env_kwargs"]
        info = ModelInfo.from_dict(meta)
    path = export_checkpoint(source, out, info, algo=args.algo, trusted=args.trust_checkpoint)
    print(
        f"wrote {path} ({path.stat().st_size / 1024:.0f} KiB): weights-only model {info.name!r} from {source}"
    )
    return 0


def _check(args: argparse.Namespace) -> int:
    from rf_sb3.models.weights import load_weights

    model = load_weights(args.file, device="cpu")
    n_params = sum(int(v.numel()) for v in model.policy.state_dict().values())
    meta = model.info.to_dict()
    print(f"{args.file}: a weights-only model (format 2), {n_params:,} weights; metadata:")
    print(json.dumps(meta, indent=1))
    return 0


def run(args: argparse.Namespace) -> int:
    """Run the chosen action; returns the exit status."""
    if args.model_command == "export":
        return _export(args)
    return _check(args)
