"""Callbacks for long training runs: atomic checkpoints, save-on-signal, a wall-clock budget.

They work with any SB3 algorithm. An *update* is one gradient update of the algorithm: for
REINFORCE one played batch and its gradient step, for Imitation one label batch and its gradient
step, for on-policy algorithms (MaskablePPO, PPO, A2C) one rollout and its training phase.
REINFORCE and Imitation call :meth:`UpdateEndCallback.on_update_end` after every update, so checkpoints and stops land exactly between two updates and a run resumed
from a checkpoint continues with the identical next update. Other algorithms have no such hook:
their boundary is the start of the next rollout (``on_rollout_start``), and a stop requested by a
signal or the budget takes effect at the next env step.

Checkpoints are written with :func:`rf_sb3.io.atomic.save_model_atomic` (temporary file + rename),
so a process killed mid-write never leaves a truncated checkpoint under a checkpoint name;
:func:`latest_checkpoint` still checks every candidate and skips unreadable ones with a warning.
"""

from __future__ import annotations

import re
import signal
import threading
import time
import warnings
import zipfile
from pathlib import Path
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback, CallbackList

from rf_sb3.io.atomic import save_model_atomic

#: ``<prefix>_<num_timesteps>_steps.zip``, SB3's CheckpointCallback naming
_CHECKPOINT_RE = re.compile(r"^(?P<prefix>.+)_(?P<steps>\d+)_steps\.zip$")


class UpdateEndCallback(BaseCallback):
    """A callback with an extra hook that algorithms call between two gradient updates.

    Algorithms that support it (``REINFORCE``, ``Imitation``: class attribute ``calls_update_end = True``) call
    :func:`call_update_end` after every update; a ``False`` from any callback stops training there.
    """

    def on_update_end(self) -> bool:
        """Called after each complete update; return ``False`` to stop training."""
        self.num_timesteps = self.model.num_timesteps
        return self._on_update_end()

    def _on_update_end(self) -> bool:
        return True

    @property
    def _hooked(self) -> bool:
        """Whether the model calls :meth:`on_update_end` (else ``on_rollout_start`` is the boundary)."""
        return bool(getattr(self.model, "calls_update_end", False))


def _walk(callback: BaseCallback | None):
    """``callback`` and the members of (nested) ``CallbackList``s. An ``EventCallback``'s child is
    not visited: it runs only on its parent's events."""
    if callback is None:
        return
    yield callback
    if isinstance(callback, CallbackList):
        for child in callback.callbacks:
            yield from _walk(child)


def call_update_end(callback: BaseCallback | None) -> bool:
    """Call :meth:`UpdateEndCallback.on_update_end` on ``callback`` and every such member of its
    ``CallbackList``s.

    :param callback: the (composite) callback of a ``learn`` call
    :return: ``False`` when any of them asks to stop training (all are called regardless)
    """
    keep_going = True
    for cb in _walk(callback):
        if isinstance(cb, UpdateEndCallback):
            keep_going = cb.on_update_end() and keep_going
    return keep_going


def checkpoint_steps(path: str | Path) -> int | None:
    """The env-step count in a checkpoint's name (``<prefix>_<steps>_steps.zip``), else ``None``."""
    match = _CHECKPOINT_RE.match(Path(path).name)
    return int(match["steps"]) if match else None


def checkpoint_problem(path: str | Path) -> str | None:
    """Why ``path`` is not a readable SB3 model zip (``None`` when it is).

    Checks the zip directory, every member's CRC and the ``data`` and ``policy.pth`` members.
    """
    try:
        with zipfile.ZipFile(path) as zf:
            bad = zf.testzip()
            if bad is not None:
                return f"member {bad!r} is corrupt"
            names = set(zf.namelist())
    except (OSError, zipfile.BadZipFile, EOFError, ValueError) as exc:
        return f"not a readable zip ({exc})"
    missing = sorted({"data", "policy.pth"} - names)
    return f"missing {missing}" if missing else None


