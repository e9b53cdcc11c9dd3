"""Search spaces: per algorithm, ``(trial) -> dict`` of hyper-parameter overrides.

The returned dict is nested like a config entry of ``zoo_configs/<algo>.yml`` and is merged over
it (:func:`tuning.params.deep_merge`). Every dimension is named by the dotted path of the key it
sets, so a user's fixed hyper-parameter pins the dimension of the same path
(:class:`tuning.params.PinnedTrial`).

================  ==========================================================================
REINFORCE         ``learning_rate`` (log 1e-5..1e-3), ``n_envs`` (env rows per update: 32, 64,
                  128, 256), ``baseline`` (rollout, critic, shared, exponential) and its options
                  (rollout: ``alpha``, ``warmup_epochs``, ``warmup_beta``; critic:
                  ``learning_rate``; shared: ``n_rollouts``; exponential: ``beta``)
MaskablePPO       ``learning_rate``, ``n_steps`` (10..80), ``batch_size`` (64..512), ``n_epochs``
                  (1..10), ``ent_coef`` (log 1e-8..1e-1), ``gae_lambda`` (0.9..1.0)
both              ``policy_kwargs``: ``embed_dim`` (32, 64, 128), ``n_layers`` (1..3), ``norm``
================  ==========================================================================
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Protocol

from rf_sb3.policy.norm import NORMS


class Suggester(Protocol):
    """What a search space needs from a trial (``optuna.Trial`` or ``PinnedTrial``)."""

    def suggest_float(self, name: str, low: float, high: float, *, log: bool = False) -> float: ...

    def suggest_int(self, name: str, low: int, high: int, *, log: bool = False) -> int: ...

    def suggest_categorical(self, name: str, choices: Sequence[Any]) -> Any: ...


SearchSpace = Callable[[Suggester], dict[str, Any]]


def sample_policy_kwargs(trial: Suggester) -> dict[str, Any]:
    """Encoder size and normalization of ``RouteFormerPolicy``.

    :param trial: the trial
    :return: ``{"policy_kwargs": {...}}``
    """
    return {
        "policy_kwargs": {
            "embed_dim": trial.suggest_categorical("policy_kwargs.embed_dim", [32, 64, 128]),
            "n_layers": trial.suggest_int("policy_kwargs.n_layers", 1, 3),
            "norm": trial.suggest_categorical("policy_kwargs.norm", list(NORMS)),
        }
    }


def sample_baseline(trial: Suggester) -> dict[str, Any]:
    """REINFORCE baseline and the options of the chosen one (a conditional space).

    :param trial: the trial
    :return: ``{"baseline": name, "baseline_kwargs": {...}}``
    """
    baseline = trial.suggest_categorical("baseline", ["rollout", "critic", "shared", "exponential"])
    if baseline == "rollout":
        kwargs: dict[str, Any] = {
            "alpha": trial.suggest_categorical("baseline_kwargs.alpha", [0.01, 0.05, 0.1]),
            "warmup_epochs": trial.suggest_int("baseline_kwargs.warmup_epochs", 0, 2),
            "warmup_beta": trial.suggest_float("baseline_kwargs.warmup_beta", 0.5, 0.95),
        }
    elif baseline == "critic":
        kwargs = {"learning_rate": trial.suggest_float("baseline_kwargs.learning_rate", 1e-5, 1e-3, log=True)}
    elif baseline == "shared":
        kwargs = {"n_rollouts": trial.suggest_categorical("baseline_kwargs.n_rollouts", [2, 4, 8])}
    elif baseline == "exponential":
        kwargs = {"beta": trial.suggest_float("baseline_kwargs.beta", 0.5, 0.99)}
    else:  # a pinned baseline outside the searched ones: its options stay as configured
        kwargs = {}
    return {"baseline": baseline, "baseline_kwargs": kwargs}


def sample_reinforce(trial: Suggester) -> dict[str, Any]:
    """REINFORCE: learning rate, batch (``n_envs``), baseline and its options, encoder.

    :param trial: the trial
    """
    return {
        "learning_rate": trial.suggest_float("learning_rate", 1e-5, 1e-3, log=True),
        "n_envs": trial.suggest_categorical("n_envs", [32, 64, 128, 256]),
        **sample_baseline(trial),
        **sample_policy_kwargs(trial),
    }


def sample_ppo_mask(trial: Suggester) -> dict[str, Any]:
    """MaskablePPO: learning rate, rollout and update sizes, entropy bonus, GAE, encoder.

    :param trial: the trial
    """
    return {
        "learning_rate": trial.suggest_float("learning_rate", 1e-5, 1e-3, log=True),
        "n_steps": trial.suggest_categorical("n_steps", [10, 20, 40, 80]),
        "batch_size": trial.suggest_categorical("batch_size", [64, 128, 256, 512]),
        "n_epochs": trial.suggest_int("n_epochs", 1, 10),
        "ent_coef": trial.suggest_float("ent_coef", 1e-8, 0.1, log=True),
        "gae_lambda": trial.suggest_categorical("gae_lambda", [0.9, 0.95, 0.98, 0.99, 1.0]),
        **sample_policy_kwargs(trial),
    }


SEARCH_SPACES: dict[str, SearchSpace] = {"reinforce": sample_reinforce, "ppo_mask": sample_ppo_mask}


def search_space(algo: str) -> SearchSpace:
    """The search space of an algorithm name.

    :param algo: ``"reinforce"`` or ``"ppo_mask"``
    :raises ValueError: for an algorithm without a search space
    """
    if algo not in SEARCH_SPACES:
        raise ValueError(f"no search space for algorithm {algo!r}; choose one of {sorted(SEARCH_SPACES)}")
    return SEARCH_SPACES[algo]
