"""The solvers' numba kernels under their former module name; each now lives next to its solver.

* :mod:`rf_sb3.solvers._mode_dp_kernels` (defined in :mod:`envs.mode_dp`): :func:`tour_cost`,
  :func:`mode_dp` (every solver);
* :mod:`rf_sb3.solvers._held_karp_kernels`: :func:`held_karp_class` (``exact``);
* :mod:`rf_sb3.solvers._nearest_kernels`: :func:`nearest_neighbour` (``nearest``);
* :mod:`rf_sb3.solvers._exact_polish_kernels`: :func:`descent` (``local_search``'s exact polish),
  scored by :mod:`rf_sb3.solvers._insertion_scoring` with :mod:`rf_sb3.solvers._minplus`.
"""

from __future__ import annotations

from rf_sb3.solvers._exact_polish_kernels import descent
from rf_sb3.solvers._held_karp_kernels import held_karp_class
from rf_sb3.solvers._mode_dp_kernels import INF, mode_dp, tour_cost
from rf_sb3.solvers._nearest_kernels import nearest_neighbour

__all__ = ["INF", "descent", "held_karp_class", "mode_dp", "nearest_neighbour", "tour_cost"]
