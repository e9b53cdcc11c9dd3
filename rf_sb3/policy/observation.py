"""Reset observations (``docs/observation.md``, joint mode) of given missions, without an env loop.

The arrays come from the env's own batched dynamics (:class:`envs.batch.CoverageBatch`), so they
are exactly what ``CoverageRoutingEnv.reset(options={"mission": m})`` returns, stacked. A planner or
a benchmark then decodes the whole batch with :meth:`RouteFormerPolicy.rollout`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import torch as th
from gymnasium import spaces

from envs.batch import CoverageBatch
from envs.config import N_CORNERS, EnvConfig, build_spaces
from envs.mission import Mission


def env_config(
    max_areas: int,
    cost_model: str = "transit",
    fixed_heads: Mapping[str, int] | None = None,
    solved_heads: Sequence[str] = (),
    n_corners: int = N_CORNERS,
) -> EnvConfig:
    """The joint-mode env configuration of a policy serving missions of up to ``max_areas`` areas
    (and up to ``n_corners`` corners per area: fewer are padded and masked)."""
    return EnvConfig.make(
        n_areas=max_areas,
        max_areas=max_areas,
        n_corners=n_corners,
        action_mode="joint",
        cost_model=cost_model,
        fixed_heads=fixed_heads,
        solved_heads=tuple(solved_heads),
    )


def reset_observation(
    missions: Sequence[Mission],
    max_areas: int | None = None,
    cost_model: str = "transit",
    fixed_heads: Mapping[str, int] | None = None,
    solved_heads: Sequence[str] = (),
    n_corners: int = N_CORNERS,
) -> dict[str, np.ndarray]:
    """The step-0 observation of each mission, stacked into ``(B, ...)`` arrays.

    :param missions: missions of up to ``n_corners`` corners per area (areas with fewer are padded;
        ``corner_mask`` masks the padded slots)
    :param max_areas: padding size ``N`` (default: the largest mission)
    :param cost_model: ``"transit"``, ``"mission"`` or ``"tsp"``
    :param fixed_heads: e.g. ``{"pattern": 0}``: that head's mask allows only the given value
    :param solved_heads: e.g. ``("start", "pattern")``: their masks allow only the placeholder 0
    :param n_corners: ``K`` of the observation (the policy's)
    """
    if not missions:
        raise ValueError("reset_observation needs at least one mission")
    n = max(m.n_areas for m in missions) if max_areas is None else int(max_areas)
    batch = CoverageBatch(len(missions), env_config(n, cost_model, fixed_heads, solved_heads, n_corners))
    batch.load_missions(np.arange(len(missions)), missions)
    return batch.observe()


def observation_space(max_areas: int) -> spaces.Dict:
    """The env's joint-mode observation space (for building a policy without an env)."""
    return build_spaces(env_config(max_areas))[0]


def action_space(max_areas: int) -> spaces.MultiDiscrete:
    """The env's joint action space ``MultiDiscrete([N, K, P])``."""
    return build_spaces(env_config(max_areas))[1]


def to_tensors(obs: Mapping[str, np.ndarray], device: th.device | str = "cpu") -> dict[str, th.Tensor]:
    """Numpy observation dict → float tensors on ``device`` (as SB3's preprocessing gives)."""
    return {key: th.as_tensor(np.asarray(v), device=device).float() for key, v in obs.items()}
