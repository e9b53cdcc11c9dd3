"""``run_study``: an Optuna study over one algorithm's search space, with its outputs on disk.

After every finished trial the study writes, atomically, ``<out_dir>/<study_name>_trials.csv``
(every trial) and, once a trial has completed, ``<out_dir>/<study_name>.yml``: the best trial's
full config as an rl-zoo style entry for ``RouteFormer/CoverageRouting-v0``, which
``rf-sb3 train --conf`` and ``python -m rf_sb3.zoo -conf`` read as they are.

Several processes can work on one stored study (``workers > 1``, or several ``rf-sb3 tune`` calls
on one ``storage``, :mod:`tuning.storage`): each worker's sampler gets its own seed
(:func:`tuning.samplers.sampler_seed`), so no worker repeats another's draws and a resumed study does not repeat
its first trials, while every trial's model is seeded with ``seed`` (so trials differ by their
hyper-parameters only). A worker that gets SIGTERM or SIGINT marks its running trial ``FAIL``
(``error: interrupted by SIGTERM``), queues a retry of it and exits; a worker killed outright is
found by its missing heartbeat and its trial is retried by a live worker.
"""

from __future__ import annotations

import re
import uuid
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import optuna
from optuna.trial import TrialState

from rf_sb3.train_config import algorithm_class, load_config, split_config
from tuning.evaluation import Validator, check_reference, env_config, reference_costs, validation_missions
from tuning.objective import Objective
from tuning.params import deep_merge, merged_env_kwargs
from tuning.samplers import make_pruner, make_sampler, sampler_seed
from tuning.search_spaces import search_space
from tuning.storage import (
    GRACE_PERIOD,
    HEARTBEAT_INTERVAL,
    MAX_RETRY,
    describe,
    open_storage,
)
from tuning.workers import Job, StorageSetup, best_trial, run_workers, work, write_outputs

#: validation missions are drawn with ``seed + VAL_SEED_OFFSET`` unless ``val_seed`` is given, so
#: they differ from the training missions REINFORCE draws with ``seed``
VAL_SEED_OFFSET = 1_000_003
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")


@dataclass
class StudyResult:
    """What :func:`run_study` leaves.

    :param study: the Optuna study (all its trials, earlier runs of a stored study included)
    :param best_trial: the best completed trial, ``None`` when none completed
    :param yaml_path: the best config's YAML, ``None`` when no trial completed
    :param csv_path: the trials' CSV
    :param metric: what a trial's value is
    """

    study: optuna.Study
    best_trial: optuna.trial.FrozenTrial | None
    yaml_path: Path | None
    csv_path: Path
    metric: str

    @property
    def best_config(self) -> dict[str, Any] | None:
        """The best trial's config entry."""
        return None if self.best_trial is None else dict(self.best_trial.user_attrs["config"])

    def counts(self) -> dict[str, int]:
        """Trials per state name (``COMPLETE``, ``PRUNED``, ``FAIL``, ...)."""
        out: dict[str, int] = {}
        for t in self.study.trials:
            out[t.state.name] = out.get(t.state.name, 0) + 1
        return out


def _check_counts(n_trials: int, timeout: float | None, n_timesteps: int, n_evaluations: int) -> None:
    if isinstance(n_trials, bool) or not isinstance(n_trials, int) or n_trials < 1:
        raise ValueError(f"n_trials must be an integer >= 1, got {n_trials!r}")
    if timeout is not None and not timeout > 0:
        raise ValueError(f"timeout must be positive seconds (or None), got {timeout!r}")
    if n_timesteps < 1:
        raise ValueError(f"n_timesteps must be >= 1, got {n_timesteps}")
    if not 1 <= n_evaluations <= n_timesteps:
        raise ValueError(f"n_evaluations must be in [1, n_timesteps={n_timesteps}], got {n_evaluations}")


