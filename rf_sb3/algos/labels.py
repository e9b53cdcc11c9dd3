"""Expert labels for imitation learning: missions solved by a learning-free solver.

A label batch is ``B`` missions of one size with one expert plan each, as arrays
(:class:`LabelBatch`). Two label sources hand out batches one after another, each batch a pure
function of ``(seed, position)``, so a source restarted at a saved position continues exactly
where it stopped:

* :class:`SolverLabels` draws missions of a regime and solves them (``two_stage`` by default,
  or ``local_search``, any name of ``rf_sb3.solvers.SOLVERS``); with ``n_workers > 0`` the
  batches are solved ahead in background processes (a bounded number in flight), so on a small
  machine solving overlaps training. Inline and background sources give the same batches.
* :class:`FileLabels` reads a label file (:func:`save_labels`: an ``.npz`` of missions and plans
  as arrays) and deals its rows out in a fresh seeded permutation every pass.

Write a label file from the command line (here 30,000 ``two_stage`` labels solved by two
background processes)::

    python -m rf_sb3.algos.labels --out labels.npz --count 30000 --n-areas 20 --workers 2
"""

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
from envs.geometry import N_PATTERNS

#: keys of a label file
LABEL_KEYS: tuple[str, ...] = ("corners", "order", "entry", "patterns", "costs", "sweep_width", "cost_model")


@dataclass(frozen=True)
class LabelBatch:
    """``B`` missions of ``n`` areas with one expert plan each.

    :param corners: ``(B, n, K, 2)`` float64, the areas' corners
    :param order: ``(B, n)`` int64, the expert's visiting order
    :param entry: ``(B, n)`` int64, the entry corner of each visited area, in visiting order
    :param patterns: ``(B, n)`` int64, the pattern of each visited area, in visiting order
    :param costs: ``(B,)`` float64, the expert plans' costs
    """

    corners: np.ndarray
    order: np.ndarray
    entry: np.ndarray
    patterns: np.ndarray
    costs: np.ndarray

    def __len__(self) -> int:
        return int(self.order.shape[0])

    def missions(self, sweep_width: float) -> list[Mission]:
        """The batch's missions."""
        return [Mission(c, sweep_width=sweep_width, validate=False) for c in self.corners]

    def actions(self) -> np.ndarray:
        """``(B, n, 3)`` int64 teacher-forced actions ``(area, corner, pattern)`` per step."""
        return np.stack([self.order, self.entry, self.patterns], axis=-1).astype(np.int64)

    def rotated(self, rng: np.random.Generator) -> LabelBatch:
        """Each plan started at a random one of its ``n`` areas (a closed tour costs the same from
        any start, so the ``n`` rotations are equally good labels).

        :param rng: draws one shift per row
        """
        b, n = self.order.shape
        shift = rng.integers(0, n, size=b)
        idx = (np.arange(n)[None, :] + shift[:, None]) % n
        take = lambda a: np.take_along_axis(a, idx, axis=1)  # noqa: E731
        return LabelBatch(self.corners, take(self.order), take(self.entry), take(self.patterns), self.costs)

    def select(self, rows: np.ndarray) -> LabelBatch:
        """The rows ``rows`` of the batch."""
        return LabelBatch(
            self.corners[rows], self.order[rows], self.entry[rows], self.patterns[rows], self.costs[rows]
        )

    @staticmethod
    def concat(batches: list[LabelBatch]) -> LabelBatch:
        """One batch of all rows of ``batches`` (same mission size)."""
        return LabelBatch(
            *(np.concatenate([getattr(b, f) for b in batches]) for f in LabelBatch.__dataclass_fields__)
        )


# --------------------------------------------------------------------------- label files
def save_labels(path: str | Path, labels: LabelBatch, sweep_width: float, cost_model: str) -> None:
    """Write a label file (``.npz``; written atomically, so a failure leaves no file).

    :param path: destination (``.npz``)
    :param labels: the missions and expert plans
    :param sweep_width: the missions' sweep width
    :param cost_model: the cost model the plans were solved for
    """
    from rf_sb3.io.atomic import atomic_path

    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez(
            f,
            corners=labels.corners,
            order=labels.order,
            entry=labels.entry,
            patterns=labels.patterns,
            costs=labels.costs,
            sweep_width=np.float64(sweep_width),
            cost_model=np.str_(cost_model),
        )