def latest_checkpoint(folder: str | Path, prefix: str | None = None) -> Path:
    """The newest readable checkpoint in ``folder`` (most env steps, then newest file).

    Hidden files (``.name.tmp.zip``, left by a writer that was killed) are ignored; unreadable
    checkpoints (truncated, corrupt) are skipped with a warning naming them.

    :param folder: a checkpoint folder
    :param prefix: only checkpoints named ``<prefix>_<steps>_steps.zip``
    :raises ValueError: when the folder has no readable checkpoint
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise ValueError(f"checkpoint folder {folder} does not exist")
    found = []
    for path in folder.iterdir():
        match = _CHECKPOINT_RE.match(path.name)
        if path.name.startswith(".") or match is None or not path.is_file():
            continue
        if prefix is not None and match["prefix"] != prefix:
            continue
        found.append((int(match["steps"]), path.stat().st_mtime, path))
    for _, _, path in sorted(found, reverse=True):
        problem = checkpoint_problem(path)
        if problem is None:
            return path
        warnings.warn(f"skipping unreadable checkpoint {path}: {problem}", stacklevel=2)
    what = f"'{prefix}_<steps>_steps.zip'" if prefix else "'<prefix>_<steps>_steps.zip'"
    raise ValueError(f"no readable checkpoint {what} in {folder}")


class CheckpointCallback(UpdateEndCallback):
    """Save the model atomically every ``save_freq`` updates and/or every ``save_minutes`` minutes,
    and, when ``save_on_signal``, once more on SIGTERM or SIGINT before stopping training cleanly.

    Files are ``<save_path>/<name_prefix>_<num_timesteps>_steps.zip``, as SB3's CheckpointCallback
    names them. While training runs, the callback owns the SIGTERM and SIGINT handlers (main
    thread only; a signal the process was started ignoring stays ignored, as Python leaves an
    ignored SIGINT): the first signal finishes the current update, saves, stops ``learn`` and sets
    :attr:`received_signal`; a second one raises ``KeyboardInterrupt`` at once. The previous
    handlers are restored at training end.

    :param save_path: checkpoint folder (created when needed)
    :param name_prefix: file name prefix
    :param save_freq: updates between checkpoints (0: not by count)
    :param save_minutes: minutes between checkpoints (0: not by time)
    :param save_on_signal: save and stop on SIGTERM/SIGINT
    :param keep_last: keep only this many checkpoints of this prefix (``None``: all)
    :param verbose: 1 prints each checkpoint path
    """

    def __init__(
        self,
        save_path: str | Path,
        name_prefix: str = "rl_model",
        save_freq: int = 0,
        save_minutes: float = 0.0,
        save_on_signal: bool = True,
        keep_last: int | None = None,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        if save_freq < 0 or save_minutes < 0:
            raise ValueError(f"save_freq ({save_freq}) and save_minutes ({save_minutes}) must be >= 0")
        if keep_last is not None and keep_last < 1:
            raise ValueError(f"keep_last must be >= 1 or None, got {keep_last}")
        self.save_path = Path(save_path)
        self.name_prefix = name_prefix
        self.save_freq = int(save_freq)
        self.save_minutes = float(save_minutes)
        self.save_on_signal = save_on_signal
        self.keep_last = keep_last
        #: the signal number that stopped training, if one did
        self.received_signal: int | None = None
        #: paths written, oldest first
        self.saved: list[Path] = []
        self.n_updates = 0
        self._rollouts = 0
        self._last_save = 0.0
        self._old_handlers: dict[int, Any] = {}

    # ---------------------------------------------------------------- saving
    def save(self) -> Path:
        """Write a checkpoint now; returns its path."""
        self.save_path.mkdir(parents=True, exist_ok=True)
        path = self.save_path / f"{self.name_prefix}_{self.model.num_timesteps}_steps.zip"
        save_model_atomic(self.model, path)
        if path in self.saved:
            self.saved.remove(path)
        self.saved.append(path)
        self._last_save = time.monotonic()
        if self.verbose >= 1:
            print(f"saved checkpoint {path}")
        if self.keep_last is not None:
            while len(self.saved) > self.keep_last:
                self.saved.pop(0).unlink(missing_ok=True)
        return path

    def _due(self) -> bool:
        if self.save_freq and self.n_updates % self.save_freq == 0:
            return True
        return bool(self.save_minutes) and time.monotonic() - self._last_save >= 60.0 * self.save_minutes

    def _boundary(self) -> bool:
        """Between two updates: save if due or signalled; ``False`` stops training."""
        self.n_updates += 1
        if self.received_signal is not None:
            self.save()
            return False
        if self._due():
            self.save()
        return True

    # ----------------------------------------------------------------- hooks
    def _on_training_start(self) -> None:
        self._last_save = time.monotonic()
        self.received_signal = None
        if self.save_on_signal and threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGTERM, signal.SIGINT):
                if signal.getsignal(sig) is signal.SIG_IGN:  # ignored on purpose (e.g. `cmd &` in a script)
                    continue
                self._old_handlers[sig] = signal.signal(sig, self._handle_signal)

    def _handle_signal(self, signum: int, frame: Any) -> None:
        if self.received_signal is not None:  # second signal: stop now, without saving
            self._restore_handlers()
            raise KeyboardInterrupt(f"second signal {signal.Signals(signum).name}")
        self.received_signal = signum
        if self.verbose >= 1:
            print(f"{signal.Signals(signum).name}: saving a checkpoint after the current update")

    def _on_update_end(self) -> bool:
        return self._boundary()

    def _on_rollout_start(self) -> None:
        if not self._hooked:
            if self._rollouts:  # the previous rollout's update is complete
                self._boundary()
            self._rollouts += 1

    def _on_step(self) -> bool:
        if self.received_signal is not None and not self._hooked:
            self.save()  # no update boundary to wait for: save at this step
            return False
        return True

    def _on_training_end(self) -> None:
        self._restore_handlers()

    def _restore_handlers(self) -> None:
        for sig, handler in self._old_handlers.items():
            signal.signal(sig, handler)
        self._old_handlers.clear()


class TimeBudgetCallback(UpdateEndCallback):
    """Stop training once ``max_minutes`` of wall-clock time have passed since training started.

    With REINFORCE the stop lands after the update in progress (no half update is lost); with
    other algorithms at the next env step. :attr:`stopped` tells whether the budget ended the run.

    :param max_minutes: the budget in minutes (> 0)
    :param verbose: 1 prints a line when the budget stops training
    """

    def __init__(self, max_minutes: float, verbose: int = 0) -> None:
        super().__init__(verbose)
        if not max_minutes > 0:
            raise ValueError(f"max_minutes must be positive, got {max_minutes}")
        self.max_minutes = float(max_minutes)
        self.stopped = False
        self._start = 0.0

    def _on_training_start(self) -> None:
        self._start = time.monotonic()
        self.stopped = False

    def _over(self) -> bool:
        if time.monotonic() - self._start >= 60.0 * self.max_minutes:
            if not self.stopped and self.verbose >= 1:
                print(
                    f"time budget of {self.max_minutes:g} min reached at {self.model.num_timesteps} env steps"
                )
            self.stopped = True
        return self.stopped

    def _on_update_end(self) -> bool:
        return not self._over()

    def _on_step(self) -> bool:
        return self._hooked or not self._over()


def with_time_budget(
    callback: BaseCallback | list[BaseCallback] | None, max_minutes: float | None, verbose: int = 0
) -> BaseCallback | list[BaseCallback] | None:
    """``callback`` and, with ``max_minutes`` given, a :class:`TimeBudgetCallback` after it (as a list).

    :param callback: the callback(s) given to ``learn`` (SB3's ``MaybeCallback``)
    :param max_minutes: the wall-clock budget, or ``None`` (``callback`` unchanged)
    :param verbose: the budget callback's verbosity
    """
    if max_minutes is None:
        return callback
    budget = TimeBudgetCallback(max_minutes, verbose=verbose)
    if callback is None:
        return [budget]
    return [*callback, budget] if isinstance(callback, list) else [callback, budget]
