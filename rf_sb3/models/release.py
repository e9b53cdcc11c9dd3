"""Release tooling behind ``rf-sb3 model``: average checkpoints, label a model's own best plans,
choose a checkpoint on validation missions, and draw a learning curve.

Each function takes plain arguments and raises :class:`ValueError` naming what is wrong; the
command line (:mod:`rf_sb3.cli.model`) only parses and prints. Checkpoints are training files
(SB3 ``model.save``): reading one unpickles it, so the functions that read checkpoints take
``trusted`` and refuse an untrusted checkpoint (``docs/security.md``); weights-only zips need no
trust.

- :func:`average_checkpoints`: the (weighted) mean policy of several checkpoints of one run, the
  rest (optimizer, counters, label position, RNG) from the last, so the result loads, plans,
  exports and resumes like it. Averaging the late checkpoints of a run at a small learning rate
  is "stochastic weight averaging" (Izmailov et al., 2018); weights ``1, 2`` on a warm start's
  starting weights and a fine-tuned checkpoint give ``θ0 + 2/3 (θ1 − θ0)`` ("WiSE-FT", Wortsman
  et al., 2022).
- :func:`make_labels` / :func:`merge_labels`: imitation labels from a solved-heads model's own
  best plans (self-improvement: Pirnay & Grimm 2024; Luo et al. 2024), each rotated to start at
  the area the model's greedy rollout visits first (a closed tour costs the same from any start).
- :func:`select_checkpoint`: every candidate plans validation missions that no evaluation table
  uses, three ways (:data:`DECODES`); the lowest mean gap of one decode wins, among the candidates
  that meet every cap.
- :func:`plot_curve`: a learning curve from any CSV with a header (SB3's ``progress.csv``).
"""

from __future__ import annotations

import csv
import math
import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from envs import Plan

#: the decodes a checkpoint is graded with: label -> ``Planner.plan`` options
DECODES: dict[str, dict[str, str]] = {
    "greedy": {"decode": "greedy"},
    "greedy+mode_dp": {"decode": "greedy", "refine": "mode_dp"},
    "symmetry+mode_dp": {"decode": "symmetry", "refine": "mode_dp"},
}


def _existing(paths: Sequence[str | os.PathLike], what: str) -> list[Path]:
    out = [Path(p) for p in paths]
    for p in out:
        if not p.is_file():
            raise ValueError(f"{what} {str(p)!r} does not exist")
    return out


# --------------------------------------------------------------------------- averaging
def average_state_dicts(states: list[dict], names: list[str], weights: Sequence[float] | None = None) -> dict:
    """The (weighted) mean of each floating-point tensor over ``states``; other tensors from the last.

    :param states: policy ``state_dict``s of the same architecture
    :param names: the checkpoints' names, for the error messages
    :param weights: one non-negative weight per state, not all zero (normalized); ``None``: equal
    :raises ValueError: a key or a shape differs between two checkpoints, or bad weights
    """
    import torch as th

    weights = [1.0] * len(states) if weights is None else list(weights)
    if len(weights) != len(states):
        raise ValueError(f"{len(weights)} weights for {len(states)} checkpoints")
    if any(w < 0 for w in weights) or sum(weights) <= 0:
        raise ValueError(f"weights must be >= 0 and not all 0, got {weights}")
    w = th.tensor(weights, dtype=th.float64) / sum(weights)
    first = states[0]
    for state, name in zip(states[1:], names[1:]):
        if state.keys() != first.keys():
            diff = sorted(set(state) ^ set(first))
            raise ValueError(f"{name}: its policy has other parameters than {names[0]}'s: {diff[:5]}")
        for key, value in state.items():
            if value.shape != first[key].shape:
                raise ValueError(
                    f"{name}: {key} has shape {tuple(value.shape)}, {names[0]} {tuple(first[key].shape)}"
                )
    out = {}
    for key, last in states[-1].items():
        if last.is_floating_point():
            stacked = th.stack([s[key].double() for s in states])
            out[key] = th.tensordot(w, stacked, dims=1).to(last.dtype)
        else:
            out[key] = last.clone()
    return out