def load_labels(path: str | Path) -> tuple[LabelBatch, float, str]:
    """Read and check a label file.

    :return: ``(labels, sweep_width, cost_model)``
    :raises ValueError: naming the file and the missing or bad field (and the row of a bad plan)
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"label file {path} does not exist")
    try:
        with np.load(path, allow_pickle=False) as data:
            if not hasattr(data, "files"):
                raise ValueError("it holds one array, not named fields")
            arrays = {k: data[k] for k in LABEL_KEYS if k in data.files}
    except Exception as exc:  # not a zip, truncated, pickled objects, ...
        raise ValueError(f"label file {path} is not a readable .npz label file: {exc}") from exc
    missing = [k for k in LABEL_KEYS if k not in arrays]
    if missing:
        raise ValueError(
            f"label file {path}: missing field(s) {missing}; a label file has {list(LABEL_KEYS)}"
        )
    corners = arrays["corners"]
    if corners.ndim != 4 or corners.shape[-1] != 2 or corners.shape[0] < 1 or corners.shape[1] < 1:
        raise ValueError(
            f"label file {path}: field 'corners' must be (M, n, K, 2) with M, n >= 1, got {corners.shape}"
        )
    m, n, k = corners.shape[:3]
    if not np.all(np.isfinite(corners)):
        raise ValueError(f"label file {path}: field 'corners' has non-finite values")
    out = {}
    for name, high in (("order", n), ("entry", k), ("patterns", N_PATTERNS)):
        a = arrays[name]
        if a.shape != (m, n) or not np.issubdtype(a.dtype, np.integer):
            raise ValueError(
                f"label file {path}: field {name!r} must be integer ({m}, {n}), got {a.dtype} {a.shape}"
            )
        bad = np.nonzero(((a < 0) | (a >= high)).any(axis=1))[0]
        if bad.size:
            raise ValueError(
                f"label file {path}: field {name!r} row {int(bad[0])} has values outside [0, {high})"
            )
        out[name] = a.astype(np.int64)
    not_perm = np.nonzero((np.sort(out["order"], axis=1) != np.arange(n)).any(axis=1))[0]
    if not_perm.size:
        raise ValueError(
            f"label file {path}: field 'order' row {int(not_perm[0])} is not a permutation of the {n} areas"
        )
    costs = arrays["costs"]
    if costs.shape != (m,):
        raise ValueError(f"label file {path}: field 'costs' must be ({m},), got {costs.shape}")
    try:
        sweep_width = float(arrays["sweep_width"])
        cost_model = str(arrays["cost_model"])
    except (TypeError, ValueError) as exc:
        raise ValueError(f"label file {path}: fields 'sweep_width' and 'cost_model' must be scalars") from exc
    labels = LabelBatch(
        corners.astype(np.float64), out["order"], out["entry"], out["patterns"], costs.astype(np.float64)
    )
    return labels, sweep_width, cost_model


# --------------------------------------------------------------------------- solving
@dataclass(frozen=True)
class SolveSpec:
    """What a batch of solver labels is: missions of ``regime`` with ``n_areas`` areas, solved by
    ``solver`` under ``cost_model``; batch ``i`` of seed ``s`` draws its missions from
    ``numpy.random.default_rng([s, i])``."""

    solver: str
    solver_kwargs: Mapping[str, Any]
    regime: str
    n_areas: int
    sweep_width: float
    cost_model: str
    batch_size: int
    seed: int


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
    corners = make_corners(spec.regime, spec.n_areas, spec.batch_size, rng)
    n = spec.n_areas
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
    ) -> None:
        super().__init__(position)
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
        return self.spec.n_areas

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


def main(argv: list[str] | None = None) -> int:
    """Command line: solve fresh missions and write a label file (see the module docstring)."""
    import argparse

    parser = argparse.ArgumentParser(description="Write an imitation label file (missions + solver plans).")
    parser.add_argument("--out", type=Path, required=True, help="label file to write (.npz)")
    parser.add_argument("--count", type=int, required=True, help="labelled missions")
    parser.add_argument("--solver", default="two_stage")
    parser.add_argument("--regime", default="paper")
    parser.add_argument("--n-areas", type=int, default=20)
    parser.add_argument("--sweep-width", type=float, default=0.01)
    parser.add_argument("--cost-model", default="transit")
    parser.add_argument("--batch", type=int, default=128, help="missions per solved batch")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=1, help="background processes (0: inline)")
    args = parser.parse_args(argv)
    source = SolverLabels(
        args.solver,
        regime=args.regime,
        n_areas=args.n_areas,
        sweep_width=args.sweep_width,
        cost_model=args.cost_model,
        batch_size=args.batch,
        seed=args.seed,
        n_workers=args.workers,
    )
    labels = generate_labels(source, args.count)
    save_labels(args.out, labels, args.sweep_width, args.cost_model)
    print(f"wrote {len(labels)} {args.solver} labels (mean cost {labels.costs.mean():.4f}) to {args.out}")
    return 0


__all__ = [
    "FileLabels",
    "LabelBatch",
    "LabelSource",
    "SolverLabels",
    "generate_labels",
    "load_labels",
    "save_labels",
    "solve_batch",
]


if __name__ == "__main__":
    raise SystemExit(main())
