"""Local-view decoding: a model trained on small missions plans a large one step by step.

INViT's invariant view (Fang et al. 2024; ELG, Gao et al. 2024) for coverage missions. A model
trained at about 20 areas decodes a 200-area mission badly: its encoder and its area head see a
mission unlike any it was trained on. Here it never does. At every step of the tour it is shown a
small mission of the trained size, re-encoded from scratch:

1. the *view* of the step is ``[start, current, c_1 … c_k]``: the tour's first area (where it
   must return), the area just visited, and the ``k`` unvisited areas whose centres are nearest
   the current one's (:func:`view_areas`);
2. the view becomes a sub-mission moved and scaled uniformly into ``[0.05, 0.95]²``
   (:func:`rf_sb3.redecode.window_mission`: the sweep width scaled alike), so its areas lie
   where the model's training missions lay, whatever the size and density of the mission;
3. the model decodes it with ``start`` and ``current`` forced as its first two visits, and its
   greedy choice of the next visit is taken (one decoder step:
   :meth:`~rf_sb3.policy_backend.SB3PolicyBackend.next_areas`); at the first step the view is
   ``[start, c_1 … c_k]`` with ``start`` forced;
4. once at most ``k`` unvisited areas are left, the last view holds them all and its whole
   decoded order ends the tour.

A mission of ``n`` areas costs about ``n - k`` model calls on sub-missions of ``k + 2`` areas (all
missions of a call in one batch per step), so its time grows linearly in ``n``. Only the order comes
from the model; the modes of the decoded order are the exact DP's (the planner's ``mode_dp``).

The shipped models were trained on whole missions, and read a view zero-shot; a model fine-tuned on
views (``Imitation(local_view=True)``, :mod:`rf_sb3.algos.local_view_labels`) learns the step
decisions the decode asks of it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from envs import Mission
from rf_sb3.policy_backend import PolicyBackend
from rf_sb3.redecode import window_mission


def check_view_areas(k: object) -> int:
    """``k`` (the unvisited areas of a view) as an int.

    :raises ValueError: unless it is an integer >= 1
    """
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
        raise ValueError(f"view_areas must be an integer >= 1, got {k!r}")
    return int(k)


def view_areas(centres: np.ndarray, start: int, current: int, unvisited: np.ndarray, k: int) -> np.ndarray:
    """The areas of one step's view: ``[start, current, c_1 … c_k']``, or ``[start, c_1 … c_k']``
    when ``current == start`` (the first step).

    :param centres: ``(n, 2)`` the areas' centres
    :param start: the tour's first area
    :param current: the area just visited
    :param unvisited: ``(u,)`` int64, the areas not yet visited (neither ``start`` nor ``current``)
    :param k: unvisited areas in the view, ``k' = min(k, u)``: those whose centres are nearest the
        current area's, nearest first (ties by index order in ``unvisited``)
    :return: ``(k' + 2,)`` or ``(k' + 1,)`` int64
    """
    d = np.linalg.norm(centres[unvisited] - centres[current], axis=1)
    near = unvisited[np.argsort(d, kind="stable")[:k]]
    head = [start] if current == start else [start, current]
    return np.r_[np.asarray(head, dtype=np.int64), near.astype(np.int64)]


class LocalViewDecoder:
    """Greedy tours of whole missions from a model's decisions on local views (module docstring).

    :param backend: a learned planner (any model; only its area choices are used)
    :param view_areas: unvisited areas per view ``k``; the sub-missions have ``k + 2`` areas, so keep
        it at the size the model was trained on minus 2
    """

    def __init__(self, backend: PolicyBackend, view_areas: int = 18) -> None:
        self.backend = backend
        self.view_areas = check_view_areas(view_areas)

    def orders(
        self, missions: Sequence[Mission], first_areas: Sequence[int] | None = None
    ) -> list[np.ndarray]:
        """One greedy order per mission.

        :param missions: the missions (any sizes; decoded together, step by step)
        :param first_areas: the area each tour starts from (default: area 0)
        :return: per mission an ``(n,)`` int64 permutation of its areas
        :raises ValueError: naming a mission whose first area is not one of its areas
        """
        k = self.view_areas
        firsts = [0] * len(missions) if first_areas is None else [int(a) for a in first_areas]
        if len(firsts) != len(missions):
            raise ValueError(f"{len(firsts)} first areas for {len(missions)} missions")
        for b, (m, a) in enumerate(zip(missions, firsts)):
            if not 0 <= a < m.n_areas:
                raise ValueError(f"mission {b}: first area {a} is not one of its {m.n_areas} areas")
        tours = [[a] for a in firsts]
        left = [np.setdiff1d(np.arange(m.n_areas), [a]) for m, a in zip(missions, firsts)]
        centres = [m.centers for m in missions]
        while True:
            jobs: dict[int, list[tuple[int, np.ndarray]]] = {1: [], 2: []}
            for b in range(len(missions)):
                if len(left[b]):
                    areas = view_areas(centres[b], tours[b][0], tours[b][-1], left[b], k)
                    jobs[2 if len(tours[b]) > 1 else 1].append((b, areas))
            if not jobs[1] and not jobs[2]:
                break
            for n_forced, group in jobs.items():
                if not group:
                    continue
                subs = [window_mission(missions[b], areas) for b, areas in group]
                last = [len(left[b]) <= k for b, _ in group]  # the view holds every unvisited area
                whole = [s for s, f in zip(subs, last) if f]
                step = [s for s, f in zip(subs, last) if not f]
                rest = iter(self.backend.forced_orders(whole, n_forced) if whole else [])
                nxt = iter(self.backend.next_areas(step, n_forced) if step else [])
                for (b, areas), final in zip(group, last):
                    taken = areas[next(rest)] if final else areas[[next(nxt)]]
                    tours[b].extend(int(a) for a in taken)
                    left[b] = np.setdiff1d(left[b], taken)
        return [np.asarray(t, dtype=np.int64) for t in tours]


__all__ = ["LocalViewDecoder", "check_view_areas", "view_areas"]
