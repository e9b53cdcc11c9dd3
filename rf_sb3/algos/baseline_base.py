"""The base of the REINFORCE baselines: the :class:`BaselineContext` protocol a baseline may use,
:class:`SimpleContext` (one built from its parts) and :class:`Baseline` (``"none"``, every hook a
no-op). The baselines themselves and :func:`~rf_sb3.algos.baselines.make_baseline`:
:mod:`rf_sb3.algos.baselines`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import torch as th

from envs import Mission
from rf_sb3.policy.player import EpisodePlayer
from rf_sb3.policy.routeformer_policy import RouteFormerPolicy

BASELINES: tuple[str, ...] = ("rollout", "critic", "shared", "exponential", "none")


class BaselineContext(Protocol):
    """What a baseline may use (``REINFORCE`` is one; :class:`SimpleContext` another)."""

    @property
    def policy(self) -> RouteFormerPolicy:
        """The policy being trained."""
        ...

    @property
    def player(self) -> EpisodePlayer:
        """Plays episodes of :attr:`policy` with the env's cost model and fixed heads
        (:meth:`EpisodePlayer.with_policy` plays another policy the same way)."""
        ...

    def draw_missions(self, count: int) -> list[Mission]:
        """``count`` fresh missions of the training regime and size."""
        ...


@dataclass
class SimpleContext:
    """A :class:`BaselineContext` from its three parts (tests, custom training loops).

    :param policy: the policy being trained
    :param player: the player of ``policy``
    :param draw_missions: ``count -> missions``
    """

    policy: RouteFormerPolicy
    player: EpisodePlayer
    draw_missions: Callable[[int], list[Mission]]


class Baseline:
    """No baseline: ``b(s) = 0``; also the base class with every hook as a no-op."""

    name = "none"
    #: the multi-start count: starts (forced first areas) per mission in a batch, the shared
    #: baseline's ``n_rollouts`` option (only it uses more than one)
    n_starts = 1
    #: square symmetries each mission is played in (only the shared baseline uses more than one)
    augment = 1
    #: judges a batch of any one size (REINFORCE's ``mission_sizes``); the rollout baseline's
    #: frozen policy and held evaluation set are of one size
    mixes_sizes = True

    @property
    def rows_per_mission(self) -> int:
        """Rows of a batch per drawn mission: ``n_starts * augment``."""
        return self.n_starts * self.augment

    def rows_text(self) -> str:
        """How a mission becomes rows, for error messages."""
        if self.augment > 1:
            return (
                f"(n_rollouts={self.n_starts} starts x augment={self.augment} symmetries "
                f"= {self.rows_per_mission} rows per mission)"
            )
        return f"n_rollouts={self.n_starts}"

    def missions_per_update(self, num_envs: int, batch_size: int | None = None) -> int:
        """Distinct missions per update of an env of ``num_envs`` rows: ``num_envs`` is
        missions × starts × symmetries (:attr:`rows_per_mission`).

        :param num_envs: the env's rows
        :param batch_size: the missions per update asked for, checked against the env (``None``: any)
        :raises ValueError: ``num_envs`` is not a multiple of :attr:`rows_per_mission`, or
            ``batch_size`` differs from the env's missions per update
        """
        if num_envs % self.rows_per_mission:
            raise ValueError(
                f"env.num_envs={num_envs} is not a multiple of {self.rows_text()}: "
                f"n_envs counts rows, missions x starts x symmetries"
            )
        missions = num_envs // self.rows_per_mission
        if batch_size is not None and batch_size != missions:
            raise ValueError(
                f"batch_size={batch_size} conflicts with the env: {num_envs} env rows / "
                f"{self.rows_text()} give {missions} missions per update (leave batch_size unset, "
                f"or give an env of batch_size * {self.rows_per_mission} rows)"
            )
        return missions

    def setup(self, ctx: BaselineContext) -> None:
        """Bind the baseline to its context (called once the policy exists, and again after a load)."""
        self.ctx = ctx

    def expand(self, missions: list[Mission]) -> list[Mission]:
        """The rows a batch of drawn missions is played as: :attr:`rows_per_mission` consecutive rows
        per mission (here copies of it).

        :param missions: the ``M`` distinct missions of an update
        :return: ``M * rows_per_mission`` missions, grouped by drawn mission
        """
        return [m for m in missions for _ in range(self.rows_per_mission)]

    def first_areas(self, n_missions: int, n_areas: int) -> np.ndarray | None:
        """Forced first area of each of the ``n_missions * rows_per_mission`` rows, or ``None`` (free)."""
        return None

    def values(self, missions: list[Mission], obs: dict[str, th.Tensor], costs: th.Tensor) -> th.Tensor:
        """Baseline cost of every row of the batch.

        :param missions: the ``E`` missions of the batch, one per row
        :param obs: the reset observation of the batch, ``(E, ...)`` tensors
        :param costs: ``(E,)`` the sampled episodes' costs
        :return: ``(E,)``
        """
        return th.zeros(len(missions), device=costs.device)

    def update(self, costs: th.Tensor) -> dict[str, float]:
        """Learn from the batch's sampled costs ``(E,)``; returns values to log."""
        return {}

    def epoch_end(self) -> dict[str, float]:
        """Once per epoch; returns values to log."""
        return {}

    def reset_to_policy(self) -> None:
        """The policy's weights were replaced (warm start, load): drop what was derived from the old ones."""

    def torch_modules(self) -> dict[str, Any]:
        """Attribute name → module/optimizer saved with its ``state_dict``."""
        return {}

    def get_state(self) -> dict[str, Any]:
        return {}

    def set_state(self, state: dict[str, Any]) -> None:
        pass