def average_checkpoints(
    checkpoints: Sequence[str | os.PathLike],
    out: str | os.PathLike,
    weights: Sequence[float] | None = None,
    trusted: bool = False,
) -> Path:
    """Write the checkpoint whose policy is the (weighted) mean of ``checkpoints``' policies.

    :param checkpoints: at least two checkpoint zips of one run (same architecture), oldest first
    :param out: the averaged checkpoint to write (atomically; nothing is left on an error)
    :param weights: one per checkpoint (see :func:`average_state_dicts`); ``None``: equal
    :param trusted: the checkpoints are your own: reading them unpickles them
    :return: ``out``
    :raises ValueError: fewer than two checkpoints, a missing file, another architecture, bad weights
    """
    from rf_sb3.io.atomic import save_model_atomic
    from rf_sb3.models.loading import load_model

    paths = _existing(checkpoints, "checkpoint")
    if len(paths) < 2:
        raise ValueError(f"give at least two checkpoints to average, got {len(paths)}")
    models = [load_model(p, device="cpu", trusted=trusted) for p in paths]
    names = [p.name for p in paths]
    averaged = average_state_dicts([m.policy.state_dict() for m in models], names, weights)
    last = models[-1]
    last.policy.load_state_dict(averaged)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    save_model_atomic(last, out)
    return out


