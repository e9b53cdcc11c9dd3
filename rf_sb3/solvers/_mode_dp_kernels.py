"""The mode DP and the tour cost every solver uses: one definition, in :mod:`envs.mode_dp`.

The env's solved heads and the solvers share the kernels, and ``envs`` never imports ``rf_sb3``, so
they live there; this module keeps the solvers' import path.
"""

from __future__ import annotations

from envs.mode_dp import INF, cycle_dp, mode_dp, tour_cost

__all__ = ["INF", "cycle_dp", "mode_dp", "tour_cost"]
