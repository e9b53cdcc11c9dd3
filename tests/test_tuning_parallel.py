"""Studies shared by several processes: storages, sampler seeds, killed and interrupted workers."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import optuna
import pytest
from _env_helpers import TINY_TUNE_OVERRIDES
from optuna.trial import TrialState

from rf_sb3.cli import main
from tuning.samplers import sampler_seed
from tuning.storage import HeartbeatJournalStorage, StorageError, open_storage, retried_trial_number
from tuning.study import run_study

ROOT = Path(__file__).resolve().parent.parent
TINY_PARAMS = {
    "n_envs": 8,
    "baseline_kwargs": {"n_eval": 8},
    "policy_kwargs": {"embed_dim": 16, "n_attention_heads": 2, "n_layers": 1},
}
TINY = dict(
    n_timesteps=200,
    env_kwargs={"n_areas": 5},
    n_evaluations=1,
    n_val=8,
    reference="two_stage",
    params=TINY_PARAMS,
    pruner="none",
)
CLI_TINY = [
    "--algo",
    "reinforce",
    "--n-evaluations",
    "2",
    "--n-val",
    "8",
    "--reference",
    "two_stage",
    "--pruner",
    "none",
    *TINY_TUNE_OVERRIDES,
    "--study-name",
    "s",
    "-v",
    "0",
]


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}


def _wait_for_running(storage: str, name: str, proc: subprocess.Popen, limit: float = 300.0) -> int:
    """Poll the stored study until a trial is RUNNING; return its number."""
    end = time.monotonic() + limit
    while time.monotonic() < end:
        assert proc.poll() is None, proc.communicate()[1][-2000:]
        try:
            study = optuna.load_study(study_name=name, storage=open_storage(storage))
            running = [t for t in study.get_trials(deepcopy=False) if t.state == TrialState.RUNNING]
            if running and "config" in running[0].user_attrs:  # the model is being built or trained
                return running[0].number
        except KeyError:  # the study is not created yet
            pass
        time.sleep(0.3)
    proc.kill()
    raise AssertionError("the worker never started a trial")


def _worker(storage: str, out: Path, *extra: str) -> subprocess.Popen:
    argv = [sys.executable, "-m", "rf_sb3", "tune", *CLI_TINY, "--storage", storage, "--out", str(out)]
    return subprocess.Popen(
        [*argv, *extra], env=_env(), cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


# --------------------------------------------------------------------------- storages
def test_storage_specs_and_one_line_errors(tmp_path):
    for spec in (f"journal:{tmp_path / 'a.journal'}", str(tmp_path / "b.log")):
        assert isinstance(open_storage(spec), HeartbeatJournalStorage)
    assert isinstance(open_storage(f"sqlite:///{tmp_path / 'c.db'}"), optuna.storages.RDBStorage)
    assert open_storage(None) is None
    cases = [
        ("not a url", "neither a database URL"),
        ("foo://x/y", "unknown database kind 'foo'"),
        (f"sqlite:///{tmp_path / 'no' / 'x.db'}", "does not exist"),
        (f"journal:{tmp_path / 'no' / 'x.log'}", "does not exist"),
    ]
    for spec, match in cases:
        with pytest.raises(StorageError, match=match):
            open_storage(spec)
    with pytest.raises(StorageError, match="grace_period"):
        open_storage(str(tmp_path / "d.log"), heartbeat_interval=5, grace_period=5)


def _missing_driver_url() -> str:
    for url, module in (
        ("mysql+mysqldb://u@localhost:1/db", "MySQLdb"),
        ("postgresql+pg8000://u@localhost:1/db", "pg8000"),
        ("mssql+pymssql://u@localhost:1/db", "pymssql"),
    ):
        try:
            __import__(module)
        except ImportError:
            return url
    pytest.skip("every probed database driver is installed")


def test_cli_reports_a_missing_driver_in_one_line_before_any_work(tmp_path, capsys):
    out = tmp_path / "out"
    rc = main(["tune", "--storage", _missing_driver_url(), "--out", str(out), "--n-val", "4"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "driver is not installed" in err and len(err.splitlines()) == 1
    assert not out.exists()


@pytest.mark.parametrize("kind", ["sqlite", "journal"])
def test_workers_started_at_once_on_a_fresh_storage_all_succeed(tmp_path, kind):
    url = f"sqlite:///{tmp_path / 'fresh.db'}" if kind == "sqlite" else f"journal:{tmp_path / 'fresh.log'}"
    code = (
        "import sys, optuna; from tuning.storage import open_storage; "
        "optuna.create_study(storage=open_storage(sys.argv[1]), study_name='s', load_if_exists=True)"
    )
    procs = [
        subprocess.Popen([sys.executable, "-c", code, url], env=_env(), stderr=subprocess.PIPE, text=True)
        for _ in range(4)
    ]
    errors = [p.communicate(timeout=120)[1] for p in procs]
    assert [p.returncode for p in procs] == [0] * 4, errors
    assert len(optuna.get_all_study_summaries(open_storage(url))) == 1


@pytest.mark.slow
def test_two_processes_against_one_database_url(tmp_path):
    """The multi-machine recipe of docs/tuning.md: independent ``rf-sb3 tune`` calls on one RDB URL.

    ``RF_SB3_TEST_DB_URL`` (e.g. ``postgresql://postgres@localhost:54329/rftune``) runs it against
    that server (a study name unique to this run is used); without it, a fresh sqlite file (the same
    code path).
    """
    url = _database_url(tmp_path, "two.db")
    name = f"two_{os.getpid()}_{time.time_ns()}"
    extra = ["--n-trials", "2", "-n", "200", "--sampler", "random", "--study-name", name]
    procs = [_worker(url, tmp_path / f"out{i}", *extra) for i in range(2)]
    errors = [p.communicate(timeout=300)[1] for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [e[-1500:] for e in errors]
    study = optuna.load_study(study_name=name, storage=open_storage(url))
    done = [t for t in study.trials if t.state == TrialState.COMPLETE]
    assert len(done) == 4
    assert len({tuple(sorted(t.params.items())) for t in done}) == 4  # no worker repeated another
    optuna.delete_study(study_name=name, storage=open_storage(url))


# --------------------------------------------------------------------------- sampling
def test_sampler_seeds_differ_per_worker_and_call_but_not_in_memory():
    assert sampler_seed(0, 0, 0, False) == sampler_seed(0, 0, 0, False)
    seeds = {sampler_seed(0, n, w, True) for n in (0, 2) for w in (0, 1)}
    assert len(seeds) == 4


def test_a_resumed_study_samples_new_points_with_the_same_model_seed(tmp_path):
    storage = str(tmp_path / "s.log")
    for _ in range(2):
        run_study(
            "reinforce",
            2,
            storage=storage,
            study_name="s",
            sampler="random",
            out_dir=tmp_path,
            seed=3,
            **TINY,
        )
    trials = optuna.load_study(study_name="s", storage=open_storage(storage)).trials
    assert len(trials) == 4 and all(t.state == TrialState.COMPLETE for t in trials)
    params = [tuple(sorted(t.params.items())) for t in trials]
    assert len(set(params)) == 4  # the second call did not repeat trials 0 and 1
    assert {t.user_attrs["model_seed"] for t in trials} == {3}
    assert all(t.user_attrs["train_ep_rew_mean"] < 0 for t in trials)  # VecMonitor episode returns


def test_two_workers_share_one_study(tmp_path):
    storage = f"journal:{tmp_path / 'w.log'}"
    result = run_study(
        "reinforce", 3, storage=storage, study_name="w", sampler="random", out_dir=tmp_path, workers=2, **TINY
    )
    done = [t for t in result.study.trials if t.state == TrialState.COMPLETE]
    assert 3 <= len(done) <= 4  # a worker stops once the call's trials are done
    assert len({tuple(sorted(t.params.items())) for t in done}) == len(done)
    assert result.yaml_path is not None and result.yaml_path.is_file()
    with pytest.raises(ValueError, match="workers > 1 share the study through a storage"):
        run_study("reinforce", 2, workers=2, out_dir=tmp_path / "none", **TINY)
    assert not (tmp_path / "none").exists()


# --------------------------------------------------------------------------- dead workers
def _database_url(tmp_path: Path, name: str) -> str:
    """``RF_SB3_TEST_DB_URL`` (a real server: ``.ci/run`` starts a local PostgreSQL and sets it),
    else a fresh sqlite file (the same RDB code path)."""
    return os.environ.get("RF_SB3_TEST_DB_URL") or f"sqlite:///{tmp_path / name}"


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["journal", "database"])
def test_a_worker_killed_mid_trial_has_its_trial_retried(tmp_path, kind):
    storage = f"journal:{tmp_path / 'k.log'}" if kind == "journal" else _database_url(tmp_path, "k.db")
    name = f"killed_{os.getpid()}_{time.time_ns()}"  # unique on a shared server
    worker = _worker(
        storage,
        tmp_path,
        "--study-name",
        name,
        "--n-trials",
        "1",
        "-n",
        "100000",
        "--heartbeat-interval",
        "1",
        "--grace-period",
        "3",
    )
    killed = _wait_for_running(storage, name, worker)
    worker.send_signal(signal.SIGKILL)
    worker.communicate(timeout=60)
    assert worker.returncode == -signal.SIGKILL
    time.sleep(4)  # past the grace period: the dead worker's trial is stale
    result = run_study(
        "reinforce",
        1,
        storage=storage,
        study_name=name,
        out_dir=tmp_path,
        heartbeat_interval=1,
        grace_period=3,
        **{**TINY, "pruner": "none"},
    )
    trials = result.study.trials
    assert trials[killed].state == TrialState.FAIL
    retries = [t for t in trials if retried_trial_number(t) == killed]
    assert len(retries) == 1 and retries[0].state == TrialState.COMPLETE
    assert retries[0].params == trials[killed].params
    assert not retries[0].user_attrs.get("error")
    assert result.best_trial is not None
    if kind == "database":
        optuna.delete_study(study_name=name, storage=open_storage(storage))


@pytest.mark.slow
def test_sigterm_marks_the_running_trial_failed_and_queues_its_retry(tmp_path):
    storage = str(tmp_path / "t.log")
    worker = _worker(storage, tmp_path, "--n-trials", "1", "-n", "100000")
    number = _wait_for_running(storage, "s", worker)
    worker.send_signal(signal.SIGTERM)
    _, err = worker.communicate(timeout=120)
    assert worker.returncode == 128 + signal.SIGTERM, err[-2000:]
    trials = optuna.load_study(study_name="s", storage=open_storage(storage)).trials
    assert trials[number].state == TrialState.FAIL
    assert trials[number].user_attrs["error"] == "interrupted by SIGTERM"
    waiting = [t for t in trials if t.state == TrialState.WAITING]
    assert [retried_trial_number(t) for t in waiting] == [number]
    assert "Traceback" not in err and "SIGTERM: trial" in err  # one line, no traceback
    import csv

    (table,) = tmp_path.glob("*trials*.csv")
    rows = {int(r["number"]): r for r in csv.DictReader(table.open())}
    assert rows[waiting[0].number]["retry_of"] == str(number) and rows[number]["retry_of"] == ""


def test_a_signal_during_a_storage_write_is_raised_after_the_write():
    from tuning.workers import _interrupts_fail_the_trial

    events: list[str] = []
    storage_module = {"__name__": "optuna.storages._stand_in", "os": os, "signal": signal, "events": events}
    exec(  # a function whose module is optuna.storages: the handler must let it finish
        "def write():\n    os.kill(os.getpid(), signal.SIGTERM)\n    events.append('written')\n",
        storage_module,
    )
    with pytest.raises(KeyboardInterrupt, match="SIGTERM"), _interrupts_fail_the_trial() as got:
        storage_module["write"]()
        events.append("after the write")
        time.sleep(5)  # the re-sent signal lands here
    assert events == ["written", "after the write"] and got == [signal.SIGTERM]


def test_a_signal_is_deferred_inside_a_finalizer_or_the_storage():
    """The worker's SIGTERM handler re-sends the signal instead of raising where the exception
    would be lost (a ``__del__``: Python ignores it) or would break a write (``optuna.storages``)."""
    import types

    from tuning.workers import _must_defer

    seen: list[bool] = []

    class Finalized:
        def __del__(self) -> None:
            seen.append(_must_defer(sys._getframe()))

    Finalized()  # no reference left: finalized at once
    assert seen == [True]
    assert _must_defer(sys._getframe()) is False

    def frame() -> types.FrameType:
        return sys._getframe()

    in_storage = types.FunctionType(frame.__code__, {"__name__": "optuna.storages._journal", "sys": sys})
    assert _must_defer(in_storage()) is True
