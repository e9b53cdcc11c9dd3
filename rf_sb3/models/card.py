"""A model's card: its metadata and one table on the fixed evaluation sets against the solvers
(``rf-sb3 model card``).

For each chosen set of ``rf_sb3.benchmarking.EVAL_SETS`` (the first ``missions`` of it; ``rf-sb3
data eval`` writes the same missions) the cached benchmark harness runs the solvers (default
:data:`DEFAULT_SOLVERS`; ``lkh`` only when the ``elkai`` package is installed, ``exact`` on sets
with ``n <= exact_max_n``) and the model four ways (:data:`MODEL_ROWS`). Gap = cost / best known −
1 per mission, the best known being the best plan of all methods in the run (proven optimal where
``exact`` ran). The model's time per mission is its batched time divided by the batch size; the
solvers run one mission at a time. The card is written to ``out/card.md``, its table to
``out/card.csv`` and each set's tables beside them; nothing else is edited.
"""

from __future__ import annotations

import importlib.util
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

SOLVERS = ("nearest", "two_stage", "local_search", "lkh", "exact")
#: the compared solver specs by default (LKH's trials reduced as in ``benchmarks/solvers.py``)
DEFAULT_SOLVERS = "nearest,two_stage,local_search,lkh:max_trials=100,exact"
#: (label, decode, refine, multi-start count) of the model rows
MODEL_ROWS = (
    ("routeformer greedy", "greedy", None, 1),
    ("routeformer greedy + mode_dp", "greedy", "mode_dp", 1),
    ("routeformer symmetry + mode_dp", "symmetry", "mode_dp", 1),
    ("routeformer symmetry × 4 starts + mode_dp", "symmetry", "mode_dp", 4),
)
#: targets per training regime, checked on the ``<regime>_n<n>`` set: label -> (max gap %, max ms)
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


@dataclass(frozen=True)
class CardOptions:
    """What a card is measured on.

    :param missions: missions per evaluation set (the first ones)
    :param sets: evaluation set names (``None``: all of ``EVAL_SETS``)
    :param solvers: comma-separated solver specs (of :data:`SOLVERS`)
    :param exact_max_n: ``exact`` runs on sets with at most this many areas
    :param batch_size: missions per batched model decode
    :param device: the model's torch device (``auto``: CUDA when present)
    :param cache: keep the harness's result cache under ``out/cache``
    """

    missions: int = 16
    sets: tuple[str, ...] | None = None
    solvers: str = DEFAULT_SOLVERS
    exact_max_n: int = 15
    batch_size: int = 64
    device: str = "auto"
    cache: bool = True

    def command(self, model: str, out: str | os.PathLike) -> str:
        """The ``rf-sb3 model card`` line that regenerates this card (options at their defaults left out)."""
        parts = ["rf-sb3 model card", model, f"--missions {self.missions}"]
        defaults = CardOptions()
        if self.sets is not None:
            parts.append(f"--sets {','.join(self.sets)}")
        for name in ("solvers", "exact_max_n", "batch_size", "device"):
            if getattr(self, name) != getattr(defaults, name):
                parts.append(f"--{name.replace('_', '-')} {getattr(self, name)}")
        parts.append(f"--out {Path(out).as_posix()}")
        return " ".join(parts)


def _fmt_ms(seconds: float) -> str:
    ms = 1000 * seconds
    return f"{ms:.2f} ms" if ms < 1000 else f"{ms / 1000:.2f} s"


