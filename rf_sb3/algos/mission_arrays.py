"""Missions as plain arrays inside saved models (no pickled ``Mission`` objects in a zip).

A saved REINFORCE model holds missions (its validation set, the rollout baseline's evaluation
set); :func:`arrays_for_missions` replaces every list of missions in a nested state by arrays, and
:func:`missions_for_arrays` restores them, so a model file does not depend on the ``Mission``
class's pickled layout.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from envs import Mission

#: marks a list of missions stored as plain arrays in a saved model
_MISSIONS_TAG = "__missions__"


def missions_to_arrays(missions: list[Mission]) -> dict[str, Any]:
    """Missions as plain arrays (what a saved model stores instead of pickled ``Mission`` objects).

    Layout as in ``envs.save_missions``: ``corners`` ``(count, max_n, K, 2)`` zero-padded,
    ``n_areas`` ``(count,)``, ``sweep_width`` ``(count,)``.

    :param missions: non-empty, all with the same number of corners ``K``
    """
    max_n = max(m.n_areas for m in missions)
    corners = np.zeros((len(missions), max_n, missions[0].n_corners, 2))
    for b, m in enumerate(missions):
        corners[b, : m.n_areas] = m.corners
    return {
        _MISSIONS_TAG: 1,
        "corners": corners,
        "n_areas": np.array([m.n_areas for m in missions], dtype=np.int64),
        "sweep_width": np.array([m.sweep_width for m in missions]),
    }


def missions_from_arrays(arrays: dict[str, Any]) -> list[Mission]:
    """The missions of :func:`missions_to_arrays` (trusted: not validated again)."""
    return [
        Mission(c[:n], sweep_width=float(w), validate=False)
        for c, n, w in zip(arrays["corners"], arrays["n_areas"], arrays["sweep_width"])
    ]


def arrays_for_missions(value: Any) -> Any:
    """Replace every non-empty list of missions inside dicts/lists by its arrays."""
    if isinstance(value, (list, tuple)) and value and all(isinstance(m, Mission) for m in value):
        if len({m.n_corners for m in value}) == 1:
            return missions_to_arrays(list(value))
    if isinstance(value, dict):
        return {k: arrays_for_missions(v) for k, v in value.items()}
    return value


def missions_for_arrays(value: Any) -> Any:
    """Inverse of :func:`arrays_for_missions`."""
    if isinstance(value, dict):
        if value.get(_MISSIONS_TAG):
            return missions_from_arrays(value)
        return {k: missions_for_arrays(v) for k, v in value.items()}
    return value
