"""Optuna hyper-parameter search for RouteFormer, on top of ``rf_sb3`` training.

``tuning`` imports ``rf_sb3``; ``rf_sb3`` never imports ``tuning`` (only the ``rf-sb3 tune``
command does, when it runs). See ``docs/tuning.md``.

>>> from tuning import run_study
>>> result = run_study("reinforce", n_trials=20, n_timesteps=200_000, env_kwargs={"n_areas": 10})
"""

import importlib
from typing import Any

_LAZY = {
    "Validator": "tuning.evaluation",
    "Objective": "tuning.objective",
    "SEARCH_SPACES": "tuning.search_spaces",
    "sample_ppo_mask": "tuning.search_spaces",
    "sample_reinforce": "tuning.search_spaces",
    "search_space": "tuning.search_spaces",
    "StorageError": "tuning.storage",
    "open_storage": "tuning.storage",
    "PRUNERS": "tuning.samplers",
    "SAMPLERS": "tuning.samplers",
    "StudyResult": "tuning.study",
    "run_study": "tuning.study",
    "sampler_seed": "tuning.samplers",
}


def __getattr__(name: str) -> Any:
    """Names are imported on first use, so ``tuning.storage`` alone does not import torch."""
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'tuning' has no attribute {name!r}")


__all__ = [
    "PRUNERS",
    "SAMPLERS",
    "SEARCH_SPACES",
    "Objective",
    "StorageError",
    "StudyResult",
    "Validator",
    "open_storage",
    "run_study",
    "sample_ppo_mask",
    "sample_reinforce",
    "sampler_seed",
    "search_space",
]
