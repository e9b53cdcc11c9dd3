"""The ``rf-sb3`` command line: one module per subcommand, imported only when it runs.

Each subcommand module ``rf_sb3.cli.<name>`` exposes ``add_arguments(parser)`` and
``run(args) -> int``.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

SUBCOMMANDS: dict[str, str] = {
    "demo": "seeded missions per regime planned by its shipped model and by solvers: gap and time",
    "data": "make seeded mission datasets",
    "train": "train a RouteFormer policy",
    "benchmark": "compare planners on a dataset",
    "plan": "plan a GeoJSON mission and export it for QGroundControl",
    "export": "write a saved project plan as it was saved (QGroundControl .plan, GeoJSON, picture)",
    "tune": "Optuna hyper-parameter search",
    "model": "model files and release tooling: export, check, card, average, labels, select, curve",
}


class DefaultsHelpFormatter(argparse.HelpFormatter):
    """Help that shows each option's default, unless its help already says it or there is none to
    show (``None``, ``False``, an empty list): ``--seed SEED  (default: 0)``."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        default = action.default
        if (
            not action.option_strings
            or "default" in text.lower()
            or default is None
            or default is False
            or default == []
            or default == argparse.SUPPRESS
            or isinstance(action, argparse._HelpAction)
        ):
            return action.help
        return f"{text} (default: %(default)s)".lstrip()


def _module(name: str):
    return importlib.import_module(f"rf_sb3.cli.{name}")


def build_parser(argv: Sequence[str]) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="rf-sb3", description="RouteFormer coverage-mission planner")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    wanted = next((a for a in argv if not a.startswith("-")), None)
    for name, help_text in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text, formatter_class=DefaultsHelpFormatter)
        if name == wanted:  # only the chosen subcommand's module is imported
            try:
                _module(name).add_arguments(p)
            except ModuleNotFoundError as exc:
                if exc.name != f"rf_sb3.cli.{name}":
                    raise
                p.set_defaults(_missing=name)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    if getattr(args, "_missing", None):
        print(f"rf-sb3 {args.command}: not available in this version", file=sys.stderr)
        return 2
    try:
        return int(_module(args.command).run(args) or 0)
    except ValueError as exc:
        print(f"rf-sb3 {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
