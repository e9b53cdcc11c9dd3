"""``run_study``: an Optuna study over one algorithm's search space, with its outputs on disk.

After every finished trial the study writes, atomically, ``<out_dir>/<study_name>_trials.csv``
(every trial) and, once a trial has completed, ``<out_dir>/<study_name>.yml``: the best trial's
full config as an rl-zoo style entry for ``RouteFormer/CoverageRouting-v0``, which
``rf-sb3 train --conf`` and ``python -m rf_sb3.zoo -conf`` read as they are.

Several processes can work on one stored study (``workers > 1``, or several ``rf-sb3 tune`` calls
on one ``storage``, :mod:`tuning.storage`): each worker's sampler gets its own seed
(:func:`sampler_seed`), so no worker repeats another's draws and a resumed study does not repeat
its first trials, while every trial's model is seeded with ``seed`` (so trials differ by their
hyper-parameters only). A worker that gets SIGTERM or SIGINT marks its running trial ``FAIL``
(``error: interrupted by SIGTERM``), queues a retry of it and exits; a worker killed outright is
found by its missing heartbeat and its trial is retried by a live worker.
"""

from __future__ import annotations

import importlib
import multiprocessing
import os
import re
import signal
import sys
import uuid
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import optuna
from optuna.trial import TrialState

from rf_sb3.train_config import algorithm_class, load_config, split_config
from tuning.evaluation import Validator, check_reference, env_config, reference_costs, validation_missions
from tuning.objective import Objective
from tuning.params import deep_merge, merged_env_kwargs
from tuning.reports import write_best_yaml, write_trials_csv
from tuning.search_spaces import search_space
from tuning.storage import (
    GRACE_PERIOD,
    HEARTBEAT_INTERVAL,
    MAX_RETRY,
    describe,
    open_storage,
    retried_trial_number,
    retry_callback,
)

