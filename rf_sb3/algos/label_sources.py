"""Label sources for imitation: batches of expert labels handed out in order, each a pure
function of ``(seed, position)`` (:class:`SolverLabels` solves fresh missions inline or in
background processes; :class:`FileLabels` deals the rows of a label file); see
:mod:`rf_sb3.algos.labels`."""

from __future__ import annotations

import multiprocessing as mp
import queue
import time
import traceback
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from envs import Mission
from envs.generators import make_corners
from rf_sb3.algos.label_file import LabelBatch, load_labels


@dataclass(frozen=True)
class SolveSpec:
    """What a batch of solver labels is: missions of ``regime`` with ``n_areas`` areas, solved by
    ``solver`` under ``cost_model``; batch ``i`` of seed ``s`` draws its missions from
    ``numpy.random.default_rng([s, i])``. With ``mission_sizes`` (and their probabilities
    ``size_weights``) the areas of batch ``i`` are one of them, drawn from
    ``default_rng([s, i, 3])``; ``n_areas`` is then the largest."""

    solver: str
    solver_kwargs: Mapping[str, Any]
    regime: str
    n_areas: int
    sweep_width: float
    cost_model: str
    batch_size: int
    seed: int
    mission_sizes: tuple[int, ...] | None = None
    size_weights: tuple[float, ...] | None = None

    def areas_of(self, index: int) -> int:
        """The areas per mission of batch ``index``."""
        if not self.mission_sizes:
            return self.n_areas
        if len(self.mission_sizes) == 1:
            return self.mission_sizes[0]
        pick = np.random.default_rng([self.seed, index, 3]).choice(
            len(self.mission_sizes), p=self.size_weights
        )
        return int(self.mission_sizes[pick])


def check_solver(solver: str, solver_kwargs: Mapping[str, Any], cost_model: str) -> None:
    """Raise a clear ``ValueError`` for an unknown solver or option (before any work starts)."""
    from rf_sb3.solvers import solver_options

    valid = solver_options(solver)  # names the known methods when unknown
    unknown = sorted(set(solver_kwargs) - set(valid))
    if unknown:
        raise ValueError(f"unknown option(s) {unknown} for solver {solver!r}; valid: {sorted(valid)}")
    if "cost_model" in solver_kwargs:
        raise ValueError("solver_kwargs must not set 'cost_model': the labels use the env's cost model")


def solve_batch(spec: SolveSpec, index: int) -> LabelBatch:
    """Draw and solve batch ``index`` of ``spec`` (a pure function of its arguments).

    :param spec: the label specification
    :param index: the batch's position
    """
    from rf_sb3.solvers import solve

    rng = np.random.default_rng([spec.seed, index])
    n = spec.areas_of(index)
    corners = make_corners(spec.regime, n, spec.batch_size, rng)
    order = np.empty((spec.batch_size, n), dtype=np.int64)
    entry, patterns = np.empty_like(order), np.empty_like(order)
    costs = np.empty(spec.batch_size, dtype=np.float64)
    for b, c in enumerate(corners):
        plan = solve(
            Mission(c, sweep_width=spec.sweep_width, validate=False),
            spec.solver,
            cost_model=spec.cost_model,
            **dict(spec.solver_kwargs),
        )
        order[b], entry[b], patterns[b], costs[b] = plan.order, plan.corners, plan.patterns, plan.cost
    if spec.cost_model == "tsp":  # areas are points: the corner and pattern heads are fixed to 0
        entry[:] = 0
        patterns[:] = 0
    return LabelBatch(np.asarray(corners, dtype=np.float64), order, entry, patterns, costs)


def _worker(spec: SolveSpec, tasks: Any, results: Any) -> None:  # pragma: no cover - runs in a child
    """Background worker: solve the batch indices read from ``tasks`` until ``None``."""
    while True:
        index = tasks.get()
        if index is None:
            return
        try:
            results.put((index, solve_batch(spec, index), None))
        except Exception:
            results.put((index, None, traceback.format_exc()))


