"""The env an algorithm gets from an env id: the batched ``CoverageRoutingVecEnv``."""

from __future__ import annotations

from typing import Any

from stable_baselines3.common.type_aliases import GymEnv

from envs import ENV_ID


def env_from_id(
    env: GymEnv | str, algo: str, num_envs: int, seed: int | None, env_kwargs: dict[str, Any] | None
) -> GymEnv:
    """``env`` itself, or for the env id a ``CoverageRoutingVecEnv`` of ``num_envs`` missions.

    :param env: an env, or the env id string
    :param algo: the algorithm's name (for the error)
    :param num_envs: missions stepped together
    :param seed: the VecEnv's seed
    :param env_kwargs: its keyword arguments
    :raises ValueError: for another env id
    """
    if not isinstance(env, str):
        return env
    if env != ENV_ID:
        raise ValueError(f"{algo} builds its batched env only for {ENV_ID!r}, got {env!r}")
    from envs.vec_env import CoverageRoutingVecEnv

    return CoverageRoutingVecEnv(num_envs, seed=seed, **(env_kwargs or {}))
