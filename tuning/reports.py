"""A study's outputs: the best trial as an rl-zoo style YAML entry, the trials as CSV and Markdown.

Both files are written atomically (``rf_sb3.io.atomic``): a reader sees the old file or the new
one, never a partial one.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import optuna
import yaml

from envs import ENV_ID
from rf_sb3.io.atomic import write_text_atomic
from tuning.storage import retried_trial_number

#: user attributes shown as CSV columns (after number, state, value, duration)
ATTR_COLUMNS: tuple[str, ...] = ("val_cost", "val_gap", "timesteps", "notes", "error")


def best_yaml_text(trial: optuna.trial.FrozenTrial, study_name: str, algo: str, metric: str) -> str:
    """The YAML file of a trial's config: ``{ENV_ID: config}`` with a comment header.

    :param trial: a finished trial whose user attribute ``"config"`` holds its entry
    :param study_name: the study's name (for the header)
    :param algo: the algorithm name (for the header and the usage line)
    :param metric: what the value is (``"mean gap to local_search"``, ``"mean cost"``)
    :raises ValueError: when the trial has no stored config
    """
    config = trial.user_attrs.get("config")
    if not isinstance(config, dict):
        raise ValueError(f"trial {trial.number} has no stored config (user attribute 'config')")
    stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    notes = trial.user_attrs.get("notes") or []
    lines = [
        f"# Best {algo} hyper-parameters of Optuna study {study_name!r} ({stamp}).",
        f"# Trial {trial.number}: {metric} = {trial.value:.6g} after {config.get('n_timesteps')} env steps.",
        "# n_timesteps is the tuning budget; give a full run its own with -n:",
        f"#   rf-sb3 train --algo {algo} --conf <this file> -n <env steps>",
    ]
    lines += [f"# adjusted to the env: {note}" for note in notes]
    body = yaml.safe_dump({ENV_ID: config}, sort_keys=False, default_flow_style=False)
    return "\n".join(lines) + "\n" + body


def write_best_yaml(
    path: str | Path, trial: optuna.trial.FrozenTrial, study_name: str, algo: str, metric: str
) -> Path:
    """Write :func:`best_yaml_text` to ``path`` atomically.

    :param path: the ``.yml`` file
    :return: ``path``
    """
    path = Path(path)
    write_text_atomic(path, best_yaml_text(trial, study_name, algo, metric))
    return path


def _cell(value: Any) -> Any:
    if isinstance(value, list):
        return "; ".join(str(v) for v in value)
    if isinstance(value, float) and not math.isfinite(value):
        return ""
    return "" if value is None else value


def trial_rows(trials: Sequence[optuna.trial.FrozenTrial]) -> tuple[list[str], list[list[Any]]]:
    """Header and rows: number, state, value, duration, ``retry_of`` (the number of the failed trial a
    retry re-runs with the same parameters, empty otherwise), one column per searched dimension,
    attributes.

    :param trials: the study's trials
    """
    params = sorted({name for t in trials for name in t.params})
    header = ["number", "state", "value", "duration_s", "retry_of", *params, *ATTR_COLUMNS]
    rows = []
    for t in trials:
        duration = t.duration.total_seconds() if t.duration is not None else None
        row = [t.number, t.state.name, t.value, None if duration is None else round(duration, 2)]
        row.append(retried_trial_number(t))  # the failed trial (killed worker) this one re-runs
        row += [t.params.get(p) for p in params]
        row += [t.user_attrs.get(a) for a in ATTR_COLUMNS]
        rows.append([_cell(v) for v in row])
    return header, rows


def write_trials_csv(path: str | Path, trials: Sequence[optuna.trial.FrozenTrial]) -> Path:
    """Write every trial as one CSV row (:func:`trial_rows`), atomically.

    :param path: the ``.csv`` file
    :return: ``path``
    """
    header, rows = trial_rows(trials)
    buf = io.StringIO()
    writer = csv.writer(buf)
    writer.writerow(header)
    writer.writerows(rows)
    write_text_atomic(Path(path), buf.getvalue())
    return Path(path)


def markdown_table(trials: Sequence[optuna.trial.FrozenTrial], top: int = 10) -> str:
    """The ``top`` completed trials, best first, as a Markdown table.

    :param trials: the study's trials
    :param top: completed trials to list
    """
    done = sorted((t for t in trials if t.state.name == "COMPLETE"), key=lambda t: t.value)[:top]
    header, rows = trial_rows(done)
    keep = [i for i, h in enumerate(header) if h not in ("notes", "error")]
    out = ["| " + " | ".join(header[i] for i in keep) + " |", "|" + "---|" * len(keep)]
    for row in rows:
        cells = [f"{row[i]:.4g}" if isinstance(row[i], float) else str(row[i]) for i in keep]
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out)
