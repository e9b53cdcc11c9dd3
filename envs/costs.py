"""The one definition of a tour's cost: cost models as data, mode geometry and the mode cost tensor.

Every cost model prices a closed tour the same way::

    cost = Σ_t ‖entry(t + 1) − exit(t)‖₂  +  Σ_t mode_cost(t)

(the first sum is the *transit*, the closing leg back to the first entry included; ``t`` runs over
the visits in order). A :class:`CostModel` says what the entry and exit points of a mode are
(its corner and its pattern's end, or the area's center for areas as points) and what a mode adds
by itself (nothing, its coverage length, and/or a penalty computed from the geometry). The env's
rewards and final cost (``envs.batch``, ``envs.episodes``), :func:`envs.plan_cost`, the solvers'
:func:`mode_cost_tensor` and the policy's torch cost all read the model from :data:`COST_MODELS`,
so a new cost model is one :func:`register_cost_model` call.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from envs.geometry import N_PATTERNS, mode_points
from envs.mission import Mission

#: ``penalty(corners (A, K, 2), widths (A,)) -> (A, K, P)`` float64: a per-mode cost of each area
ModePenalty = Callable[[np.ndarray, np.ndarray], np.ndarray]

#: observation key of a cost model's per-mode penalty (present only for models with a penalty)
PENALTY_KEY = "mode_penalty"


@dataclass(frozen=True)
class CostModel:
    """How a closed tour is priced (the module docstring gives the formula).

    :param name: the ``cost_model`` argument that selects it
    :param points: areas as points: every mode enters and leaves at the area's center and has no
        coverage length (the TSP of the centers)
    :param pays_coverage: a mode costs its coverage-path length
    :param penalty: an extra per-mode cost computed from the geometry (``(A, K, 2)`` corners and
        ``(A,)`` sweep widths to ``(A, K, P)``), or ``None``
    """

    name: str
    points: bool = False
    pays_coverage: bool = False
    penalty: ModePenalty | None = None

    @property
    def has_mode_cost(self) -> bool:
        """Whether a mode adds anything by itself (otherwise the cost is the transit)."""
        return self.pays_coverage or self.penalty is not None

    def mode_cost(self, lengths: Any, penalty: Any = None) -> Any:
        """The additive per-mode cost from the coverage lengths and the penalty, or ``None`` (zero).

        Works on numpy arrays and torch tensors alike (only ``+``); with ``pays_coverage`` and no
        penalty it is ``lengths`` itself.

        :param lengths: ``(..., K, P)`` coverage length of every mode
        :param penalty: ``(..., K, P)`` this model's penalty of every mode (needed when it has one)
        :return: ``(..., K, P)`` or ``None``
        """
        if self.penalty is not None and penalty is None:
            raise ValueError(f"cost model {self.name!r} has a per-mode penalty; pass its values")
        cost = lengths if self.pays_coverage else None
        if self.penalty is not None:
            cost = penalty if cost is None else cost + penalty
        return cost


COST_MODELS: dict[str, CostModel] = {}


def register_cost_model(model: CostModel, replace: bool = False) -> CostModel:
    """Add a cost model to :data:`COST_MODELS` (every env, plan, solver and policy cost follows it).

    :param model: the model; its ``name`` must be a new identifier unless ``replace``
    :param replace: allow replacing a registered model of the same name
    :return: ``model``
    """
    if not isinstance(model, CostModel):
        raise TypeError(f"register_cost_model needs a CostModel, got {type(model).__name__}")
    if not model.name or not model.name.isidentifier():
        raise ValueError(f"a cost model needs a name that is an identifier, got {model.name!r}")
    if model.name in COST_MODELS and COST_MODELS[model.name] is not model and not replace:
        raise ValueError(f"a cost model named {model.name!r} is already registered")
    if model.points and model.has_mode_cost:
        raise ValueError(f"cost model {model.name!r}: areas as points have no per-mode cost")
    COST_MODELS[model.name] = model
    return model


register_cost_model(CostModel("transit"))
register_cost_model(CostModel("mission", pays_coverage=True))
register_cost_model(CostModel("tsp", points=True))


def check_cost_model(cost_model: str) -> str:
    """Return ``cost_model`` or raise ``ValueError`` naming the valid ones."""
    if not isinstance(cost_model, str) or cost_model not in COST_MODELS:
        raise ValueError(f"unknown cost_model {cost_model!r}; choose one of {list(COST_MODELS)}")
    return cost_model


def get_cost_model(cost_model: str) -> CostModel:
    """The registered :class:`CostModel` of that name (``ValueError`` naming the valid ones)."""
    return COST_MODELS[check_cost_model(cost_model)]


def _cached(mission: Mission, key: str, make: Callable[[], Any]) -> Any:
    """A value cached on the (immutable) mission."""
    cache = mission.__dict__.setdefault("_mode_cache", {})
    if key not in cache:
        cache[key] = make()
    return cache[key]


def _read_only(*arrays: np.ndarray) -> tuple[np.ndarray, ...]:
    for a in arrays:
        a.setflags(write=False)
    return arrays


def mode_geometry(mission: Mission, cost_model: str = "transit") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Entry points, exit points and coverage lengths of every mode of every area.

    Cost models with areas as points (``"tsp"``): entry = exit = center and zero coverage.
    Cached on the (immutable) mission. Padded corner slots (areas with fewer than ``K`` corners)
    hold copies of the area's last corner's values; they are not modes (:func:`valid_modes`).

    :return: ``entries (n, K, P, 2)``, ``exits (n, K, P, 2)``, ``lengths (n, K, P)``
    """
    if get_cost_model(cost_model).points:
        shape = (mission.n_areas, mission.n_corners, N_PATTERNS, 2)
        pts = np.broadcast_to(mission.centers[:, None, None, :], shape)
        return pts, pts, np.zeros(shape[:-1])
    counts = mission.corner_counts if mission.padded else None
    return _cached(
        mission,
        "modes",
        lambda: _read_only(*mode_points(mission.corners, mission.sweep_width, counts=counts)),
    )


