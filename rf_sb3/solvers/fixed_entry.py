"""``fixed_entry``: the paper's comparison setup — every area's mode fixed in advance, order by LKH-3.

The paper (RouteFormer, "Decoder Functionality" tests) fixed the entry and exit points of all
areas and gave the resulting ATSP to Concorde. This reproduces that setup with LKH-3 on the
fixed-mode ATSP. It is *not* a real baseline: the solver may not choose entry corners or patterns.
"""

from __future__ import annotations

import numpy as np

import envs
from envs import Mission, Plan
from rf_sb3.solvers.lkh import solve_lkh


def solve_fixed_entry(
    mission: Mission,
    *,
    cost_model: str = "transit",
    seed: int = 0,
    time_limit: float | None = None,
    corner: int = 0,
    pattern: int = 0,
    modes: np.ndarray | None = None,
    runs: int = 1,
    max_candidates: int = 12,
    max_trials: int | None = None,
) -> tuple[Plan, dict]:
    """LKH-3 on the ATSP with every area's mode fixed.

    :param mission: the mission
    :param cost_model: ``"transit"``, ``"mission"`` or ``"tsp"``
    :param seed: LKH seed
    :param time_limit: LKH ``TIME_LIMIT`` in seconds
    :param corner: entry corner of every area (default 0, the bottom-left-most corner; a corner
        every area has: below the smallest corner count)
    :param pattern: pattern of every area (default 0, ``lawnmower_v``)
    :param modes: ``(n,)`` mode index ``corner * P + pattern`` per area (overrides ``corner``/``pattern``)
    :param runs: LKH runs
    :param max_candidates: LKH candidates per node
    :param max_trials: LKH trials per run
    :return: ``(plan, info)``
    """
    if modes is None:
        k, p = int(mission.corner_counts.min()), envs.N_PATTERNS
        for name, v, hi in (("corner", corner, k), ("pattern", pattern, p)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 0 <= v < hi:
                raise ValueError(f"option {name!r} must be an integer in [0, {hi}), got {v!r}")
        modes = int(corner) * p + int(pattern)
    plan, info = solve_lkh(
        mission,
        cost_model=cost_model,
        seed=seed,
        time_limit=time_limit,
        runs=runs,
        max_candidates=max_candidates,
        max_trials=max_trials,
        fixed_modes=modes,
    )
    info["setup"] = "paper fixed-entry comparison (modes fixed in advance)"
    return plan, info
