"""A thin wrapper over LKH-3 through the ``elkai`` package (research use only: see LKH's licence).

``elkai`` passes a TSPLIB problem and an LKH parameter text to the LKH-3 library. LKH works on
integers, so float weights are scaled (the largest finite weight to :data:`MAX_FINITE`) and
forbidden arcs get :data:`FORBIDDEN`; both stay below about ``1e7`` so that LKH's internal
``PRECISION`` scaling cannot overflow.
"""

from __future__ import annotations

import numpy as np

from rf_sb3.solvers._common import check_positive, check_seed

MAX_FINITE = 4_000_000
FORBIDDEN = 10_000_000


def integer_weights(W: np.ndarray) -> tuple[np.ndarray, float]:
    """Scale a float weight matrix to LKH integers.

    :param W: ``(N, N)`` non-negative weights, ``inf`` for forbidden arcs
    :return: ``(int64 weights (N, N), scale)``; finite weights become ``round(W * scale)``
    """
    finite = np.isfinite(W)
    if np.any(W[finite] < 0):
        raise ValueError("LKH weights must be non-negative")
    top = float(W[finite].max()) if finite.any() else 1.0
    scale = MAX_FINITE / max(top, 1e-12)
    out = np.full(W.shape, FORBIDDEN, dtype=np.int64)
    out[finite] = np.rint(W[finite] * scale).astype(np.int64)
    np.fill_diagonal(out, 0)
    return out, scale


def run_lkh(
    W: np.ndarray,
    *,
    runs: int = 1,
    max_candidates: int = 12,
    symmetric_candidates: bool = True,
    max_trials: int | None = None,
    time_limit: float | None = None,
    seed: int = 1,
) -> np.ndarray:
    """Solve an (A)TSP with LKH-3.

    :param W: ``(N, N)`` float weights (``inf`` = forbidden), ``N ≥ 3``; asymmetric is fine (LKH
        then solves it as an ATSP through its own 2N-node transformation)
    :param runs: LKH ``RUNS``
    :param max_candidates: LKH ``MAX_CANDIDATES``
    :param symmetric_candidates: append ``SYMMETRIC`` to ``MAX_CANDIDATES`` (candidate sets closed
        under reversal, which the Noon-Bean instances need)
    :param max_trials: LKH ``MAX_TRIALS`` per run (``None``: LKH's default, the dimension)
    :param time_limit: LKH ``TIME_LIMIT`` in seconds (results then depend on the machine's load)
    :param seed: LKH ``SEED`` (LKH is deterministic for a seed when no time limit binds)
    :return: ``(N,)`` tour (node indices, 0-based, starting anywhere)
    """
    from elkai import _elkai

    n = W.shape[0]
    if W.ndim != 2 or W.shape != (n, n) or n < 3:
        raise ValueError(f"LKH needs a square weight matrix with at least 3 nodes, got shape {W.shape}")
    check_positive("runs", runs, integer=True)
    check_positive("max_candidates", max_candidates, integer=True)
    check_positive("max_trials", max_trials, integer=True, allow_none=True)
    check_positive("time_limit", time_limit, allow_none=True)
    seed = check_seed(seed)
    Wi, _ = integer_weights(W)
    symmetric = bool(np.array_equal(Wi, Wi.T))
    params = [f"RUNS = {runs}", f"SEED = {seed + 1}", "TRACE_LEVEL = 0"]
    params.append(f"MAX_CANDIDATES = {max_candidates}" + (" SYMMETRIC" if symmetric_candidates else ""))
    if max_trials is not None:
        params.append(f"MAX_TRIALS = {max_trials}")
    if time_limit is not None:
        params.append(f"TIME_LIMIT = {float(time_limit):.3f}")
    params.append("PROBLEM_FILE = :stdin:")
    kind = "TSP" if symmetric else "ATSP"
    head = (
        f"TYPE : {kind}\nDIMENSION : {n}\nEDGE_WEIGHT_TYPE : EXPLICIT\n"
        "EDGE_WEIGHT_FORMAT : FULL_MATRIX\nEDGE_WEIGHT_SECTION\n"
    )
    body = "\n".join(" ".join(map(str, row)) for row in Wi.tolist())
    tour = (
        np.asarray(_elkai.solve_problem("\n".join(params) + "\n", head + body + "\nEOF\n"), dtype=np.int64)
        - 1
    )
    if tour.shape != (n,) or not np.array_equal(np.sort(tour), np.arange(n)):
        raise RuntimeError(f"LKH returned an invalid tour of {tour.shape[0]} nodes for {n}")
    return tour
