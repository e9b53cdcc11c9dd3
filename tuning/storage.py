"""Optuna storages for studies shared by several processes: RDB URLs and journal files, with heartbeats.

``--storage`` (and ``run_study(storage=...)``) takes:

- an RDB URL: ``sqlite:///tune.db``, ``postgresql://user:pass@host/db``, ``mysql+pymysql://...``
  (an :class:`optuna.storages.RDBStorage`; the recommended storage across machines);
- a journal file: ``journal:PATH`` or any path ending in ``.log`` (Optuna's
  ``JournalFileBackend``; the recommended storage for several processes on one machine).

Both get heartbeats: every running trial records one every ``heartbeat_interval`` seconds, and a
trial whose last heartbeat is older than ``grace_period`` seconds (its worker was killed) is marked
``FAIL`` by the next worker that starts a trial, and :class:`optuna.storages.RetryFailedTrialCallback`
queues a copy of it (same parameters; ``RetryHeartbeatStaleTrialCallback``, named ``RetryFailedTrialCallback`` before Optuna 4.9) that a live worker runs. RDB storages use Optuna's own
heartbeat; Optuna's journal storage has none, so :class:`HeartbeatJournalStorage` adds it (the
heartbeat is a trial system attribute written to the journal).

Opening a storage checks everything that can be checked without running a trial (URL syntax, the
database driver, the connection, the journal's folder) and raises :class:`StorageError` with a
one-line message. Creating the tables of a fresh RDB database is retried, so that several workers
started at once on a new database all succeed.
"""

from __future__ import annotations

import contextlib
import inspect
import random
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import optuna
from optuna.storages import BaseStorage, JournalStorage, RDBStorage
from optuna.storages._heartbeat import BaseHeartbeat
from optuna.trial import FrozenTrial, TrialState

#: default seconds between two heartbeats of a running trial
HEARTBEAT_INTERVAL = 30
#: default seconds without a heartbeat after which a running trial counts as dead
GRACE_PERIOD = 120
#: default retries of a dead worker's trial (a trial that killed its worker twice is not retried again)
MAX_RETRY = 2
_HEARTBEAT_ATTR = "rf_sb3:heartbeat"
_CREATE_ATTEMPTS = 8
#: the name of RDBStorage's stale-trial callback argument (renamed in Optuna 4.9)
_RDB_CALLBACK = (
    "heartbeat_stale_trial_callback"
    if "heartbeat_stale_trial_callback" in inspect.signature(RDBStorage.__init__).parameters
    else "failed_trial_callback"
)


class StorageError(ValueError):
    """A storage that cannot be used (bad URL, missing driver, unreachable server, no such folder)."""


def is_journal(spec: str) -> bool:
    """Whether ``spec`` names a journal file (``journal:PATH`` or a ``.log`` path)."""
    return spec.startswith("journal:") or spec.endswith(".log")


def journal_path(spec: str) -> Path:
    """The file of a journal storage spec."""
    return Path(spec[len("journal:") :] if spec.startswith("journal:") else spec)


class HeartbeatJournalStorage(JournalStorage, BaseHeartbeat):
    """Optuna's journal storage with heartbeats (a trial system attribute, so any process sees it).

    :param backend: the journal backend (``JournalFileBackend(path)``)
    :param heartbeat_interval: seconds between heartbeats of a running trial
    :param grace_period: seconds without a heartbeat after which a running trial is stale
    :param failed_trial_callback: called with each trial failed as stale (e.g. to retry it)
    """

    def __init__(
        self,
        backend: optuna.storages.journal.BaseJournalBackend,
        heartbeat_interval: int = HEARTBEAT_INTERVAL,
        grace_period: int = GRACE_PERIOD,
        failed_trial_callback: Callable[[optuna.Study, FrozenTrial], None] | None = None,
    ) -> None:
        super().__init__(backend)
        self._heartbeat_interval = int(heartbeat_interval)
        self._grace_period = int(grace_period)
        self._failed_trial_callback = failed_trial_callback

    def record_heartbeat(self, trial_id: int) -> None:
        # a trial finished by another process (it was found stale) cannot take attributes any more
        with contextlib.suppress(optuna.exceptions.UpdateFinishedTrialError):
            self.set_trial_system_attr(trial_id, _HEARTBEAT_ATTR, time.time())

    def _get_stale_trial_ids(self, study_id: int) -> list[int]:
        now = time.time()
        stale = []
        for trial in self.get_all_trials(study_id, deepcopy=False, states=(TrialState.RUNNING,)):
            last = trial.system_attrs.get(_HEARTBEAT_ATTR)
            if last is None and trial.datetime_start is not None:
                last = trial.datetime_start.timestamp()
            if last is not None and now - float(last) > self._grace_period:
                stale.append(trial._trial_id)
        return stale

    def get_heartbeat_interval(self) -> int | None:
        return self._heartbeat_interval

    def get_heartbeat_stale_trial_callback(self) -> Callable[[optuna.Study, FrozenTrial], None] | None:
        return self._failed_trial_callback


