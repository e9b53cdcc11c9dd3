"""The scalable local search's numba kernels under their former module name.

Move scoring is in :mod:`rf_sb3.solvers._move_eval_kernels` (:func:`prepare`, :func:`evaluate`,
:func:`apply_move`), the descent and the perturbation in :mod:`rf_sb3.solvers._fast_descent_kernels`
(:func:`descend`, :func:`kick`).
"""

from __future__ import annotations

from rf_sb3.solvers._fast_descent_kernels import descend, kick
from rf_sb3.solvers._move_eval_kernels import _MAX_SEGS, _MAX_VISITS, _MAX_WIN, apply_move, evaluate, prepare

__all__ = ["_MAX_SEGS", "_MAX_VISITS", "_MAX_WIN", "apply_move", "descend", "evaluate", "kick", "prepare"]
