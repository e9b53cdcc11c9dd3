"""Greedy validation of a model on a fixed seeded set of missions, and a reference solver's costs.

Two paths give the greedy cost of each validation mission:

* REINFORCE: ``model.greedy_costs(model.policy, missions)`` (encodes each mission once);
* any other SB3 model: ``model.predict(obs, deterministic=True)`` step by step on a separate
  ``CoverageRoutingVecEnv`` (the training env is left alone, so PPO's rollout state survives), the
  missions loaded with ``set_options`` and each row's cost the negated return of its first episode.
"""

from __future__ import annotations

import inspect
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from envs import Mission, make_missions
from envs.config import EnvConfig
from envs.vec_env import CoverageRoutingVecEnv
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


def _predict_costs(model: Any, missions: Sequence[Mission], env: CoverageRoutingVecEnv) -> np.ndarray:
    pass_masks = "action_masks" in inspect.signature(model.predict).parameters
    e = env.num_envs
    out: list[np.ndarray] = []
    for start in range(0, len(missions), e):
        chunk = list(missions[start : start + e])
        rows = chunk + chunk[:1] * (e - len(chunk))
        env.set_options([{"mission": m} for m in rows])
        obs = env.reset()
        costs = np.zeros(e)
        done = np.zeros(e, dtype=bool)
        for _ in range(10 * env.config.max_areas * len(env.config.heads) + 10):
            extra = {"action_masks": env.action_masks()} if pass_masks else {}
            actions, _ = model.predict(obs, deterministic=True, **extra)
            obs, rewards, dones, _ = env.step(actions)
            costs[~done] -= rewards[~done]
            done |= dones
            if done.all():
                break
        else:
            raise RuntimeError(f"validation episodes did not end (rows {np.flatnonzero(~done).tolist()})")
        out.append(costs[: len(chunk)])
    return np.concatenate(out)


class Validator:
    """Greedy costs of a model on fixed missions, and the score a study minimizes.

    :param missions: the validation missions
    :param env_kwargs: keyword arguments of the env the model was trained on
    :param reference: ``(len(missions),)`` reference costs; given, the score is the mean gap
        ``cost / reference − 1``, else the mean cost
    :param max_envs: rows of the evaluation env of the ``predict`` path
    """

    def __init__(
        self,
        missions: Sequence[Mission],
        env_kwargs: Mapping[str, Any],
        reference: np.ndarray | None = None,
        max_envs: int = 64,
    ) -> None:
        if not missions:
            raise ValueError("the validation set is empty")
        if reference is not None and len(reference) != len(missions):
            raise ValueError(f"{len(reference)} reference costs for {len(missions)} validation missions")
        self.missions = list(missions)
        self.env_kwargs = dict(env_kwargs)
        self.reference = None if reference is None else np.asarray(reference, dtype=np.float64)
        self.max_envs = max_envs
        self._env: CoverageRoutingVecEnv | None = None

    def costs(self, model: Any) -> np.ndarray:
        """Greedy cost of each validation mission under ``model``'s policy.

        :param model: a REINFORCE model (its ``greedy_costs``) or any SB3 model (``predict``)
        :return: ``(len(missions),)``
        """
        greedy = getattr(model, "greedy_costs", None)
        if callable(greedy):
            return np.asarray(greedy(model.policy, self.missions), dtype=np.float64)
        return self.predict_costs(model)

    def predict_costs(self, model: Any) -> np.ndarray:
        """Greedy costs through ``model.predict(obs, deterministic=True)`` on a separate env.

        :param model: any SB3 model of the coverage-routing observation
        """
        if self._env is None:
            self._env = CoverageRoutingVecEnv(min(self.max_envs, len(self.missions)), **self.env_kwargs)
        return _predict_costs(model, self.missions, self._env)

    def score(self, costs: np.ndarray) -> dict[str, float]:
        """``{"val_cost": mean cost, "val_gap": mean gap (with a reference), "value": the objective}``.

        :param costs: ``(len(missions),)`` greedy costs
        """
        out = {"val_cost": float(np.mean(costs))}
        if self.reference is not None:
            out["val_gap"] = float(np.mean(costs / self.reference - 1.0))
        out["value"] = out.get("val_gap", out["val_cost"])
        return out