def run_study(
    algo: str,
    n_trials: int,
    timeout: float | None = None,
    n_timesteps: int = 200_000,
    storage: str | None = None,
    study_name: str | None = None,
    sampler: str | optuna.samplers.BaseSampler = "tpe",
    pruner: str | optuna.pruners.BasePruner = "median",
    seed: int = 0,
    env_kwargs: Mapping[str, Any] | None = None,
    out_dir: str | Path = "tuning_results",
    conf: str | Path | None = None,
    params: Mapping[str, Any] | None = None,
    n_evaluations: int = 5,
    n_val: int = 128,
    val_seed: int | None = None,
    reference: str | None = "local_search",
    device: str = "auto",
    verbose: int = 0,
    workers: int = 1,
    heartbeat_interval: int = HEARTBEAT_INTERVAL,
    grace_period: int = GRACE_PERIOD,
    max_retry: int | None = MAX_RETRY,
) -> StudyResult:
    """Search one algorithm's hyper-parameters with Optuna and write the best as YAML.

    :param algo: ``"reinforce"`` or ``"ppo_mask"``
    :param n_trials: trials to run in this call (>= 1)
    :param timeout: stop starting trials after this many seconds (``None``: no limit)
    :param n_timesteps: env steps of training per trial
    :param storage: where the study is kept (resumable, shareable): an RDB URL
        (``"sqlite:///tune.db"``, ``"postgresql://user@host/db"``), a journal file (``"journal:PATH"``
        or a ``.log`` path) or an Optuna storage; ``None``: in memory (:mod:`tuning.storage`)
    :param study_name: the study's name (also the output files' stem); default ``rf_<algo>``
    :param sampler: ``"tpe"``, ``"random"`` or an Optuna sampler
    :param pruner: ``"median"``, ``"halving"``, ``"none"`` or an Optuna pruner
    :param seed: seed of every trial's model, and the root of the samplers' seeds (:func:`tuning.samplers.sampler_seed`)
    :param env_kwargs: env keyword arguments (``{"n_areas": 10}``)
    :param out_dir: folder of the outputs (created)
    :param conf: the base YAML config (default ``zoo_configs/<algo>.yml``)
    :param params: fixed hyper-parameters merged over the base; they pin the dimensions they name
    :param n_evaluations: validation reports per trial
    :param n_val: validation missions
    :param val_seed: their seed (default ``seed + VAL_SEED_OFFSET``)
    :param reference: solver whose costs the score is a gap to (``None``: score = mean cost)
    :param device: torch device of the models
    :param verbose: verbosity of the models
    :param workers: worker processes on the study (> 1 needs a ``storage``); ``n_trials`` is shared
        between them (a worker stops once this call's trials are done, so up to ``workers - 1``
        more may finish)
    :param heartbeat_interval: seconds between the heartbeats of a running trial (stored studies)
    :param grace_period: seconds without a heartbeat after which a trial is failed and retried
    :param max_retry: retries of one trial whose worker died (``None``: no limit)
    :raises ValueError: for a bad argument or storage (:class:`tuning.storage.StorageError`), before
        any training or output folder; or when every trial of this call failed (the message gives
        the first error; the CSV is still written)
    :raises KeyboardInterrupt: after SIGINT or SIGTERM (the running trials are marked failed)
    """
    search_space(algo)
    _check_counts(n_trials, timeout, n_timesteps, n_evaluations)
    name = study_name or f"rf_{algo}"
    if not _NAME.match(name):
        raise ValueError(f"study name {name!r} must be letters, digits, '.', '_' or '-' (it names files)")
    if reference is not None:
        check_reference(reference)
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    if workers > 1 and (storage is None or not isinstance(storage, str)):
        raise ValueError(
            "workers > 1 share the study through a storage: give a journal file "
            "(e.g. journal:tuning_results/tune.log) or a database URL"
        )
    if workers > 1 and not isinstance(sampler, str):
        raise ValueError("workers > 1 build their samplers by name: give sampler as 'tpe' or 'random'")
    make_sampler(sampler, None)  # an unknown name fails here
    the_pruner = make_pruner(pruner, n_timesteps)
    store = open_storage(storage, heartbeat_interval, grace_period, max_retry)
    base = load_config(conf, algo=algo)
    fixed = dict(params or {})
    split_config(algorithm_class(algo), deep_merge(base, fixed))  # unknown keys fail here, by name
    env_kw = merged_env_kwargs(base, fixed, env_kwargs)
    cfg = env_config(env_kw)
    missions = validation_missions(cfg, n_val, seed + VAL_SEED_OFFSET if val_seed is None else val_seed)
    ref = None if reference is None else reference_costs(missions, reference, cfg.cost_model)
    metric = "mean cost" if reference is None else f"mean gap to {reference}"
    run_id = uuid.uuid4().hex
    objective = Objective(
        algo,
        base,
        fixed,
        env_kw,
        n_timesteps,
        n_evaluations,
        Validator(missions, env_kw, ref),
        seed=seed,
        device=device,
        verbose=verbose,
        run_id=run_id,
    )
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    yaml_path, csv_path = out / f"{name}.yml", out / f"{name}_trials.csv"

    shared = store is not None
    study = optuna.create_study(
        storage=store,
        sampler=make_sampler(sampler, sampler_seed(seed, 0, 0, False), shared),
        pruner=the_pruner,
        study_name=name,
        direction="minimize",
        load_if_exists=True,
    )
    for key, value in (("algo", algo), ("metric", metric)):
        stored = study.user_attrs.get(key)
        if stored is not None and stored != value:
            raise ValueError(
                f"study {name!r} in {describe(storage)} has {key} {stored!r}, not {value!r}: use a new name"
            )
    study.set_user_attr("algo", algo)
    study.set_user_attr("metric", metric)
    first_new = len(study.trials)
    job = Job(
        name,
        algo,
        metric,
        yaml_path,
        csv_path,
        n_trials,
        timeout,
        run_id,
        seed,
        first_new,
        shared,
        optuna.logging.get_verbosity(),
    )
    if workers == 1:
        study.sampler = make_sampler(sampler, sampler_seed(seed, first_new, 0, shared), shared)
        work(study, objective, job)
    else:
        setup = StorageSetup(
            storage, heartbeat_interval, grace_period, max_retry, sampler, pruner, n_timesteps
        )
        run_workers(workers, setup, objective, job)
        study = optuna.load_study(study_name=name, storage=store)
    write_outputs(study, job)
    best = best_trial(study)
    new = [t for t in study.trials if t.user_attrs.get("run") == run_id]
    if new and all(t.state == TrialState.FAIL for t in new):
        error = new[0].user_attrs.get("error", "see the Optuna log")
        raise ValueError(f"all {len(new)} trials of study {name!r} failed; first error: {error}")
    return StudyResult(study, best, yaml_path if best is not None else None, csv_path, metric)
