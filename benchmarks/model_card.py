"""Regenerate a shipped model's card in ``docs/models.md``: its metadata and its table on every
fixed evaluation set against the solvers (run by hand; a tiny end-to-end run is in the tests).

    python benchmarks/model_card.py --model paper                       # 16 missions per set
    python benchmarks/model_card.py --model paper --missions 256 --sets paper_n20,dense_n20
    python benchmarks/model_card.py --model runs/x/model.zip --doc /tmp/card.md

For each set of ``rf_sb3.benchmarking.EVAL_SETS`` (``rf-sb3 data eval`` writes the same missions:
this script takes the first ``--missions`` of each), the cached benchmark harness runs ``nearest``,
``two_stage``, ``local_search``, ``lkh`` (100 trials; when the ``elkai`` package is installed) and ``exact``
(sets with ``n <= --exact-max-n``), and the model four ways: greedy, greedy + ``mode_dp``, the
8 symmetries + ``mode_dp``, and the 8 symmetries with 4 greedy starts each (multi-start, 32
rollouts) + ``mode_dp`` (sets whose missions the model takes). Gap = cost / best known - 1 per
mission, the best known being the best plan of all methods in the run (proven optimal where
``exact`` ran). The model's time per mission is its batched time divided by the batch size.

Everything between ``<!-- model-card:NAME:begin -->`` and ``<!-- model-card:NAME:end -->`` is
rewritten (appended when the markers are missing); per-set tables go to ``--out``.
"""

from __future__ import annotations

import argparse
import datetime
import importlib.util
import os
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
SOLVERS = ("nearest", "two_stage", "local_search", "lkh", "exact")
#: the compared solver specs by default (LKH's trials reduced as in ``benchmarks/solvers.py``: 2 shared cores)
DEFAULT_SOLVERS = "nearest,two_stage,local_search,lkh:max_trials=100,exact"
#: (label, decode, refine, starts) of the model rows: ``starts`` greedy rollouts per symmetry
#: (multi-start, ``Planner.plan(..., starts=)``)
MODEL_ROWS = (
    ("routeformer greedy", "greedy", None, 1),
    ("routeformer greedy + mode_dp", "greedy", "mode_dp", 1),
    ("routeformer symmetry + mode_dp", "symmetry", "mode_dp", 1),
    ("routeformer symmetry × 4 starts + mode_dp", "symmetry", "mode_dp", 4),
)
#: the issue's targets per training regime, checked on the ``<regime>_n<n>`` set: label → (max gap %, max ms)
TARGETS: dict[str, dict[str, tuple[float, float | None]]] = {
    "paper": {
        "routeformer symmetry + mode_dp": (0.5, None),
        "routeformer greedy + mode_dp": (3.0, None),
        "routeformer greedy": (8.0, None),
        "routeformer symmetry × 4 starts + mode_dp": (0.5, None),
    },
    "dense": {
        "routeformer symmetry + mode_dp": (2.0, 25.0),
        "routeformer symmetry × 4 starts + mode_dp": (2.0, 25.0),
    },
}


def markers(name: str) -> tuple[str, str]:
    """The begin and end markers of a model's card in the doc."""
    return f"<!-- model-card:{name}:begin -->", f"<!-- model-card:{name}:end -->"


def replace_section(doc: str, name: str, body: str) -> str:
    """``doc`` with the text between ``name``'s markers replaced by ``body`` (appended if absent).

    :raises ValueError: for a begin marker without its end marker
    """
    begin, end = markers(name)
    block = f"{begin}\n{body.rstrip()}\n{end}"
    if begin not in doc:
        return doc.rstrip() + "\n\n" + block + "\n"
    head, rest = doc.split(begin, 1)
    if end not in rest:
        raise ValueError(f"model card {name!r}: marker {begin!r} has no {end!r}")
    return head + block + rest.split(end, 1)[1]


def _fmt_ms(seconds: float) -> str:
    ms = 1000 * seconds
    return f"{ms:.2f} ms" if ms < 1000 else f"{ms / 1000:.2f} s"