# --------------------------------------------------------------------------- labels
def rotate_to(plan: Plan, first: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``plan``'s order, entry corners and patterns started at area ``first`` (a closed tour).

    :param plan: a plan whose order visits ``first``
    :param first: the area the rotated order starts at
    """
    order = np.asarray(plan.order, dtype=np.int64)
    hits = np.flatnonzero(order == first)
    if hits.size == 0:
        raise ValueError(f"area {first} is not in the plan's order")
    shift = int(hits[0])
    return tuple(np.roll(np.asarray(a, dtype=np.int64), -shift) for a in (order, plan.corners, plan.patterns))


def make_labels(
    model: str,
    out: str | os.PathLike,
    *,
    regime: str = "paper",
    n: int = 20,
    seed: int = 9100,
    chunks: int = 10,
    first_chunk: int = 0,
    chunk_size: int = 1024,
    decode: str = "symmetry",
    starts: int = 4,
    sweep_width: float = 0.01,
    log: Callable[[str], None] | None = print,
) -> int:
    """Imitation labels from ``model``'s own best plans, written to the label file ``out``.

    Chunk ``c`` draws ``chunk_size`` missions with ``envs.generators.make_corners(regime, n,
    chunk_size, default_rng([seed, c]))`` (the stream of ``Imitation``'s solver labels with its own
    seed: keep it apart from the validation seeds 5020 / 5220 and the evaluation sets' 3000 + i),
    plans them with ``Planner.plan(decode=decode, starts=starts, refine="mode_dp")`` and keeps each
    plan rotated to start at the model's greedy first area. ``out`` is rewritten atomically after
    every chunk, so an interrupted run keeps the chunks done so far.

    :param model: a shipped model name or a model zip with solved heads
    :param out: the label file (``Imitation(label_file=...)``, ``rf-sb3 train --params label_file:...``)
    :param log: called with one line per chunk (``None``: silent)
    :return: the number of labels written
    :raises ValueError: a model without solved heads, or a bad count
    """
    from envs import Mission
    from envs.generators import make_corners
    from rf_sb3.algos.label_file import LabelBatch, save_labels
    from rf_sb3.planner import Planner

    for name, value in (("chunks", chunks), ("chunk_size", chunk_size), ("starts", starts)):
        if value < 1:
            raise ValueError(f"{name} must be a positive integer, got {value}")
    if first_chunk < 0:
        raise ValueError(f"first_chunk must be >= 0, got {first_chunk}")
    planner = Planner.load(model)
    if not planner.backend.solved_heads:
        raise ValueError(
            f"model {model!r}: the labels rotate plans freely, which needs a model with solved heads"
        )
    batches: list[LabelBatch] = []
    t0 = time.time()
    for c in range(first_chunk, first_chunk + chunks):
        corners = np.asarray(
            make_corners(regime, n, chunk_size, np.random.default_rng([seed, c])), dtype=np.float64
        )
        missions = [Mission(x, sweep_width=sweep_width, validate=False) for x in corners]
        greedy = planner.plan(missions)
        best = planner.plan(missions, decode=decode, starts=starts, refine="mode_dp")
        rows = [rotate_to(p, int(g.order[0])) for p, g in zip(best, greedy)]
        batches.append(
            LabelBatch(
                corners,
                np.stack([r[0] for r in rows]),
                np.stack([r[1] for r in rows]),
                np.stack([r[2] for r in rows]),
                np.array([p.cost for p in best]),
            )
        )
        save_labels(out, LabelBatch.concat(batches), sweep_width, planner.cost_model)
        if log is not None:
            done = len(batches) * chunk_size
            gain = np.mean([g.cost / p.cost - 1 for g, p in zip(greedy, best)]) * 100
            log(
                f"chunk {c}: {done} labels, {(time.time() - t0) / done * 1e3:.1f} ms/label, greedy is "
                f"{gain:.2f} % above the label on average"
            )
    return len(batches) * chunk_size


def merge_labels(out: str | os.PathLike, inputs: Sequence[str | os.PathLike]) -> int:
    """Concatenate label files of the same sweep width and cost model into ``out``.

    :return: the number of labels written
    :raises ValueError: no input, a missing file, or files that differ in sweep width or cost model
    """
    from rf_sb3.algos.label_file import LabelBatch, load_labels, save_labels

    paths = _existing(inputs, "label file")
    if not paths:
        raise ValueError("give at least one label file to merge")
    loaded = [load_labels(p) for p in paths]
    if len({(s, c) for _, s, c in loaded}) != 1:
        raise ValueError("the label files differ in sweep width or cost model")
    labels = LabelBatch.concat([b for b, _, _ in loaded])
    save_labels(out, labels, loaded[0][1], loaded[0][2])
    return len(labels)


# --------------------------------------------------------------------------- selection
def parse_cap(text: str) -> tuple[str, float]:
    """``"symmetry+mode_dp:0.5"`` → ``("symmetry+mode_dp", 0.5)``: a decode of :data:`DECODES`, percent.

    :raises ValueError: naming the cap
    """
    decode, sep, value = text.rpartition(":")
    if not sep or decode not in DECODES:
        raise ValueError(f"cap {text!r}: expected DECODE:PERCENT with DECODE one of {sorted(DECODES)}")
    try:
        return decode, float(value)
    except ValueError:
        raise ValueError(f"cap {text!r}: {value!r} is not a number") from None


def select_checkpoint(
    candidates: Sequence[str | os.PathLike],
    *,
    regime: str = "paper",
    n: int = 20,
    count: int = 256,
    seed: int = 5020,
    reference: str = "local_search",
    rule: str = "symmetry+mode_dp",
    caps: Sequence[tuple[str, float]] = (),
    trusted: bool = False,
) -> tuple[str, list[dict], Path]:
    """Grade every candidate on validation missions and choose one.

    Validation missions: ``envs.make_missions(regime, n, count, seed)`` (default seed 5020; the
    evaluation sets use 3000 + index). Gap = cost / ``reference``'s cost − 1 per mission, averaged.
    The rule: the lowest mean gap of ``rule`` among the candidates that meet every cap (decode,
    percent); when none does, the report says so and the rule picks among all.

    :param candidates: checkpoints or weights-only zips
    :param trusted: the checkpoints are your own: reading them unpickles them
    :return: the markdown report, one row per candidate and decode, and the chosen file
    :raises ValueError: a missing file, an unknown rule, a bad count
    """
    import torch as th

    import envs
    from rf_sb3.planner import Planner
    from rf_sb3.solvers import solve

    paths = _existing(candidates, "candidate")
    if not paths:
        raise ValueError("give at least one candidate")
    if rule not in DECODES:
        raise ValueError(f"rule {rule!r}: expected one of {sorted(DECODES)}")
    if count < 1:
        raise ValueError(f"count must be a positive integer, got {count}")
    th.set_num_threads(1)
    missions = envs.make_missions(regime, n, count, seed=seed)
    load0 = os.getloadavg()[0]
    ref = np.array([solve(m, reference, seed=0).cost for m in missions])
    rows: list[dict] = []
    gaps: dict[tuple[Path, str], float] = {}
    for path in paths:
        planner = Planner.load(path, trusted=trusted)
        for label, opts in DECODES.items():
            t0 = time.perf_counter()
            plans = planner.plan(missions, **opts)
            ms = (time.perf_counter() - t0) / len(missions) * 1e3
            gap = np.array([pl.cost for pl in plans]) / ref - 1.0
            gaps[(path, label)] = float(gap.mean())
            rows.append(
                {
                    "candidate": path.name,
                    "decode": label,
                    "gap_mean_pct": 100 * float(gap.mean()),
                    "gap_max_pct": 100 * float(gap.max()),
                    "ms_per_mission": ms,
                }
            )
    capped = [q for q in paths if all(gaps[(q, d)] <= pct / 100 for d, pct in caps)]
    cap_text = ", ".join(f"{d} ≤ {pct:g} %" for d, pct in caps)
    best = min(capped or paths, key=lambda q: gaps[(q, rule)])
    among = f" among those with {cap_text}" if capped and cap_text else ""
    none_met = f"No candidate meets {cap_text}; chosen among all. " if cap_text and not capped else ""
    text = "\n".join(
        [
            f"Validation: {count} `{regime}` missions, n = {n}, seed {seed}; gap to `{reference}`; "
            f"batched planning, ms per mission; 1 torch thread; load {load0:.1f} → {os.getloadavg()[0]:.1f}.",
            "",
            "| candidate | decode | mean gap | worst gap | ms / mission |",
            "|---|---|---:|---:|---:|",
            *(
                f"| `{r['candidate']}` | {r['decode']} | {r['gap_mean_pct']:.2f} % | {r['gap_max_pct']:.2f} % "
                f"| {r['ms_per_mission']:.1f} |"
                for r in rows
            ),
            "",
            f"{none_met}Chosen by the lowest mean {rule} gap{among}: `{best.name}` "
            f"({100 * gaps[(best, rule)]:.2f} %).",
        ]
    )
    return text, rows, best


# --------------------------------------------------------------------------- curves
def read_xy(path: str | os.PathLike, x: str, y: str) -> tuple[list[float], list[float]]:
    """The ``(x, y)`` columns of a CSV with a header, skipping rows with an empty or NaN ``y``.

    :raises ValueError: a missing column, or a column with no values
    """
    path = Path(path)
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        for col in (x, y):
            if col not in (reader.fieldnames or []):
                raise ValueError(f"{path}: no column {col!r}; columns: {reader.fieldnames}")
        xs, ys = [], []
        for row in reader:
            if row[y] in ("", None) or math.isnan(float(row[y])):
                continue
            xs.append(float(row[x]))
            ys.append(float(row[y]))
    if not xs:
        raise ValueError(f"{path}: column {y!r} has no values")
    return xs, ys


def plot_curve(
    csv_path: str | os.PathLike,
    x: str,
    ys: Sequence[str],
    out: str | os.PathLike,
    *,
    title: str = "",
    xlabel: str | None = None,
    ylabel: str | None = None,
    references: Sequence[tuple[float, str]] = (),
) -> int:
    """Draw one line per column of ``ys`` against ``x`` into the PNG ``out``.

    :param references: horizontal lines ``(value, label)`` (e.g. a solver's cost on the same set)
    :return: the number of points drawn
    :raises ValueError: a missing or empty column
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not ys:
        raise ValueError("give at least one y column")
    series = {y: read_xy(csv_path, x, y) for y in ys}
    fig, ax = plt.subplots(figsize=(6, 3.6))
    for y, (xs, values) in series.items():
        ax.plot(xs, values, marker=".", label=y)
    x0 = min(xs[0] for xs, _ in series.values())
    for value, label in references:
        ax.axhline(value, linestyle="--", linewidth=1, color="grey")
        ax.annotate(label or f"{value:g}", (x0, value), fontsize=8, va="bottom")
    ax.set_xlabel(xlabel or x)
    ax.set_ylabel(ylabel or ",".join(ys))
    ax.set_title(title, fontsize=10)
    if len(series) > 1:
        ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return sum(len(xs) for xs, _ in series.values())