class LabelSource:
    """Hands out label batches in order; :attr:`position` is the number handed out so far.

    :param position: the position to start at (a saved :attr:`position` resumes the sequence)
    """

    def __init__(self, position: int = 0) -> None:
        if position < 0:
            raise ValueError(f"position must be >= 0, got {position}")
        self.position = int(position)

    @property
    def n_areas(self) -> int:
        """Areas per mission."""
        raise NotImplementedError

    @property
    def sweep_width(self) -> float:
        """The missions' sweep width."""
        raise NotImplementedError

    def batch_at(self, index: int) -> LabelBatch:
        """Batch number ``index`` (computed inline)."""
        raise NotImplementedError

    def next_batch(self) -> LabelBatch:
        """The batch at :attr:`position`; advances the position by one."""
        batch = self.batch_at(self.position)
        self.position += 1
        return batch

    def close(self) -> None:
        """Stop any background work (a closed source can be used again, inline or restarted)."""

    def __enter__(self) -> LabelSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class SolverLabels(LabelSource):
    """Fresh missions of a regime solved by a learning-free solver, inline or in worker processes.

    :param solver: a solver name of ``rf_sb3.solvers.SOLVERS`` (``"two_stage"``, ``"local_search"``, ...)
    :param solver_kwargs: the solver's options (not ``cost_model``)
    :param regime: the mission regime (``"paper"``, ``"dense"``, ...)
    :param n_areas: areas per mission
    :param sweep_width: the missions' sweep width
    :param cost_model: the cost model the plans are solved for
    :param batch_size: missions per batch
    :param seed: seed of the mission draws (batch ``i`` uses ``default_rng([seed, i])``)
    :param n_workers: background processes (0: solve inline in :meth:`next_batch`)
    :param max_pending: batches solved ahead at most (bounds memory and the queue)
    :param position: the position to start at
    :param mission_sizes: draw each batch's areas per mission from these (``n_areas`` unused);
        ``None``: every batch has ``n_areas``
    :param mission_size_weights: the sizes' probabilities (summing to 1; ``None``: equal)
    """

    def __init__(
        self,
        solver: str = "two_stage",
        solver_kwargs: Mapping[str, Any] | None = None,
        regime: str = "paper",
        n_areas: int = 20,
        sweep_width: float = 0.01,
        cost_model: str = "transit",
        batch_size: int = 128,
        seed: int = 0,
        n_workers: int = 0,
        max_pending: int = 4,
        position: int = 0,
        mission_sizes: list[int] | None = None,
        mission_size_weights: list[float] | None = None,
    ) -> None:
        super().__init__(position)
        from rf_sb3.algos.mission_sizes import check_mission_sizes

        mission_sizes, mission_size_weights = check_mission_sizes(mission_sizes, mission_size_weights)
        solver_kwargs = dict(solver_kwargs or {})
        check_solver(solver, solver_kwargs, cost_model)
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        if n_workers < 0:
            raise ValueError(f"n_workers must be >= 0, got {n_workers}")
        if max_pending < 1:
            raise ValueError(f"max_pending must be >= 1, got {max_pending}")
        self.spec = SolveSpec(
            solver,
            solver_kwargs,
            regime,
            int(n_areas),
            float(sweep_width),
            cost_model,
            int(batch_size),
            int(seed),
            None if mission_sizes is None else tuple(mission_sizes),
            None if mission_size_weights is None else tuple(mission_size_weights),
        )
        self.n_workers = int(n_workers)
        self.max_pending = int(max_pending)
        self._procs: list[Any] = []
        self._tasks: Any = None
        self._results: Any = None
        self._ready: dict[int, LabelBatch] = {}
        self._submitted = self.position  # next index to hand to the workers

    @property
    def n_areas(self) -> int:
        return max(self.spec.mission_sizes) if self.spec.mission_sizes else self.spec.n_areas

    @property
    def sweep_width(self) -> float:
        return self.spec.sweep_width

    def batch_at(self, index: int) -> LabelBatch:
        return solve_batch(self.spec, index)

    # ------------------------------------------------------------- workers
    @property
    def running(self) -> bool:
        """Whether background workers are started."""
        return bool(self._procs)

    def start(self) -> None:
        """Start the background workers (no-op inline or when started)."""
        if self.n_workers == 0 or self._procs:
            return
        ctx = mp.get_context("spawn")  # no fork of a process that may hold torch threads
        self._tasks, self._results = ctx.Queue(), ctx.Queue()
        self._ready.clear()
        self._submitted = self.position
        for _ in range(self.n_workers):
            p = ctx.Process(target=_worker, args=(self.spec, self._tasks, self._results), daemon=True)
            p.start()
            self._procs.append(p)
        self._submit()

    def _submit(self) -> None:
        while self._submitted < self.position + self.max_pending:
            self._tasks.put(self._submitted)
            self._submitted += 1

    def next_batch(self) -> LabelBatch:
        if self.n_workers == 0:
            return super().next_batch()
        self.start()
        want = self.position
        while want not in self._ready:
            try:
                index, batch, error = self._results.get(timeout=1.0)
            except queue.Empty:
                dead = [p for p in self._procs if not p.is_alive()]
                if dead:
                    codes = [p.exitcode for p in dead]
                    self.close()
                    raise RuntimeError(
                        f"label worker(s) died (exit codes {codes}) before batch {want}"
                    ) from None
                continue
            if error is not None:
                self.close()
                raise RuntimeError(f"label worker failed on batch {index}:\n{error}")
            if index >= want:  # older batches (from before a restart) are dropped
                self._ready[index] = batch
        batch = self._ready.pop(want)
        self.position += 1
        self._submit()
        return batch

    def close(self, timeout: float = 10.0) -> None:
        """Stop the workers: each gets a stop signal, the result queue is drained while they exit,
        any still alive after ``timeout`` seconds is terminated. Batches solved ahead are dropped
        (the position is kept, so a restart solves them again)."""
        if not self._procs:
            return
        for _ in self._procs:
            self._tasks.put(None)
        deadline = time.monotonic() + timeout
        while any(p.is_alive() for p in self._procs) and time.monotonic() < deadline:
            try:  # a worker blocks on exit until its queued results are read
                while True:
                    self._results.get_nowait()
            except queue.Empty:
                pass
            for p in self._procs:
                p.join(timeout=0.05)
        for p in self._procs:
            if p.is_alive():
                p.terminate()
                p.join(timeout=1.0)
        for q in (self._tasks, self._results):
            q.close()
            q.join_thread()
        self._procs, self._tasks, self._results = [], None, None
        self._ready.clear()
        self._submitted = self.position

    def __del__(self) -> None:  # best effort: never leave workers behind
        try:
            self.close(timeout=1.0)
        except Exception:
            pass


