"""Greedy validation of a model on a fixed seeded set of missions, and a reference solver's costs.

The greedy cost of each validation mission comes from the
:class:`~rf_sb3.policy.player.EpisodePlayer` of the model's ``RouteFormerPolicy`` (REINFORCE and
MaskablePPO alike): the missions are encoded once and decoded in torch with the env's cost model
and fixed heads; the training env is not touched, so PPO's rollout state survives.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from envs import Mission, make_missions
from envs.config import EnvConfig
from rf_sb3.policy import EpisodePlayer, RouteFormerPolicy
from rf_sb3.solvers import solve, solver_options


def env_config(env_kwargs: Mapping[str, Any]) -> EnvConfig:
    """The env's configuration (validates the keyword arguments).

    :param env_kwargs: keyword arguments of ``CoverageRoutingEnv``
    :raises ValueError: naming a bad keyword argument
    """
    try:
        return EnvConfig.make(**dict(env_kwargs))
    except TypeError as exc:
        raise ValueError(f"bad env_kwargs {sorted(env_kwargs)}: {exc}") from exc


def validation_missions(cfg: EnvConfig, count: int, seed: int) -> list[Mission]:
    """``count`` missions of the env's regime, size and sweep width, seeded.

    :param cfg: the env configuration
    :param count: number of missions (>= 1)
    :param seed: generator seed
    """
    if count < 1:
        raise ValueError(f"the validation set needs at least 1 mission, got {count}")
    return make_missions(cfg.regime, cfg.n_areas, count, seed=seed, sweep_width=cfg.sweep_width)


def check_reference(method: str) -> None:
    """:raises ValueError: naming an unknown solver method"""
    solver_options(method)


def reference_costs(missions: Sequence[Mission], method: str, cost_model: str) -> np.ndarray:
    """The solver's plan cost of every mission under the env's cost model.

    :param missions: the validation missions
    :param method: a solver name of ``rf_sb3.solvers.solve`` (e.g. ``"local_search"``)
    :param cost_model: the env's cost model
    :return: ``(len(missions),)``
    """
    options = {"cost_model": cost_model} if "cost_model" in solver_options(method) else {}
    return np.array([solve(m, method, **options).cost for m in missions], dtype=np.float64)


class Validator:
    """Greedy costs of a model on fixed missions, and the score a study minimizes.

    :param missions: the validation missions
    :param env_kwargs: keyword arguments of the env the model was trained on
    :param reference: ``(len(missions),)`` reference costs; given, the score is the mean gap
        ``cost / reference − 1``, else the mean cost
    :param batch_size: missions decoded together
    """

    def __init__(
        self,
        missions: Sequence[Mission],
        env_kwargs: Mapping[str, Any],
        reference: np.ndarray | None = None,
        batch_size: int = 256,
    ) -> None:
        if not missions:
            raise ValueError("the validation set is empty")
        if reference is not None and len(reference) != len(missions):
            raise ValueError(f"{len(reference)} reference costs for {len(missions)} validation missions")
        self.missions = list(missions)
        self.env_kwargs = dict(env_kwargs)
        self.reference = None if reference is None else np.asarray(reference, dtype=np.float64)
        self.config = env_config(self.env_kwargs)
        self.batch_size = batch_size

    def costs(self, model: Any) -> np.ndarray:
        """Greedy cost of each validation mission under ``model``'s policy.

        :param model: an SB3 model whose ``policy`` is a ``RouteFormerPolicy``
        :return: ``(len(missions),)``
        :raises TypeError: for another policy class
        """
        policy = getattr(model, "policy", None)
        if not isinstance(policy, RouteFormerPolicy):
            raise TypeError(f"validation plays RouteFormerPolicy models, got policy {type(policy).__name__}")
        player = EpisodePlayer.for_env_config(policy, self.config, batch_size=self.batch_size)
        return player.greedy_costs(self.missions)

    def score(self, costs: np.ndarray) -> dict[str, float]:
        """``{"val_cost": mean cost, "val_gap": mean gap (with a reference), "value": the objective}``.

        :param costs: ``(len(missions),)`` greedy costs
        """
        out = {"val_cost": float(np.mean(costs))}
        if self.reference is not None:
            out["val_gap"] = float(np.mean(costs / self.reference - 1.0))
        out["value"] = out.get("val_gap", out["val_cost"])
        return out
