"""The worker side of :func:`tuning.study.run_study`: one worker's trial loop, the worker
processes of ``workers > 1`` (signals passed on to them), and the outputs written after each trial.

A worker that gets SIGTERM or SIGINT marks its running trial ``FAIL`` (``error: interrupted by
SIGTERM``), queues a retry of it and exits.
"""

from __future__ import annotations

import importlib
import logging
import multiprocessing
import os
import signal
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from types import FrameType

import optuna
from optuna.trial import TrialState

from tuning.objective import Objective
from tuning.reports import write_best_yaml, write_trials_csv
from tuning.samplers import make_pruner, make_sampler, sampler_seed
from tuning.storage import open_storage, retried_trial_number, retry_callback


@dataclass
class StorageSetup:
    """How worker processes (``workers > 1``) open the stored study and build its sampler and pruner."""

    storage: str
    heartbeat_interval: int
    grace_period: int
    max_retry: int | None
    sampler: str | optuna.samplers.BaseSampler
    pruner: str | optuna.pruners.BasePruner
    n_timesteps: int


@dataclass
class Job:
    """What every worker of one :func:`tuning.study.run_study` call needs besides the objective."""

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


def write_outputs(study: optuna.Study, job: Job) -> None:
    write_trials_csv(job.csv_path, study.trials)
    best = best_trial(study)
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


def _must_defer(frame: FrameType | None) -> bool:
    """Whether ``frame`` or a caller of it runs code of ``optuna.storages`` or a finalizer
    (``__del__``: Python ignores an exception raised there, so the interrupt would be lost)."""
    while frame is not None:
        if frame.f_code.co_name == "__del__":
            return True
        if str(frame.f_globals.get("__name__", "")).startswith("optuna.storages"):
            return True
        frame = frame.f_back
    return False


class _NoInterruptTraceback(logging.Filter):
    """Optuna logs a trial that fails with its traceback; for a signal's ``KeyboardInterrupt`` (the
    user stopping the worker, not a bug) its one line, which names the signal, is enough."""

    def filter(self, record: logging.LogRecord) -> bool:
        exc = record.exc_info[1] if record.exc_info else None
        if isinstance(exc, KeyboardInterrupt) and str(exc).startswith("interrupted by SIG"):
            record.exc_info = None
            record.exc_text = None
        return True


@contextmanager
def _interrupts_fail_the_trial() -> Iterator[list[int]]:
    """SIGTERM raises ``KeyboardInterrupt`` (as SIGINT does), which Optuna turns into a failed trial.

    Outside the main thread (where signals cannot be handled) nothing changes. A signal that lands
    while the study's storage is writing (inside ``optuna.storages``, e.g. holding the journal
    file's lock) is re-sent to this process 50 ms later, so the write finishes first: raising
    inside it once broke the lock's release (``FileNotFoundError`` on its rename file) and the
    worker died without its cleanup. So is one that lands in a finalizer (``__del__``), where
    Python prints and drops the exception: the worker once went on and finished its trial (seen
    in CI, inside llvmlite's ``ObjectRef.__del__``).
    """
    got: list[int] = []

    def handler(signum: int, frame: FrameType | None) -> None:
        if _must_defer(frame):
            threading.Timer(0.05, os.kill, (os.getpid(), signum)).start()
            return
        got.append(signum)
        if len(got) == 1:  # a second signal (Ctrl-C and the parent's SIGTERM) must not cut the cleanup
            raise KeyboardInterrupt(f"interrupted by {signal.Signals(signum).name}")

    previous = {}
    quiet = _NoInterruptTraceback()
    optuna_logger = logging.getLogger("optuna.study._optimize")
    optuna_logger.addFilter(quiet)
    try:
        for sig in (signal.SIGTERM, signal.SIGINT):
            try:
                previous[sig] = signal.signal(sig, handler)
            except ValueError:
                break
        yield got
    finally:
        optuna_logger.removeFilter(quiet)
        for sig, old in previous.items():
            signal.signal(sig, old)


def work(study: optuna.Study, objective: Objective, job: Job) -> None:
    """One worker's loop: trials until this call's ``n_trials`` are done (or ``timeout``)."""

    def after_trial(study: optuna.Study, trial: optuna.trial.FrozenTrial) -> None:
        write_outputs(study, job)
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
            write_outputs(study, job)
            if signals:
                print(
                    f"worker {os.getpid()}: {signal.Signals(signals[0]).name}: trial {number} marked failed",
                    file=sys.stderr,
                )
            raise


def _worker_main(index: int, setup: StorageSetup, objective: Objective, job: Job) -> None:
    """The body of one worker process of :func:`tuning.study.run_study` (``workers > 1``)."""
    store = open_storage(setup.storage, setup.heartbeat_interval, setup.grace_period, setup.max_retry)
    optuna.logging.set_verbosity(job.log_level)  # the parent's: one line per trial at -v 1
    study = optuna.load_study(
        study_name=job.name,
        storage=store,
        sampler=make_sampler(setup.sampler, sampler_seed(job.seed, job.first_new, index, True), True),
        pruner=make_pruner(setup.pruner, setup.n_timesteps),
    )
    try:
        work(study, objective, job)
    except KeyboardInterrupt:
        sys.exit(130)


def run_workers(workers: int, setup: StorageSetup, objective: Objective, job: Job) -> None:
    """Start ``workers`` processes on the study and wait for them; signals are passed on to them."""
    ctx = multiprocessing.get_context("spawn")
    procs = [
        ctx.Process(
            target=_worker_main,
            args=(i, setup, objective, job),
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


def best_trial(study: optuna.Study) -> optuna.trial.FrozenTrial | None:
    done = [
        t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE and "config" in t.user_attrs
    ]
    return min(done, key=lambda t: t.value) if done else None