def valid_modes(mission: Mission) -> np.ndarray:
    """``(n, K, P)`` bool: the modes an area may take (every pattern at each of its real corners).

    :param mission: the mission
    """
    return np.broadcast_to(mission.corner_mask[:, :, None], (mission.n_areas, mission.n_corners, N_PATTERNS))


def remember_modes(mission: Mission, exits: np.ndarray, lengths: np.ndarray) -> None:
    """Cache mode geometry computed elsewhere (the env's batched load) on the mission, unless cached.

    Batched and per-mission computations are equal bit for bit (``envs.geometry``), so a mission
    played in the env and then priced by :func:`envs.plan_cost` computes its geometry once.

    :param exits: ``(n, K, P, 2)`` the mission's exit points (copied)
    :param lengths: ``(n, K, P)`` its coverage lengths (copied)
    """
    entries = np.broadcast_to(mission.corners[:, :, None, :], exits.shape).copy()
    _cached(mission, "modes", lambda: _read_only(entries, exits.copy(), lengths.copy()))


def mode_penalty(mission: Mission, cost_model: str) -> np.ndarray | None:
    """The cost model's per-mode penalty of every area, ``(n, K, P)`` (cached), or ``None``."""
    model = get_cost_model(cost_model)
    if model.penalty is None:
        return None
    widths = np.full(mission.n_areas, mission.sweep_width)
    return _cached(
        mission, f"penalty:{model.name}", lambda: _read_only(penalty_of(model, mission.corners, widths))[0]
    )


def penalty_of(model: CostModel, corners: np.ndarray, widths: np.ndarray) -> np.ndarray:
    """``model.penalty`` of ``A`` areas, checked: ``(A, K, 2)``, ``(A,)`` -> ``(A, K, P)`` float64.

    :raises ValueError: naming the cost model when the penalty has another shape or is not finite
    """
    out = np.asarray(model.penalty(corners, widths), dtype=np.float64)
    want = (*corners.shape[:-1], N_PATTERNS)
    if out.shape != want or not np.all(np.isfinite(out)):
        raise ValueError(
            f"cost model {model.name!r}: penalty must be finite with shape {want}, got {out.shape}"
        )
    return out