class FileLabels(LabelSource):
    """Label batches dealt from a label file: pass ``e`` (``M // B`` batches) deals the rows in the
    permutation ``default_rng([seed, e]).permutation(M)`` (the last ``M mod B`` rows of a pass wait
    for another pass).

    :param path: the label file (:func:`save_labels`)
    :param batch_size: missions per batch (at most the file's rows)
    :param seed: seed of the permutations
    :param position: the position to start at
    """

    def __init__(self, path: str | Path, batch_size: int = 128, seed: int = 0, position: int = 0) -> None:
        super().__init__(position)
        self.path = Path(path)
        self.labels, self._sweep_width, self.cost_model = load_labels(self.path)
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        if len(self.labels) < batch_size:
            raise ValueError(
                f"label file {self.path} has {len(self.labels)} labels, fewer than batch_size={batch_size}"
            )
        self.batch_size, self.seed = int(batch_size), int(seed)
        self._perm: tuple[int, np.ndarray] | None = None

    @property
    def n_areas(self) -> int:
        return int(self.labels.order.shape[1])

    @property
    def sweep_width(self) -> float:
        return self._sweep_width

    @property
    def n_corners(self) -> int:
        return int(self.labels.corners.shape[2])

    def batch_at(self, index: int) -> LabelBatch:
        per_pass = len(self.labels) // self.batch_size
        epoch, k = divmod(index, per_pass)
        if self._perm is None or self._perm[0] != epoch:
            self._perm = (epoch, np.random.default_rng([self.seed, epoch]).permutation(len(self.labels)))
        return self.labels.select(self._perm[1][k * self.batch_size : (k + 1) * self.batch_size])


def generate_labels(source: SolverLabels, count: int) -> LabelBatch:
    """``count`` labels from ``source`` (``ceil(count / batch_size)`` batches, the surplus cut),
    in the background when the source has workers; the source is closed afterwards."""
    if count < 1:
        raise ValueError(f"count must be >= 1, got {count}")
    n_batches = -(-count // source.spec.batch_size)
    try:
        batches = [source.next_batch() for _ in range(n_batches)]
    finally:
        source.close()
    return LabelBatch.concat(batches).select(np.arange(count))
