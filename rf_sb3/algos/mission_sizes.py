"""Mixed-size training (REINFORCE's ``mission_sizes``): checking the sizes and their weights, the
policy's views for smaller sizes (:class:`SizeViews`) and the missions of each update and of the
validation, drawn and graded by size (:class:`MixedSizeMissions`).

Each size is played by a view of the policy for that size that shares its tensors
(:meth:`RouteFormerPolicy.with_max_areas` with ``share_parameters=True``), so a batch is padded to
its own size, not to the largest, and gradients land on the trained policy.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np

from envs import Mission, make_corners
from rf_sb3.algos.baseline_base import Baseline
from rf_sb3.policy.routeformer_policy import RouteFormerPolicy

if TYPE_CHECKING:
    from rf_sb3.policy.player import EpisodePlayer


def check_mission_sizes(
    sizes: Sequence[int] | int | None,
    weights: Sequence[float] | float | None,
    baseline: Baseline | None = None,
) -> tuple[list[int] | None, list[float] | None]:
    """``mission_sizes`` as ints and ``mission_size_weights`` as probabilities (lists: saved as JSON).

    :param sizes: the areas per mission to draw from, or ``None`` (the env's ``n_areas``)
    :param weights: their relative probabilities, or ``None`` (equal)
    :param baseline: the REINFORCE baseline, which must judge missions of any size (``None``:
        no baseline, as in imitation)
    :raises ValueError: naming the bad size or weight, or a baseline that cannot mix sizes
    """
    if sizes is None:
        if weights is not None:
            raise ValueError("mission_size_weights needs mission_sizes")
        return None, None
    sizes = list(sizes) if isinstance(sizes, (list, tuple)) else [sizes]
    if not sizes:
        raise ValueError("mission_sizes is empty (None: the env's n_areas)")
    for i, n in enumerate(sizes):
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 2:
            raise ValueError(f"mission_sizes[{i}] = {n!r}: every size must be an integer >= 2")
    if baseline is not None and not baseline.mixes_sizes:
        raise ValueError(
            f"mission_sizes needs a baseline that judges each mission by its own rows (shared, "
            f"exponential, critic, none); baseline {baseline.name!r} holds missions of one size"
        )
    if baseline is not None and min(sizes) < baseline.n_starts:
        raise ValueError(
            f"mission_sizes: {min(sizes)} areas are fewer than the shared baseline's "
            f"n_rollouts={baseline.n_starts} (its forced first areas)"
        )
    if weights is None:
        probs = np.full(len(sizes), 1.0 / len(sizes))
    else:
        weights = list(weights) if isinstance(weights, (list, tuple)) else [weights]
        if len(weights) != len(sizes):
            raise ValueError(
                f"mission_size_weights has {len(weights)} entries for {len(sizes)} mission_sizes"
            )
        for i, w in enumerate(weights):
            if isinstance(w, bool) or not isinstance(w, (int, float, np.number)) or not w >= 0:
                raise ValueError(f"mission_size_weights[{i}] = {w!r}: weights must be numbers >= 0")
        total = float(sum(weights))
        if not total > 0 or not np.isfinite(total):
            raise ValueError(f"mission_size_weights sum to {total}: at least one must be > 0 (and finite)")
        probs = np.asarray(weights, dtype=np.float64) / total
    return [int(n) for n in sizes], [float(p) for p in probs]


def check_sizes_fit(sizes: Sequence[int] | None, max_areas: int) -> None:
    """Every size of ``mission_sizes`` fits the env's ``max_areas`` (the policy's ``N``).

    :raises ValueError: naming the largest size and the ``max_areas`` it needs
    """
    if sizes is not None and max(sizes) > max_areas:
        raise ValueError(
            f"mission_sizes: {max(sizes)} areas exceed the env's max_areas={max_areas} "
            f"(give env_kwargs max_areas >= {max(sizes)})"
        )


class SizeViews:
    """Views of one policy for smaller mission sizes, sharing its parameters (built once each).

    :param policy: the trained policy (its ``N`` = ``max_areas``)
    """

    def __init__(self, policy: RouteFormerPolicy) -> None:
        self.policy = policy
        self._views: dict[int, RouteFormerPolicy] = {}

    def __call__(self, n_areas: int) -> RouteFormerPolicy:
        """The policy, or for a smaller ``n_areas`` its view for that size, in the policy's
        training mode.

        :param n_areas: the areas of every mission of the batch
        """
        if n_areas >= int(self.policy.observation_space["area_mask"].shape[0]):
            return self.policy
        view = self._views.get(n_areas)
        if view is None:
            view = self._views[n_areas] = self.policy.with_max_areas(n_areas, share_parameters=True)
        if view.training != self.policy.training:
            view.set_training_mode(self.policy.training)
        return view


def spread_over_sizes(count: int, sizes: Sequence[int]) -> list[tuple[int, int]]:
    """``(size, missions)`` pairs that spread ``count`` missions evenly over ``sizes`` (the first
    ``count mod len(sizes)`` sizes get one more): how validation sets of mixed sizes are drawn."""
    k = len(sizes)
    return [(int(n), count // k + (i < count % k)) for i, n in enumerate(sizes)]


def greedy_costs_by_size(
    player_for: Callable[[RouteFormerPolicy], EpisodePlayer], views: SizeViews, missions: Sequence[Mission]
) -> np.ndarray:
    """Greedy costs of missions of any sizes, the missions of each size played together by the
    policy's view for that size (so small missions are not padded to the largest).

    :param player_for: the algorithm's player of a policy (its cost model, fixed and solved heads)
    :param views: the trained policy's size views
    :return: ``(len(missions),)``
    """
    sizes = np.array([m.n_areas for m in missions])
    costs = np.empty(len(missions), dtype=np.float64)
    for n in np.unique(sizes):
        rows = np.flatnonzero(sizes == n)
        costs[rows] = player_for(views(int(n))).greedy_costs([missions[i] for i in rows])
    return costs


class MixedSizeMissions:
    """The missions of REINFORCE's updates and validation (a mixin of ``REINFORCE``): drawn from
    the env's regime by the algorithm's mission RNG, of the env's size or, with
    ``mission_sizes``, of a size drawn for each update, and played by the policy's view for
    their size.

    The host provides ``_env_config()``, ``_mission_rng`` (a numpy ``Generator``),
    ``mission_sizes`` / ``mission_size_weights`` (:func:`check_mission_sizes`), ``policy``,
    ``player_for(policy)`` and ``_size_views`` (:class:`SizeViews` of ``policy``).
    """

    mission_sizes: list[int] | None
    mission_size_weights: list[float] | None
    policy: RouteFormerPolicy
    _mission_rng: np.random.Generator
    _size_views: SizeViews

    def draw_missions(self, count: int, n_areas: int | None = None) -> list[Mission]:
        """Draw ``count`` missions of the env's regime (seeded by the algorithm's seed).

        :param count: number of missions
        :param n_areas: their areas (default: the env's ``n_areas``)
        """
        cfg = self._env_config()  # type: ignore[attr-defined]
        n = cfg.n_areas if n_areas is None else int(n_areas)
        corners = make_corners(cfg.regime, n, count, self._mission_rng)
        return [Mission(c, sweep_width=cfg.sweep_width, validate=False) for c in corners]

    def draw_size(self) -> int:
        """The areas per mission of the next update: the env's ``n_areas``, or with
        ``mission_sizes`` one of them drawn with ``mission_size_weights`` (the mission RNG)."""
        sizes = self.mission_sizes
        if sizes is None:
            return int(self._env_config().n_areas)  # type: ignore[attr-defined]
        if len(sizes) == 1:  # no draw: the same missions as without mission_sizes
            return int(sizes[0])
        return int(sizes[self._mission_rng.choice(len(sizes), p=self.mission_size_weights)])

    def policy_for_size(self, n_areas: int) -> RouteFormerPolicy:
        """The trained policy, or for a smaller ``n_areas`` its view for that size sharing its
        parameters (cached, in the same training mode): batches of small missions are padded to
        their own size, and gradients land on the trained policy's tensors.

        :param n_areas: the areas of every mission of the batch
        """
        return self._size_views(n_areas)

    def draw_validation_missions(self, count: int) -> list[Mission]:
        """``count`` validation missions: of the env's size, or spread evenly over
        ``mission_sizes`` (the first ``count mod len(mission_sizes)`` sizes get one more).

        :param count: number of missions
        """
        if self.mission_sizes is None:
            return self.draw_missions(count)
        return [m for n, c in spread_over_sizes(count, self.mission_sizes) for m in self.draw_missions(c, n)]

    def greedy_costs(self, policy: RouteFormerPolicy, missions: list[Mission]) -> np.ndarray:
        """Greedy costs of ``policy`` on any number of missions of any sizes (eval mode, no autograd).

        For the trained policy, the missions of each size are played together by its view for
        that size (:meth:`policy_for_size`), so small missions are not padded to the largest.

        :return: ``(len(missions),)``
        """
        player_for = self.player_for  # type: ignore[attr-defined]
        if policy is not self.policy:
            return player_for(policy).greedy_costs(missions)
        return greedy_costs_by_size(player_for, self._size_views, missions)


__all__ = [
    "MixedSizeMissions",
    "SizeViews",
    "check_mission_sizes",
    "check_sizes_fit",
    "greedy_costs_by_size",
    "spread_over_sizes",
]