def card_fields(info, path: Path) -> list[str]:
    """The card's metadata lines, from the model zip's ``ModelInfo``.

    :param info: the model's :class:`~rf_sb3.models.registry.ModelInfo`
    :param path: the model file
    """
    from rf_sb3.models.weights import file_sha256

    def show(value: object) -> str:
        return "not recorded" if value in (None, "") else str(value)

    budget = (
        f"{show(info.cpu_hours)} CPU-hours, {show(info.missions)} training missions"
        if info.cpu_hours is not None or info.missions is not None
        else "not recorded"
    )
    return [
        f"- **weights**: `{path.name}` ({path.stat().st_size / 1024:.0f} KiB, sha256 `{file_sha256(path)[:16]}`)",
        f"- **trained on**: regime `{info.regime}`, n = {info.n}; algorithm `{show(info.algo)}`",
        f"- **recipe**: {show(info.recipe)}",
        f"- **command**: `{info.command}`" if info.command else "- **command**: not recorded",
        f"- **zoo config**: `{info.zoo_config}`" if info.zoo_config else "- **zoo config**: not recorded",
        f"- **budget**: {budget}",
        f"- **learning curve**: `{info.learning_curve}`"
        if info.learning_curve
        else "- **learning curve**: not recorded",
        f"- **checkpoint chosen by**: {show(info.selection)}",
        f"- **planner env kwargs**: `{info.env_kwargs}`; policy kwargs: `{info.policy_kwargs}`",
        *([f"- **notes**: {info.notes}"] if info.notes else []),
    ]


def _check(model: str, opts: CardOptions) -> list:
    """The evaluation sets, after checking every option (before anything runs)."""
    from rf_sb3.benchmarking import eval_set, parse_spec
    from rf_sb3.benchmarking.datasets import EVAL_SETS

    if opts.missions < 1:
        raise ValueError(f"missions must be a positive integer, got {opts.missions}")
    for spec in (s.strip() for s in opts.solvers.split(",") if s.strip()):
        if parse_spec(spec)[0] not in SOLVERS:
            raise ValueError(f"solvers: {spec!r} is not a spec of one of {list(SOLVERS)}")
    return [eval_set(s) for s in opts.sets] if opts.sets else list(EVAL_SETS)