def card_fields(info, path: Path, doc_dir: Path) -> list[str]:
    """The card's metadata lines (from the model zip's ``ModelInfo``); the learning-curve link is
    made relative to ``doc_dir`` (the metadata holds a repository path)."""
    from rf_sb3.models.weights import file_sha256

    def show(value: object, missing: str = "not recorded") -> str:
        return missing if value in (None, "") else str(value)

    budget = (
        f"{show(info.cpu_hours)} CPU-hours, {show(info.missions)} training missions"
        if info.cpu_hours is not None or info.missions is not None
        else "not recorded"
    )
    try:
        shown = path.resolve().relative_to(REPO)
    except ValueError:
        shown = path
    return [
        f"- **weights**: `{shown}` ({path.stat().st_size / 1024:.0f} KiB, sha256 `{file_sha256(path)[:16]}`)",
        f"- **trained on**: regime `{info.regime}`, n = {info.n}; algorithm `{show(info.algo)}`",
        f"- **recipe**: {show(info.recipe)}",
        f"- **command**: `{show(info.command)}`" if info.command else "- **command**: not recorded",
        f"- **zoo config**: `{info.zoo_config}`" if info.zoo_config else "- **zoo config**: not recorded",
        f"- **budget**: {budget}",
        f"- **learning curve**: ![learning curve]({Path(os.path.relpath(REPO / info.learning_curve, doc_dir)).as_posix()})"
        if info.learning_curve
        else "- **learning curve**: not recorded",
        f"- **checkpoint chosen by**: {show(info.selection)}",
        f"- **planner env kwargs**: `{info.env_kwargs}`; policy kwargs: `{info.policy_kwargs}`",
        *([f"- **notes**: {info.notes}"] if info.notes else []),
    ]