SAMPLERS: tuple[str, ...] = ("tpe", "random")
PRUNERS: tuple[str, ...] = ("median", "halving", "none")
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
    :param seed: seed of every trial's model, and the root of the samplers' seeds (:func:`sampler_seed`)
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
    job = _Job(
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
        _work(study, objective, job)
    else:
        _run_workers(
            workers,
            storage,
            heartbeat_interval,
            grace_period,
            max_retry,
            sampler,
            pruner,
            objective,
            job,
            n_timesteps,
        )
        study = optuna.load_study(study_name=name, storage=store)
    _write_outputs(study, job)
    best = _best(study)
    new = [t for t in study.trials if t.user_attrs.get("run") == run_id]
    if new and all(t.state == TrialState.FAIL for t in new):
        error = new[0].user_attrs.get("error", "see the Optuna log")
        raise ValueError(f"all {len(new)} trials of study {name!r} failed; first error: {error}")
    return StudyResult(study, best, yaml_path if best is not None else None, csv_path, metric)


@dataclass
class _Job:
    """What every worker of one :func:`run_study` call needs besides the objective."""

    name: str
    algo: str
    metric: str
    yaml_path: Path
    csv_path: Path
    n_trials: int
    timeout: float | None
    run_id: str
    seed: int
    first_new: int
    shared: bool
    log_level: int = optuna.logging.WARNING


def _write_outputs(study: optuna.Study, job: _Job) -> None:
    write_trials_csv(job.csv_path, study.trials)
    best = _best(study)
    if best is not None:
        write_best_yaml(job.yaml_path, best, job.name, job.algo, job.metric)


def _done_in_run(study: optuna.Study, run_id: str) -> int:
    """Finished trials of one call: completed, pruned, and failed ones that are not being retried."""
    trials = study.get_trials(deepcopy=False)
    retried = {retried_trial_number(t) for t in trials} - {None}
    done = 0
    for t in trials:
        if t.user_attrs.get("run") != run_id:
            continue
        if t.state in (TrialState.COMPLETE, TrialState.PRUNED):
            done += 1
        elif t.state == TrialState.FAIL and t.number not in retried:
            done += 1
    return done


@contextmanager
def _interrupts_fail_the_trial() -> Iterator[list[int]]:
    """SIGTERM raises ``KeyboardInterrupt`` (as SIGINT does), which Optuna turns into a failed trial.

    Outside the main thread (where signals cannot be handled) nothing changes.
    """
    got: list[int] = []

    def handler(signum: int, _frame: object) -> None:
        got.append(signum)
        if len(got) == 1:  # a second signal (Ctrl-C and the parent's SIGTERM) must not cut the cleanup
            raise KeyboardInterrupt(f"interrupted by {signal.Signals(signum).name}")

    previous = {}
    try:
        for sig in (signal.SIGTERM, signal.SIGINT):
            try:
                previous[sig] = signal.signal(sig, handler)
            except ValueError:
                break
        yield got
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def _work(study: optuna.Study, objective: Objective, job: _Job) -> None:
    """One worker's loop: trials until this call's ``n_trials`` are done (or ``timeout``)."""

    def after_trial(study: optuna.Study, trial: optuna.trial.FrozenTrial) -> None:
        _write_outputs(study, job)
        if _done_in_run(study, job.run_id) >= job.n_trials:
            study.stop()

    # A signal's KeyboardInterrupt that lands inside a first-time import leaves that module half
    # initialised and the worker dies without its cleanup (seen once in CI: torch's optimizer
    # imports torch._dynamo lazily at its first step). Import it before any trial starts.
    importlib.import_module("torch._dynamo")
    with _interrupts_fail_the_trial() as signals:
        try:
            if _done_in_run(study, job.run_id) < job.n_trials:
                study.optimize(
                    objective,
                    n_trials=None if job.shared else job.n_trials,
                    timeout=job.timeout,
                    catch=(ValueError, RuntimeError),
                    callbacks=[after_trial],
                )
        except KeyboardInterrupt:
            number = objective.last_trial
            if number is not None:  # Optuna has marked it FAIL: queue it again for a live worker
                trial = study.get_trials(deepcopy=False)[number]
                if trial.state == TrialState.FAIL and job.shared:
                    retry_callback()(study, trial)
            _write_outputs(study, job)
            if signals:
                print(
                    f"worker {os.getpid()}: {signal.Signals(signals[0]).name}: trial {number} marked failed",
                    file=sys.stderr,
                )
            raise


def _worker_main(
    index: int,
    storage: str,
    heartbeat_interval: int,
    grace_period: int,
    max_retry: int | None,
    sampler: str,
    pruner: str,
    objective: Objective,
    job: _Job,
    n_timesteps: int,
) -> None:
    """The body of one worker process of :func:`run_study` (``workers > 1``)."""
    store = open_storage(storage, heartbeat_interval, grace_period, max_retry)
    optuna.logging.set_verbosity(job.log_level)  # the parent's: one line per trial at -v 1
    study = optuna.load_study(
        study_name=job.name,
        storage=store,
        sampler=make_sampler(sampler, sampler_seed(job.seed, job.first_new, index, True), True),
        pruner=make_pruner(pruner, n_timesteps),
    )
    try:
        _work(study, objective, job)
    except KeyboardInterrupt:
        sys.exit(130)


def _run_workers(
    workers: int,
    storage: str,
    heartbeat_interval: int,
    grace_period: int,
    max_retry: int | None,
    sampler: str,
    pruner: str,
    objective: Objective,
    job: _Job,
    n_timesteps: int,
) -> None:
    """Start ``workers`` processes on the study and wait for them; signals are passed on to them."""
    ctx = multiprocessing.get_context("spawn")
    procs = [
        ctx.Process(
            target=_worker_main,
            args=(
                i,
                storage,
                heartbeat_interval,
                grace_period,
                max_retry,
                sampler,
                pruner,
                objective,
                job,
                n_timesteps,
            ),
            name=f"rf-sb3-tune-worker-{i}",
        )
        for i in range(workers)
    ]
    for p in procs:
        p.start()
    interrupted: list[int] = []

    def forward(signum: int, _frame: object) -> None:
        interrupted.append(signum)
        for p in procs:
            if p.is_alive() and p.pid is not None:
                os.kill(p.pid, signal.SIGTERM)

    previous = {sig: signal.signal(sig, forward) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        for p in procs:
            p.join()
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)
    if interrupted:
        raise KeyboardInterrupt(f"interrupted by {signal.Signals(interrupted[0]).name}")
    for i, p in enumerate(procs):
        if p.exitcode:
            how = f"signal {-p.exitcode}" if p.exitcode < 0 else f"exit status {p.exitcode}"
            print(f"worker {i} ended with {how}; its trial is retried by the live workers", file=sys.stderr)


def _best(study: optuna.Study) -> optuna.trial.FrozenTrial | None:
    done = [
        t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE and "config" in t.user_attrs
    ]
    return min(done, key=lambda t: t.value) if done else None
