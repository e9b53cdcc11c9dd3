"""Optuna hyper-parameter search for RouteFormer, on top of ``rf_sb3`` training.

``tuning`` imports ``rf_sb3``; ``rf_sb3`` never imports ``tuning`` (only the ``rf-sb3 tune``
command does, when it runs). See ``docs/tuning.md``.

>>> from tuning import run_study
>>> result = run_study("reinforce", n_trials=20, n_timesteps=200_000, env_kwargs={"n_areas": 10})
"""

from tuning.evaluation import Validator
from tuning.objective import Objective
from tuning.search_spaces import SEARCH_SPACES, sample_ppo_mask, sample_reinforce, search_space
from tuning.storage import StorageError, open_storage
from tuning.study import PRUNERS, SAMPLERS, StudyResult, run_study, sampler_seed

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