def _check_interval(heartbeat_interval: int, grace_period: int) -> None:
    for name, value in (("heartbeat_interval", heartbeat_interval), ("grace_period", grace_period)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise StorageError(f"{name} must be a whole number of seconds >= 1, got {value!r}")
    if grace_period <= heartbeat_interval:
        raise StorageError(
            f"grace_period ({grace_period} s) must be longer than heartbeat_interval ({heartbeat_interval} s)"
        )


def _postgres_driver(url):
    """A plain ``postgresql://`` URL names SQLAlchemy's default driver, psycopg2; when only psycopg
    3 is installed (``pip install -e ".[postgres]"``, the test extra) it is used instead."""
    import importlib.util

    if url.drivername != "postgresql" or importlib.util.find_spec("psycopg2") is not None:
        return url
    if importlib.util.find_spec("psycopg") is None:
        return url  # the driver error names psycopg2, the default
    return url.set(drivername="postgresql+psycopg")


def _rdb_url(spec: str):
    """The parsed URL, with its driver checked (one-line errors)."""
    import sqlalchemy
    from sqlalchemy.engine import make_url

    try:
        url = make_url(spec)
    except sqlalchemy.exc.ArgumentError:
        raise StorageError(
            f"storage {spec!r} is neither a database URL (sqlite:///tune.db, postgresql://user@host/db, "
            "mysql+pymysql://user@host/db) nor a journal file (journal:PATH or a .log path)"
        ) from None
    url = _postgres_driver(url)
    try:
        dialect = url.get_dialect()
        (dialect.import_dbapi if hasattr(dialect, "import_dbapi") else dialect.dbapi)()
    except sqlalchemy.exc.NoSuchModuleError:
        raise StorageError(
            f"storage {url.render_as_string()!r}: unknown database kind {url.drivername!r}"
        ) from None
    except ImportError as exc:
        raise StorageError(
            f"storage {url.render_as_string()!r}: the database driver is not installed ({exc}); "
            "e.g. pip install 'psycopg[binary]' (PostgreSQL) or pymysql (MySQL)"
        ) from None
    if url.drivername.startswith("sqlite") and url.database not in (None, "", ":memory:"):
        folder = Path(url.database).resolve().parent
        if not folder.is_dir():
            raise StorageError(f"storage {spec!r}: folder {folder} does not exist")
    return url


def open_storage(
    spec: str | BaseStorage | None,
    heartbeat_interval: int = HEARTBEAT_INTERVAL,
    grace_period: int = GRACE_PERIOD,
    max_retry: int | None = MAX_RETRY,
) -> BaseStorage | None:
    """Open the storage ``spec`` names, with heartbeats and retries of dead workers' trials.

    :param spec: an RDB URL, ``journal:PATH`` or a ``.log`` path, an Optuna storage (returned as it
        is), or ``None`` (in memory: returns ``None``)
    :param heartbeat_interval: seconds between heartbeats of a running trial
    :param grace_period: seconds without a heartbeat after which a running trial is failed and retried
    :param max_retry: retries of one trial (``None``: no limit)
    :raises StorageError: one line naming the storage and what is wrong; nothing is created then
        (except the tables of a reachable, empty database)
    """
    if spec is None or isinstance(spec, BaseStorage):
        return spec
    if not isinstance(spec, str) or not spec.strip():
        raise StorageError(f"storage must be a URL or a journal file path, got {spec!r}")
    _check_interval(heartbeat_interval, grace_period)
    retry = retry_callback(max_retry)
    if is_journal(spec):
        path = journal_path(spec)
        if not path.name:
            raise StorageError(f"storage {spec!r}: no journal file name")
        if not path.resolve().parent.is_dir():
            raise StorageError(f"storage {spec!r}: folder {path.resolve().parent} does not exist")
        if path.exists() and not path.is_file():
            raise StorageError(f"storage {spec!r}: {path} is not a file")
        try:
            backend = optuna.storages.journal.JournalFileBackend(str(path))
            return HeartbeatJournalStorage(backend, heartbeat_interval, grace_period, retry)
        except (OSError, ValueError) as exc:
            raise StorageError(f"storage {spec!r}: cannot use the journal file ({exc})") from None
    url = _rdb_url(spec)
    return _create_rdb(url.render_as_string(hide_password=False), heartbeat_interval, grace_period, retry)


def retry_callback(max_retry: int | None = MAX_RETRY) -> Callable[[optuna.Study, FrozenTrial], None]:
    """Optuna's retry-the-stale-trial callback (``RetryHeartbeatStaleTrialCallback`` in Optuna >= 4.9,
    ``RetryFailedTrialCallback`` before): it queues a copy of the failed trial with its parameters."""
    cls = getattr(optuna.storages, "RetryHeartbeatStaleTrialCallback", None)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if cls is None:
            cls = optuna.storages.RetryFailedTrialCallback
        return cls(max_retry=max_retry)


def retried_trial_number(trial: FrozenTrial) -> int | None:
    """The number of the failed trial that ``trial`` retries (``None``: not a retry)."""
    return trial.system_attrs.get("failed_trial")


def _create_rdb(url: str, heartbeat_interval: int, grace_period: int, retry: Callable):
    import sqlalchemy

    shown = sqlalchemy.engine.make_url(url).render_as_string()  # password hidden
    last: Exception | None = None
    for attempt in range(_CREATE_ATTEMPTS):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                return RDBStorage(
                    url,
                    heartbeat_interval=heartbeat_interval,
                    grace_period=grace_period,
                    engine_kwargs={"pool_pre_ping": True} if not url.startswith("sqlite") else None,
                    **{_RDB_CALLBACK: retry},
                )
        except (sqlalchemy.exc.IntegrityError, sqlalchemy.exc.ProgrammingError) as exc:
            last = exc  # another worker is creating the same tables right now: try again
        except sqlalchemy.exc.OperationalError as exc:
            text = str(exc.orig if getattr(exc, "orig", None) is not None else exc)
            if "already exists" not in text and "locked" not in text:
                first = text.strip().splitlines()[0] if text.strip() else type(exc).__name__
                raise StorageError(f"storage {shown!r}: cannot connect ({first})") from None
            last = exc
        except Exception as exc:  # alembic and driver errors have no common base class
            if "already exists" in str(exc) or "UNIQUE constraint" in str(exc) or "duplicate" in str(exc):
                last = exc
            else:
                first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
                raise StorageError(f"storage {shown!r}: {first}") from None
        time.sleep(0.05 + random.random() * 0.2 * (attempt + 1))
    first = str(last).strip().splitlines()[0] if last is not None else "unknown error"
    raise StorageError(f"storage {shown!r}: could not create its tables ({first})")


def describe(spec: str | BaseStorage | None) -> str:
    """A short name of a storage for messages (password hidden)."""
    if spec is None:
        return "memory"
    if isinstance(spec, BaseStorage):
        return type(spec).__name__
    if is_journal(spec):
        return f"journal:{journal_path(spec)}"
    try:
        import sqlalchemy

        return sqlalchemy.engine.make_url(spec).render_as_string()
    except Exception:
        return spec