def mode_costs(mission: Mission, cost_model: str = "transit") -> np.ndarray | None:
    """The additive cost of every mode by itself, ``(n, K, P)``, or ``None`` when it is zero.

    :func:`plan_cost` is the transit of the chosen modes plus the sum of these at the chosen modes.
    """
    model = get_cost_model(cost_model)
    return model.mode_cost(mode_geometry(mission, cost_model)[2], mode_penalty(mission, cost_model))


def norm2(d: np.ndarray) -> np.ndarray:
    """``(..., 2) -> (...)`` Euclidean norm, the same arithmetic as ``np.linalg.norm(d, axis=-1)``."""
    return np.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1])


def tour_cost_parts(
    entry: np.ndarray, exit_: np.ndarray, lengths: np.ndarray, extra: np.ndarray | None, n: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cost, transit and coverage of ``E`` closed tours from their visits' points (the formula above).

    :param entry: ``(E, T, 2)`` entry point of each visit, in visiting order (padding after ``n``)
    :param exit_: ``(E, T, 2)`` exit point of each visit
    :param lengths: ``(E, T)`` coverage length of each visit's mode
    :param extra: ``(E, T)`` mode cost of each visit (:func:`mode_costs` at the modes), or ``None``
    :param n: ``(E,)`` visits of each tour
    :return: ``cost, transit, coverage``, each ``(E,)`` float64
    """
    t = np.arange(entry.shape[1])
    real = t < n[:, None]
    nxt = np.where(t + 1 < n[:, None], t + 1, 0)  # leg t: exit t -> entry t + 1; the last closes the tour
    legs = norm2(np.take_along_axis(entry, nxt[..., None], axis=1) - exit_)
    transit = np.where(real, legs, 0.0).sum(axis=1)
    coverage = np.where(real, lengths, 0.0).sum(axis=1)
    if extra is None:
        return transit, transit, coverage
    return transit + np.where(real, extra, 0.0).sum(axis=1), transit, coverage


def mode_cost_tensor(mission: Mission, cost_model: str = "transit") -> np.ndarray:
    """The generalized-ATSP cost tensor over modes ``a = k * P + z``.

    ``D[i, a, j, b] = ‖entry(j, b) − exit(i, a)‖₂ + mode_cost(j, b)`` (:func:`mode_costs`: the
    coverage length in cost model ``"mission"``, nothing in ``"transit"``), so a closed tour's cost
    ``Σ_t D[π_t, a_t, π_{t+1}, a_{t+1}]`` is its :func:`envs.plan_cost`. Diagonal blocks
    ``D[i, :, i, :]`` are computed but never used by a tour. A mode that is not one of the area's
    (a padded corner slot, :func:`valid_modes`) costs ``+inf`` on every leg into and out of it, so
    no tour of finite cost takes it.

    :param mission: the mission
    :param cost_model: a registered cost model (``"transit"``, ``"mission"``, ``"tsp"``, ...)
    :return: ``(n, M, n, M)`` float64 with ``M = K * P``
    """
    entries, exits, _ = mode_geometry(mission, cost_model)
    n = mission.n_areas
    ent = entries.reshape(n, -1, 2)
    ext = exits.reshape(n, -1, 2)
    # in place, one (n, M, n, M) array at a time (8x faster than a (..., 2) difference at n = 200)
    d = ent[None, None, :, :, 0] - ext[:, :, None, None, 0]
    dy = ent[None, None, :, :, 1] - ext[:, :, None, None, 1]
    d *= d
    dy *= dy
    d += dy
    del dy
    np.sqrt(d, out=d)
    extra = mode_costs(mission, cost_model)
    if extra is not None:
        d += extra.reshape(n, -1)[None, None, :, :]
    if mission.padded:
        ii, aa = np.nonzero(~valid_modes(mission).reshape(n, -1))
        d[ii, aa] = np.inf
        d[:, :, ii, aa] = np.inf
    return d