def run_card(args: argparse.Namespace) -> str:
    """Run every set and return the card's markdown body."""
    from rf_sb3.benchmarking import eval_set, make_method, run_benchmark, summarize, write_tables
    from rf_sb3.benchmarking.datasets import EVAL_SETS
    from rf_sb3.benchmarking.routeformer_method import RouteFormerMethod
    from rf_sb3.models.registry import info as model_info
    from rf_sb3.models.registry import resolve

    path = resolve(args.model)
    meta = model_info(path)  # raises for a training checkpoint: export it first
    sets = [eval_set(s.strip()) for s in args.sets.split(",")] if args.sets else list(EVAL_SETS)
    from rf_sb3.benchmarking import parse_spec

    solvers = [s.strip() for s in args.solvers.split(",") if s.strip()]
    for s in solvers:
        if parse_spec(s)[0] not in SOLVERS:
            raise ValueError(f"--solvers: {s!r} is not a spec of one of {list(SOLVERS)}")
    has_lkh = importlib.util.find_spec("elkai") is not None
    model_methods = [
        RouteFormerMethod(
            path, decode=d, refine=r, starts=k, batch_size=args.batch_size, device=args.device, label=lab
        )
        for lab, d, r, k in MODEL_ROWS
    ]
    trained_areas = model_methods[0].planner("transit").backend.trained_areas
    n_corners = model_methods[0].planner("transit").backend.n_corners
    out = Path(args.out)
    load = []
    notes: list[str] = []
    solved = model_methods[0].planner("transit").backend.solved_heads
    if solved:
        notes.append(
            f"solved heads {list(solved)}: the model decodes the order only and the Planner chooses those "
            "heads exactly by the mode DP, so `routeformer greedy` already has the exact modes "
            "(it equals greedy + mode_dp)"
        )
    rows = [
        "| set | method | mean cost | gap mean | gap max | = best | time / mission |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    measured: dict[tuple[str, str], dict] = {}
    for s in sets:
        missions = s.missions(args.missions)
        specs = [x for x in solvers if parse_spec(x)[0] != "exact" or s.n <= args.exact_max_n]
        if not has_lkh and any(parse_spec(x)[0] == "lkh" for x in specs):
            specs = [x for x in specs if parse_spec(x)[0] != "lkh"]
            notes.append(f"{s.name}: lkh skipped (the elkai package is not installed)")
        methods = [make_method(x) for x in specs]
        if missions[0].n_corners != n_corners:
            notes.append(f"{s.name}: no model rows (the model takes {n_corners}-corner areas)")
        else:
            methods += model_methods
            if s.n > trained_areas:  # the same weights, the policy rebuilt for the set's size
                notes.append(
                    f"{s.name}: model rows beyond the size the model was built for ({trained_areas})"
                )
        result = run_benchmark(
            missions,
            methods,
            cost_model="transit",
            cache_dir=None if args.no_cache else out / "cache",
            dataset=f"{s.name}[:{len(missions)}]",
            progress=False,
        )
        load.append(os.getloadavg()[0])
        write_tables(result, out, stem=s.name)
        proven = int(result.proven_optimal().sum())
        for r in summarize(result):
            times = [x.time_s for x in result.results[r["method"]]]
            measured[(s.name, r["method"])] = {**r, "time_s": float(np.mean(times))}
            rows.append(
                f"| {s.name} ({len(missions)}; {proven} proven opt.) | {r['method']} | {r['mean_cost']:.4f} "
                f"| {r['gap_mean_pct']:.2f} % | {r['gap_max_pct']:.2f} % | {r['best_count']} "
                f"| {_fmt_ms(float(np.mean(times)))} |"
            )
        print(f"{s.name}: {len(missions)} missions, {len(methods)} methods, load {load[-1]:.2f}", flush=True)
    import torch as th

    device = model_methods[0].planner("transit").backend.model.policy.device
    lines = [
        f"## Model `{getattr(args, 'card_name', meta.name)}`",
        "",
        *card_fields(meta, path, Path(args.doc).resolve().parent),
        "",
        f"### Evaluation (regenerated {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC by "
        f"`{regenerate_command(args)}`)",
        "",
        f"First {args.missions} missions of each fixed evaluation set; cost model `transit`; gap = cost / best "
        "known - 1 per mission, best known = the best plan of the methods in the same set's rows "
        f"(proven optimal where `exact` ran, n <= {args.exact_max_n}). Model time per mission = time of a "
        f"batch of up to {args.batch_size} missions (decode + refine) / its size, on `{device}` with "
        f"{th.get_num_threads()} torch thread(s); solvers one mission at a time. Shared 2-core machine: "
        f"1-minute load average {min(load):.2f}-{max(load):.2f} during the run.",
        "",
        *rows,
    ]
    targets = TARGETS.get(meta.regime, {})
    key_set = f"{meta.regime}_n{meta.n}"
    checked = [(lab, t) for lab, t in targets.items() if (key_set, lab) in measured]
    if checked:
        lines += ["", f"Targets on `{key_set}`:", ""]
        for lab, (gap, ms) in checked:
            r = measured[(key_set, lab)]
            ok = r["gap_mean_pct"] <= gap and (ms is None or 1000 * r["time_s"] <= ms)
            want = f"gap <= {gap} %" + (f" at <= {ms:.0f} ms" if ms is not None else "")
            got = f"{r['gap_mean_pct']:.2f} %, {_fmt_ms(r['time_s'])}"
            lines.append(f"- {lab}: target {want}: {'met' if ok else 'MISSED'} ({got})")
    if notes:
        lines += ["", "Notes:", "", *[f"- {x}" for x in notes]]
    return "\n".join(lines) + "\n"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--model", required=True, help="shipped model name or weights-only model zip")
    p.add_argument("--missions", type=int, default=16, help="missions per evaluation set (default 16)")
    p.add_argument("--sets", default=None, help="comma-separated evaluation sets (default: all)")
    p.add_argument(
        "--solvers", default=DEFAULT_SOLVERS, help=f"solver specs to compare (default {DEFAULT_SOLVERS})"
    )
    p.add_argument("--exact-max-n", type=int, default=15, help="run exact on sets with n <= this")
    p.add_argument("--batch-size", type=int, default=64, help="missions per batched model decode")
    p.add_argument("--device", default="auto", help="torch device of the model (auto: CUDA when present)")
    p.add_argument("--doc", default=str(REPO / "docs" / "models.md"), help="the markdown file to update")
    p.add_argument("--out", default=str(REPO / "results" / "model_card"), help="per-set tables and cache")
    p.add_argument("--no-cache", action="store_true")
    return p


def regenerate_command(args: argparse.Namespace) -> str:
    """The command line that regenerates this card: every option that changes the table (the ones
    left at their defaults omitted; ``--doc`` as given, relative to the repository when inside it)."""
    parts = ["python benchmarks/model_card.py", f"--model {args.model}", f"--missions {args.missions}"]
    defaults = build_parser().parse_args(["--model", "x"])
    for flag in ("sets", "solvers", "exact_max_n", "batch_size", "device"):
        value = getattr(args, flag)
        if value != getattr(defaults, flag):
            parts.append(f"--{flag.replace('_', '-')} {value}")
    doc = Path(args.doc).resolve()
    if doc != Path(defaults.doc).resolve():
        parts.append(f"--doc {doc.relative_to(REPO) if doc.is_relative_to(REPO) else doc}")
    return " ".join(parts)


def main(argv: list[str] | None = None) -> int:
    import torch as th

    from rf_sb3.io.atomic import write_text_atomic
    from rf_sb3.models.registry import info as model_info
    from rf_sb3.models.registry import looks_like_name

    args = build_parser().parse_args(argv)
    th.set_num_threads(1)
    try:
        if args.missions < 1:
            raise ValueError(f"--missions must be positive, got {args.missions}")
        doc = Path(args.doc)
        if not doc.parent.is_dir():
            raise ValueError(f"--doc folder {str(doc.parent)!r} does not exist")
        # a shipped model's card is named by its registry name, a file's by the name in its metadata
        name = args.model if looks_like_name(args.model) else model_info(args.model).name
        model_info(args.model)  # a training checkpoint fails here, before the run
        args.card_name = name
        text = doc.read_text(encoding="utf-8") if doc.exists() else "# Models\n"
        replace_section(text, name, "")  # a broken marker pair fails before the run
        body = run_card(args)
        write_text_atomic(doc, replace_section(text, name, body))
    except ValueError as exc:  # ModelNotFoundError included
        print(f"model_card: error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote the card of {name!r} into {doc}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