def model_card(model: str, out: str | os.PathLike, opts: CardOptions = CardOptions()) -> str:
    """Measure ``model``'s card and write it to ``out/card.md`` (and ``card.csv``, per-set tables).

    :param model: a shipped model name or a weights-only zip (a training checkpoint: export it first)
    :param out: the output folder
    :return: the card's markdown
    :raises ValueError: an unknown model, set or solver, a checkpoint, a bad count
    """
    import torch as th

    from rf_sb3.benchmarking import (
        make_method,
        parse_spec,
        run_benchmark,
        summarize,
        write_rows_csv,
        write_tables,
    )
    from rf_sb3.benchmarking.routeformer_method import RouteFormerMethod
    from rf_sb3.io.atomic import write_text_atomic
    from rf_sb3.models.registry import info as model_info
    from rf_sb3.models.registry import looks_like_name, resolve

    sets = _check(model, opts)
    path = resolve(model)
    meta = model_info(path)  # raises for a training checkpoint
    name = model if looks_like_name(model) else meta.name
    out = Path(out)
    solvers = [s.strip() for s in opts.solvers.split(",") if s.strip()]
    has_lkh = importlib.util.find_spec("elkai") is not None
    model_methods = [
        RouteFormerMethod(
            path, decode=d, refine=r, starts=k, batch_size=opts.batch_size, device=opts.device, label=lab
        )
        for lab, d, r, k in MODEL_ROWS
    ]
    backend = model_methods[0].planner("transit").backend
    notes: list[str] = []
    if backend.solved_heads:
        notes.append(
            f"solved heads {list(backend.solved_heads)}: the model decodes the order only and the Planner "
            "chooses those decision heads exactly by the mode DP, so `routeformer greedy` already has the "
            "exact modes (it equals greedy + mode_dp)"
        )
    rows = [
        "| set | method | mean cost | gap mean | gap max | = best | time / mission |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    csv_rows: list[dict] = []
    measured: dict[tuple[str, str], dict] = {}
    load = []
    for s in sets:
        missions = s.missions(opts.missions)
        specs = [x for x in solvers if parse_spec(x)[0] != "exact" or s.n <= opts.exact_max_n]
        if not has_lkh and any(parse_spec(x)[0] == "lkh" for x in specs):
            specs = [x for x in specs if parse_spec(x)[0] != "lkh"]
            notes.append(f"{s.name}: lkh skipped (the elkai package is not installed)")
        methods = [make_method(x) for x in specs]
        if missions[0].n_corners != backend.n_corners:
            notes.append(f"{s.name}: no model rows (the model takes {backend.n_corners}-corner areas)")
        else:
            methods += model_methods
            if s.n > backend.trained_areas:
                notes.append(
                    f"{s.name}: model rows beyond the size the model was trained at ({backend.trained_areas})"
                )
        result = run_benchmark(
            missions,
            methods,
            cost_model="transit",
            cache_dir=out / "cache" if opts.cache else None,
            dataset=f"{s.name}[:{len(missions)}]",
            progress=False,
        )
        load.append(os.getloadavg()[0])
        write_tables(result, out, stem=s.name)
        proven = int(result.proven_optimal().sum())
        for r in summarize(result):
            time_s = float(np.mean([x.time_s for x in result.results[r["method"]]]))
            measured[(s.name, r["method"])] = {**r, "time_s": time_s}
            rows.append(
                f"| {s.name} ({len(missions)}; {proven} proven opt.) | {r['method']} | {r['mean_cost']:.4f} "
                f"| {r['gap_mean_pct']:.2f} % | {r['gap_max_pct']:.2f} % | {r['best_count']} | {_fmt_ms(time_s)} |"
            )
            csv_rows.append(
                {
                    "set": s.name,
                    "missions": len(missions),
                    "proven_optimal": proven,
                    "method": r["method"],
                    "mean_cost": r["mean_cost"],
                    "gap_mean_pct": r["gap_mean_pct"],
                    "gap_max_pct": r["gap_max_pct"],
                    "best_count": r["best_count"],
                    "ms_per_mission": 1000 * time_s,
                }
            )
    device = backend.model.policy.device
    lines = [
        f"## Model `{name}`",
        "",
        *card_fields(meta, path),
        "",
        f"### Evaluation (`{opts.command(model, out)}`)",
        "",
        f"First {opts.missions} missions of each fixed evaluation set; cost model `transit`; gap = cost / "
        "best known − 1 per mission, best known = the best plan of the methods in the same set's rows "
        f"(proven optimal where `exact` ran, n ≤ {opts.exact_max_n}). Model time per mission = time of a "
        f"batch of up to {opts.batch_size} missions (decode + refine) / its size, on `{device}` with "
        f"{th.get_num_threads()} torch thread(s); solvers one mission at a time; 1-minute load average "
        f"{min(load):.2f}-{max(load):.2f}.",
        "",
        *rows,
    ]
    key_set = f"{meta.regime}_n{meta.n}"
    checked = [(lab, t) for lab, t in TARGETS.get(meta.regime, {}).items() if (key_set, lab) in measured]
    if checked:
        lines += ["", f"Targets on `{key_set}`:", ""]
        for lab, (gap, ms) in checked:
            r = measured[(key_set, lab)]
            ok = r["gap_mean_pct"] <= gap and (ms is None or 1000 * r["time_s"] <= ms)
            want = f"gap ≤ {gap} %" + (f" at ≤ {ms:.0f} ms" if ms is not None else "")
            lines.append(
                f"- {lab}: target {want}: {'met' if ok else 'MISSED'} ({r['gap_mean_pct']:.2f} %, {_fmt_ms(r['time_s'])})"
            )
    if notes:
        lines += ["", "Notes:", "", *[f"- {x}" for x in notes]]
    text = "\n".join(lines) + "\n"
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / "card.md", text)
    write_rows_csv(csv_rows, out / "card.csv")
    return text
