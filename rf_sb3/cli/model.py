"""``rf-sb3 model``: model files and the release tooling around them.

- ``export SOURCE OUT.zip`` turns a training checkpoint (a ``MaskablePPO`` / ``REINFORCE`` /
  ``Imitation`` ``model.save``) or a weights-only zip of the old format 1 into a weights-only zip
  of format 2: pure data (``docs/security.md``), what to share, load from others and ship. Reading
  a checkpoint or a format-1 zip unpickles it (SB3's loader can run code stored in the file), so
  it needs ``--trust-checkpoint``. A format-2 ``SOURCE`` is written again (no flag needed); its
  metadata (``rf_sb3.models.ModelInfo``) is kept, and every card option given (``--name``,
  ``--regime``, ``--recipe``, ``--command``, ``--cpu-hours``, ...) replaces its field. A file
  written to ``rf_sb3/models/NAME.zip`` is a shipped model.
- ``check FILE`` reads a weights-only zip as the planner would and prints its metadata.
- ``card MODEL --out DIR`` measures a model's card (:mod:`rf_sb3.models.card`).
- ``average``, ``labels``, ``merge-labels``, ``select``, ``curve``: checkpoint averaging,
  self-improvement labels, checkpoint selection on validation missions and learning curves
  (:mod:`rf_sb3.models.release`).

Every action exits with status 2 and one line naming the problem on bad input.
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


#: the ``ModelInfo`` fields ``export`` takes as options: (flag, field, type, help)
CARD_FIELDS = (
    ("--regime", "regime", str, "training regime"),
    ("--n", "n", int, "areas per training mission"),
    ("--recipe", "recipe", str, "the recipe in words"),
    ("--command", "command", str, "the exact training command"),
    ("--zoo-config", "zoo_config", str, "the rl-zoo YAML used (repository path)"),
    ("--cpu-hours", "cpu_hours", float, "training budget in CPU-hours"),
    ("--missions", "missions", int, "training missions played"),
    ("--learning-curve", "learning_curve", str, "learning-curve PNG (repository path)"),
    ("--selection", "selection", str, "how the checkpoint was chosen (validation set)"),
    ("--notes", "notes", str, "anything else the card should say"),
)


def _numbers(text: str) -> list[float]:
    try:
        return [float(part) for part in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected numbers separated by commas") from None


def _reference(text: str) -> tuple[float, str]:
    value, _, label = text.partition(":")
    try:
        return float(value), label
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected VALUE:LABEL with a number VALUE") from None


def _trust(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--trust-checkpoint",
        action="store_true",
        help="the checkpoints are your own: reading them unpickles them, which can run code stored in the file",
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the ``model`` subcommand and its actions."""
    sub = parser.add_subparsers(dest="model_command", metavar="ACTION", required=True)

    def action(name: str, text: str) -> argparse.ArgumentParser:
        return sub.add_parser(name, help=text, description=text)

    export = action(
        "export", "write a weights-only zip (format 2) from a checkpoint or an old weights-only zip"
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
    export.add_argument(
        "--train-env-kwargs", default=None, help="JSON: the training env kwargs, for the record"
    )
    for flag, key, kind, text in CARD_FIELDS:  # dest card_*: `--command` must not shadow rf-sb3's own
        export.add_argument(flag, dest=f"card_{key}", type=kind, default=None, help=f"card: {text}")

    check = action("check", "read a weights-only zip as the planner would and print its metadata")
    check.add_argument("file", help="weights-only .zip")

    card = action("card", "measure a model's card: its metadata and a table on the evaluation sets")
    card.add_argument("model", help="shipped model name or weights-only .zip")
    card.add_argument("--out", required=True, help="folder for card.md, card.csv and the per-set tables")
    card.add_argument("--missions", type=int, default=16, help="missions per evaluation set")
    card.add_argument("--sets", default=None, help="comma-separated evaluation sets (default: all)")
    card.add_argument("--solvers", default=None, help="comma-separated solver specs (default: the card's)")
    card.add_argument("--exact-max-n", type=int, default=15, help="run exact on sets with n <= this")
    card.add_argument("--batch-size", type=int, default=64, help="missions per batched model decode")
    card.add_argument("--device", default="auto", help="torch device of the model (auto: CUDA when present)")
    card.add_argument("--no-cache", action="store_true", help="do not keep the result cache under --out")

    average = action("average", "average the policy weights of several checkpoints of one run")
    average.add_argument("checkpoints", nargs="+", help="checkpoint zips of one run, oldest first")
    average.add_argument("--out", required=True, help="the averaged checkpoint zip to write")
    average.add_argument("--weights", type=_numbers, default=None, help="comma-separated, one per checkpoint")
    _trust(average)

    labels = action("labels", "imitation labels from a solved-heads model's own best plans")
    labels.add_argument("--model", default="paper", help="shipped model name or model zip (solved heads)")
    labels.add_argument("--out", required=True, help="the label file (.npz)")
    labels.add_argument("--regime", default="paper")
    labels.add_argument("--n", type=int, default=20)
    labels.add_argument(
        "--seed", type=int, default=9100, help="label stream seed (not 5020/5220, not 3000+i)"
    )
    labels.add_argument("--sweep-width", type=float, default=0.01)
    labels.add_argument("--chunks", type=int, default=10)
    labels.add_argument("--first-chunk", type=int, default=0)
    labels.add_argument("--chunk-size", type=int, default=1024)
    labels.add_argument("--decode", default="symmetry", choices=["greedy", "symmetry"])
    labels.add_argument("--starts", type=int, default=4, help="multi-start count of the labelled plans")
    labels.add_argument("--threads", type=int, default=1, help="torch threads")

    merge = action("merge-labels", "concatenate label files of the same regime")
    merge.add_argument("out", help="the merged label file")
    merge.add_argument("inputs", nargs="+", help="label files")

    select = action("select", "choose a checkpoint on validation missions no evaluation table uses")
    select.add_argument("candidates", nargs="+", help="checkpoints or weights-only zips")
    select.add_argument("--out", required=True, help="the report (.md; its table also as .csv beside it)")
    select.add_argument("--regime", default="paper")
    select.add_argument("--n", type=int, default=20)
    select.add_argument("--count", type=int, default=256, help="validation missions")
    select.add_argument("--seed", type=int, default=5020, help="validation seed (5020 paper, 5220 dense)")
    select.add_argument("--reference", default="local_search", help="the solver gaps are taken to")
    select.add_argument("--rule", default="symmetry+mode_dp", help="the decode whose mean gap chooses")
    select.add_argument(
        "--cap", action="append", default=[], metavar="DECODE:PERCENT", help="a target to meet"
    )
    _trust(select)

    curve = action("curve", "plot a learning curve from a training CSV (e.g. SB3's progress.csv)")
    curve.add_argument("csv", help="a CSV file with a header")
    curve.add_argument("--x", required=True, help="the x column")
    curve.add_argument("--y", required=True, help="a column, or several separated by commas (one line each)")
    curve.add_argument("--out", required=True, help="the PNG to write")
    curve.add_argument("--title", default="")
    curve.add_argument("--xlabel", default=None)
    curve.add_argument("--ylabel", default=None)
    curve.add_argument("--reference", action="append", default=[], type=_reference, metavar="VALUE:LABEL")


def _export(args: argparse.Namespace) -> int:
    from rf_sb3.models.file_format import read_data, zip_kind
    from rf_sb3.models.registry import ModelInfo, read_info
    from rf_sb3.models.weights import export_checkpoint

    source, out = Path(args.source), Path(args.out)
    if not source.is_file():
        raise ValueError(f"{source}: no such file")
    if args.name is not None and (
        Path(args.name).name != args.name or args.name.endswith(".zip") or not args.name
    ):
        raise ValueError(f"--name {args.name!r}: a plain name without folder or .zip")
    kind = zip_kind(read_data(source))
    meta = (read_info(source) if kind != "checkpoint" else ModelInfo(name=args.name or out.stem)).to_dict()
    if args.name is not None:
        meta["name"] = args.name
    for flag, key in (("--env-kwargs", "env_kwargs"), ("--train-env-kwargs", "train_env_kwargs")):
        text = getattr(args, key)
        if text is not None:
            meta[key] = json_object(flag, text)
    for _, key, _, _ in CARD_FIELDS:
        if getattr(args, f"card_{key}") is not None:
            meta[key] = getattr(args, f"card_{key}")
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


def _card(args: argparse.Namespace) -> int:
    import torch as th

    from rf_sb3.models.card import DEFAULT_SOLVERS, CardOptions, model_card

    th.set_num_threads(1)
    opts = CardOptions(
        missions=args.missions,
        sets=None if args.sets is None else tuple(s.strip() for s in args.sets.split(",") if s.strip()),
        solvers=args.solvers or DEFAULT_SOLVERS,
        exact_max_n=args.exact_max_n,
        batch_size=args.batch_size,
        device=args.device,
        cache=not args.no_cache,
    )
    print(model_card(args.model, args.out, opts))
    print(f"wrote {Path(args.out) / 'card.md'}")
    return 0


def _average(args: argparse.Namespace) -> int:
    from rf_sb3.models.release import average_checkpoints

    out = average_checkpoints(args.checkpoints, args.out, args.weights, trusted=args.trust_checkpoint)
    how = (
        "mean"
        if args.weights is None
        else f"weighted mean (weights {', '.join(f'{w:g}' for w in args.weights)})"
    )
    print(f"wrote {out}: the {how} policy of {len(args.checkpoints)} checkpoints")
    return 0


#: options of ``labels`` / ``select`` passed through to :mod:`rf_sb3.models.release` as they are
LABEL_OPTIONS = (
    "regime",
    "n",
    "seed",
    "chunks",
    "first_chunk",
    "chunk_size",
    "decode",
    "starts",
    "sweep_width",
)
SELECT_OPTIONS = ("regime", "n", "count", "seed", "reference", "rule")


def _options(args: argparse.Namespace, names: tuple[str, ...]) -> dict:
    return {name: getattr(args, name) for name in names}


def _labels(args: argparse.Namespace) -> int:
    import torch as th

    from rf_sb3.models.release import make_labels

    th.set_num_threads(args.threads)
    log = lambda line: print(line, flush=True)  # noqa: E731
    count = make_labels(args.model, args.out, **_options(args, LABEL_OPTIONS), log=log)
    print(f"wrote {args.out}: {count} labels")
    return 0


def _merge(args: argparse.Namespace) -> int:
    from rf_sb3.models.release import merge_labels

    print(f"{args.out}: {merge_labels(args.out, args.inputs)} labels from {len(args.inputs)} files")
    return 0


def _select(args: argparse.Namespace) -> int:
    from rf_sb3.benchmarking.tables import write_rows_csv
    from rf_sb3.io.atomic import write_text_atomic
    from rf_sb3.models.release import parse_cap, select_checkpoint

    caps = [parse_cap(c) for c in args.cap]
    text, rows, _ = select_checkpoint(
        args.candidates, **_options(args, SELECT_OPTIONS), caps=caps, trusted=args.trust_checkpoint
    )
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out, text + "\n")
    write_rows_csv(rows, out.with_suffix(".csv"))
    print(text)
    return 0


def _curve(args: argparse.Namespace) -> int:
    from rf_sb3.models.release import plot_curve

    points = plot_curve(
        args.csv,
        args.x,
        [y for y in args.y.split(",") if y],
        args.out,
        title=args.title,
        xlabel=args.xlabel,
        ylabel=args.ylabel,
        references=args.reference,
    )
    print(f"wrote {args.out} ({points} points)")
    return 0


ACTIONS = {
    "export": _export,
    "check": _check,
    "card": _card,
    "average": _average,
    "labels": _labels,
    "merge-labels": _merge,
    "select": _select,
    "curve": _curve,
}


def run(args: argparse.Namespace) -> int:
    """Run the chosen action; returns the exit status."""
    return ACTIONS[args.model_command](args)
