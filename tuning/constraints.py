"""Make a sampled trial config valid for its env and budget; every change is reported as a note.

* REINFORCE: ``baseline_kwargs`` keeps only the options the chosen baseline takes (the shipped
  YAML's rollout options are dropped when the critic is sampled); the shared baseline's
  ``n_rollouts`` is at most ``n_areas`` and its groups (``n_rollouts * augment`` rows per mission)
  divide ``n_envs``, which counts env rows; unless fixed by the user, ``epoch_size`` is the missions of
  one evaluation chunk (so the rollout baseline's epoch-end test runs within the tuning budget),
  and it is never below ``n_envs``.
* MaskablePPO: ``batch_size`` is at most the rollout size ``n_steps * n_envs``.
"""

from __future__ import annotations

import copy
import inspect
from collections.abc import Mapping
from typing import Any

from rf_sb3.algos.baselines import (
    Baseline,
    CriticBaseline,
    ExponentialBaseline,
    RolloutBaseline,
    SharedBaseline,
)

_BASELINE_CLASSES: dict[str, type[Baseline]] = {
    "none": Baseline,
    "exponential": ExponentialBaseline,
    "rollout": RolloutBaseline,
    "critic": CriticBaseline,
    "shared": SharedBaseline,
}


def _options(cls: type) -> set[str]:
    params = inspect.signature(cls.__init__).parameters
    return {p for p in params if p != "self"}


def _fit_shared(kwargs: dict[str, Any], n_areas: int, n_envs: int, notes: list[str]) -> None:
    """``n_rollouts`` at most ``n_areas``, then the largest value whose groups of ``n_rollouts *
    augment`` rows divide ``n_envs`` (``n_envs`` counts rows); left as it is when none does (the
    baseline or REINFORCE then says why)."""
    want = int(kwargs.get("n_rollouts", 8))
    augment = kwargs.get("augment", 1)
    if want > n_areas:
        notes.append(f"baseline_kwargs.n_rollouts {want} -> {n_areas} (n_areas)")
        want = kwargs["n_rollouts"] = n_areas
    if not isinstance(augment, int) or augment < 1:
        return
    least = 2 if augment == 1 else 1
    fits = [d for d in range(least, want + 1) if n_envs % (d * augment) == 0]
    if fits and fits[-1] != want:
        notes.append(
            f"baseline_kwargs.n_rollouts {want} -> {fits[-1]} (n_rollouts * augment={augment} rows "
            f"per mission must divide n_envs={n_envs})"
        )
        kwargs["n_rollouts"] = fits[-1]


def _fit_reinforce(
    config: dict[str, Any], n_areas: int, chunk_steps: int, fixed: Mapping[str, Any], notes: list[str]
) -> None:
    baseline = config.get("baseline", "rollout")
    kwargs = dict(config.get("baseline_kwargs") or {})
    cls = _BASELINE_CLASSES.get(baseline)
    if cls is not None:  # an unknown name is left for make_baseline to reject by name
        dropped = sorted(set(kwargs) - _options(cls))
        if dropped:
            notes.append(f"baseline_kwargs {dropped} dropped: not options of the {baseline!r} baseline")
            kwargs = {k: v for k, v in kwargs.items() if k not in dropped}
    n_envs = int(config.get("n_envs", 1))
    if baseline == "shared":
        _fit_shared(kwargs, n_areas, n_envs, notes)
    config["baseline_kwargs"] = kwargs
    if "epoch_size" not in fixed:
        epoch = max(n_envs, (chunk_steps // n_areas) // n_envs * n_envs)
        if config.get("epoch_size") != epoch:
            notes.append(f"epoch_size {config.get('epoch_size')} -> {epoch} (missions per evaluation chunk)")
        config["epoch_size"] = epoch
    elif int(config["epoch_size"]) < n_envs:
        notes.append(f"epoch_size {config['epoch_size']} -> {n_envs} (at least n_envs)")
        config["epoch_size"] = n_envs


def _fit_ppo(config: dict[str, Any], notes: list[str]) -> None:
    rollout = int(config.get("n_steps", 2048)) * int(config.get("n_envs", 1))
    if "batch_size" in config and int(config["batch_size"]) > rollout:
        notes.append(f"batch_size {config['batch_size']} -> {rollout} (n_steps * n_envs)")
        config["batch_size"] = rollout


def fit_config(
    algo: str, config: Mapping[str, Any], n_areas: int, chunk_steps: int, fixed: Mapping[str, Any]
) -> tuple[dict[str, Any], list[str]]:
    """The config adjusted to its env and budget.

    :param algo: ``"reinforce"`` or ``"ppo_mask"`` (other names are returned unchanged)
    :param config: the merged trial config (not modified)
    :param n_areas: areas per mission of the env
    :param chunk_steps: env steps between two evaluations
    :param fixed: the user's fixed hyper-parameters (top-level keys)
    :return: ``(config, notes)``, one note per change
    """
    out = copy.deepcopy(dict(config))
    notes: list[str] = []
    if algo == "reinforce":
        _fit_reinforce(out, n_areas, chunk_steps, fixed, notes)
    elif algo == "ppo_mask":
        _fit_ppo(out, notes)
    return out, notes
