"""Optuna samplers and pruners by name, and the per-worker sampler seed of :func:`tuning.study.run_study`."""

from __future__ import annotations

import os

import numpy as np
import optuna

SAMPLERS: tuple[str, ...] = ("tpe", "random")
PRUNERS: tuple[str, ...] = ("median", "halving", "none")


def make_sampler(
    sampler: str | optuna.samplers.BaseSampler, seed: int | None, constant_liar: bool = False
) -> optuna.samplers.BaseSampler:
    """``"tpe"`` (multivariate TPE, 5 random start-up trials) or ``"random"``, or a sampler instance.

    :param sampler: a name in :data:`SAMPLERS` or an Optuna sampler
    :param seed: the sampler's seed
    :param constant_liar: TPE treats running trials as bad ones (for several workers on one study)
    """
    if isinstance(sampler, optuna.samplers.BaseSampler):
        return sampler
    if sampler == "tpe":
        return optuna.samplers.TPESampler(
            seed=seed, n_startup_trials=5, multivariate=True, constant_liar=constant_liar
        )
    if sampler == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    raise ValueError(f"unknown sampler {sampler!r}; choose one of {list(SAMPLERS)}")


def make_pruner(pruner: str | optuna.pruners.BasePruner, n_timesteps: int) -> optuna.pruners.BasePruner:
    """``"median"`` (after 5 trials, from a third of the budget on, as rl-zoo), ``"halving"``,
    ``"none"``, or a pruner instance.

    :param pruner: a name in :data:`PRUNERS` or an Optuna pruner
    :param n_timesteps: env steps per trial (reports are made at env-step counts)
    """
    if isinstance(pruner, optuna.pruners.BasePruner):
        return pruner
    if pruner == "median":
        return optuna.pruners.MedianPruner(n_startup_trials=5, n_warmup_steps=n_timesteps // 3)
    if pruner == "halving":
        return optuna.pruners.SuccessiveHalvingPruner()
    if pruner == "none":
        return optuna.pruners.NopPruner()
    raise ValueError(f"unknown pruner {pruner!r}; choose one of {list(PRUNERS)}")


def sampler_seed(seed: int, n_existing: int, worker: int, shared: bool) -> int:
    """The sampler seed of one worker: differs per worker and per call, so no draws repeat.

    In-memory studies (``shared=False``) always start empty, so the seed depends on ``seed`` only
    and a run is reproducible. Stored studies mix in the number of trials already in the study (a
    resumed study draws new points), the worker index and the process id (two processes started at
    once on one study draw different points).

    :param seed: the study's ``seed``
    :param n_existing: trials in the study when the worker starts
    :param worker: the worker's index (0 for a single process)
    :param shared: whether the study is stored (several processes may share it)
    """
    words = [int(seed), int(n_existing), int(worker)] + ([os.getpid()] if shared else [])
    return int(np.random.SeedSequence(words).generate_state(1)[0])
