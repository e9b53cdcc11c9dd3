"""Config plumbing of a trial: nested merges, dotted keys, pinned search dimensions.

A search dimension is named by the dotted path of the config key it sets (``"learning_rate"``,
``"baseline_kwargs.alpha"``, ``"policy_kwargs.embed_dim"``). A fixed hyper-parameter given by the
user (``--params policy_kwargs:{embed_dim: 16}``) whose dotted path names a dimension *pins* it:
:class:`PinnedTrial` answers that dimension with the fixed value instead of asking the sampler, so
the study searches only the other dimensions and the trial's ``params`` list only searched ones.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import optuna

from rf_sb3.train_config import deep_merge

__all__ = ["PinnedTrial", "deep_merge", "flatten", "merged_env_kwargs", "unflatten"]


def flatten(config: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"a": {"b": 1}, "c": 2}`` → ``{"a.b": 1, "c": 2}`` (leaves only).

    :param config: a nested mapping
    :param prefix: prepended to every key (used by the recursion)
    """
    out: dict[str, Any] = {}
    for key, value in config.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping) and value:
            out.update(flatten(value, f"{name}."))
        else:
            out[name] = value
    return out


def unflatten(flat: Mapping[str, Any]) -> dict[str, Any]:
    """``{"a.b": 1, "c": 2}`` → ``{"a": {"b": 1}, "c": 2}``.

    :param flat: dotted keys
    :raises ValueError: when a key is both a leaf and a prefix of another key
    """
    out: dict[str, Any] = {}
    for name, value in flat.items():
        *parents, leaf = name.split(".")
        node = out
        for part in parents:
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ValueError(f"key {name!r} goes below {part!r}, which is already a value")
            node = child
        if isinstance(node.get(leaf), dict):
            raise ValueError(f"key {name!r} is a value and also a group of other keys")
        node[leaf] = value
    return out


class PinnedTrial:
    """An Optuna trial whose pinned dimensions return fixed values without being sampled.

    Search-space functions call ``suggest_float``, ``suggest_int`` and ``suggest_categorical`` on it
    as on an ``optuna.Trial``; everything else (``number``, ``report``, ``set_user_attr``, ...) goes
    to the wrapped trial.

    :param trial: the Optuna trial
    :param pinned: dimension name → fixed value
    """

    def __init__(self, trial: optuna.Trial, pinned: Mapping[str, Any]) -> None:
        self.trial = trial
        self.pinned = dict(pinned)
        #: the pinned dimensions a search space actually asked for
        self.used: dict[str, Any] = {}

    def _pin(self, name: str) -> tuple[bool, Any]:
        if name in self.pinned:
            self.used[name] = self.pinned[name]
            return True, self.pinned[name]
        return False, None

    def suggest_float(self, name: str, low: float, high: float, *, log: bool = False) -> float:
        """:param name: the dimension (a dotted config path)"""
        hit, value = self._pin(name)
        return value if hit else self.trial.suggest_float(name, low, high, log=log)

    def suggest_int(self, name: str, low: int, high: int, *, log: bool = False) -> int:
        """:param name: the dimension (a dotted config path)"""
        hit, value = self._pin(name)
        return value if hit else self.trial.suggest_int(name, low, high, log=log)

    def suggest_categorical(self, name: str, choices: Sequence[Any]) -> Any:
        """:param name: the dimension (a dotted config path)"""
        hit, value = self._pin(name)
        return value if hit else self.trial.suggest_categorical(name, list(choices))

    def __getattr__(self, attr: str) -> Any:
        return getattr(self.trial, attr)


def merged_env_kwargs(
    base: Mapping[str, Any], fixed: Mapping[str, Any], env_kwargs: Mapping[str, Any] | None
) -> dict[str, Any]:
    """The env keyword arguments of a study: the base config's, then the fixed ones, then ``env_kwargs``.

    :param base: the base config entry
    :param fixed: the fixed hyper-parameters
    :param env_kwargs: the study's env keyword arguments
    """
    return {
        **dict(base.get("env_kwargs") or {}),
        **dict(fixed.get("env_kwargs") or {}),
        **dict(env_kwargs or {}),
    }
