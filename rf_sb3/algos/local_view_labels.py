"""Imitation labels for local-view decoding: an expert tour cut into the step decisions the view asks.

:class:`rf_sb3.local_view.LocalViewDecoder` shows the model, at every step of a tour, a small
mission: ``[start, current, c_1 … c_k]`` (the tour's first area, the one just visited, the ``k``
unvisited areas nearest it), scaled into the unit square, with ``start`` and ``current`` forced as
its first two visits; the model's next visit is taken. An expert tour of a mission of any size
gives that decision at every one of its steps: the view at step ``t`` and the expert's next area.
:func:`view_samples` draws ``views`` such steps per labelled mission and returns them as
sub-missions with teacher-forced actions: the two forced visits (placeholder modes, as the decoder
forces them) and up to ``steps`` of the expert's next visits, as long as they stay in the view
(the decode takes one step per view; the following ones are the same kind of decision from a view
that has not moved yet). A view whose expert next area lies outside it is dropped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from envs import Mission
from rf_sb3.algos.label_file import LabelBatch
from rf_sb3.local_view import view_areas
from rf_sb3.redecode import window_mission

#: visits forced first in every view: the tour's first area, then the current one
FORCED = 2


@dataclass(frozen=True)
class ViewSamples:
    """Sub-missions of local views with teacher-forced actions.

    :param missions: ``V`` sub-missions (``[start, current, c_1 … c_k]``, scaled into the unit square)
    :param actions: ``(V, 2 + S, 3)`` int64 ``(area, corner, pattern)`` per step: the two forced
        visits, then the expert's next visits (zeros past them)
    :param live: ``(V, 2 + S)`` bool, the steps given
    :param labelled: ``(V, 2 + S)`` bool, the expert's steps (``live`` past the forced ones)
    """

    missions: list[Mission]
    actions: np.ndarray
    live: np.ndarray
    labelled: np.ndarray

    def __len__(self) -> int:
        return len(self.missions)


def view_samples(
    labels: LabelBatch,
    sweep_width: float,
    view: int,
    views: int,
    steps: int,
    rng: np.random.Generator,
    expert_modes: bool = True,
) -> ViewSamples:
    """Local-view decisions drawn from expert tours (module docstring).

    :param labels: ``B`` missions with an expert tour each (any size of at least 3 areas)
    :param sweep_width: the missions' sweep width
    :param view: unvisited areas per view ``k`` (the sub-missions have at most ``k + 2`` areas)
    :param views: steps drawn per tour (distinct, from its steps ``1 … n - 2``; all of them when fewer)
    :param steps: the expert's visits teacher-forced per view, at most
    :param rng: draws the steps
    :param expert_modes: the labelled visits carry the expert's entry corner and pattern (``False``:
        the placeholder 0, for a policy whose corner and pattern heads the mode DP solves)
    :raises ValueError: for a batch of tours of fewer than 3 areas, or ``views``/``steps`` < 1
    """
    n = labels.order.shape[1]
    if n < 3:
        raise ValueError(f"local-view labels need tours of at least 3 areas, got {n}")
    if views < 1 or steps < 1:
        raise ValueError(f"views and steps must be >= 1, got views={views}, steps={steps}")
    subs: list[Mission] = []
    rows: list[np.ndarray] = []
    for r, m in enumerate(labels.missions(sweep_width)):
        order = labels.order[r]
        centres = m.centers
        for t in np.sort(rng.choice(np.arange(1, n - 1), size=min(views, n - 2), replace=False)):
            areas = view_areas(centres, int(order[0]), int(order[t]), order[t + 1 :], view)
            position = {int(a): i for i, a in enumerate(areas)}
            row = [(0, 0, 0), (1, 0, 0)]
            for s in range(t + 1, min(t + 1 + steps, n)):
                if int(order[s]) not in position:
                    break
                modes = (int(labels.entry[r, s]), int(labels.patterns[r, s])) if expert_modes else (0, 0)
                row.append((position[int(order[s])], *modes))
            if len(row) == FORCED:  # the expert leaves the view at once
                continue
            subs.append(window_mission(m, areas))
            rows.append(np.asarray(row, dtype=np.int64))
    width = FORCED + steps
    actions = np.zeros((len(rows), width, 3), dtype=np.int64)
    live = np.zeros((len(rows), width), dtype=bool)
    for i, row in enumerate(rows):
        actions[i, : len(row)] = row
        live[i, : len(row)] = True
    labelled = live.copy()
    labelled[:, :FORCED] = False
    return ViewSamples(subs, actions, live, labelled)


__all__ = ["FORCED", "ViewSamples", "view_samples"]
