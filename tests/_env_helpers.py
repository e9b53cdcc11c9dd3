"""Shared helpers of the env and policy tests: masked random actions, episode rollouts, a toy head."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from envs.heads import Head


def masked_action(obs: dict[str, np.ndarray], mode: str, rng: np.random.Generator) -> np.ndarray | int:
    """A uniformly random valid action read off one observation (the default heads).

    Joint mode uses the conditional masks (``corner_mask[area]``, ``pattern_mask[area, corner]``),
    as a policy would.
    """
    if mode == "sequential":
        return int(rng.choice(np.flatnonzero(obs["action_mask"])))
    n = obs["area_mask"].shape[0]
    area = int(rng.choice(np.flatnonzero(obs["action_mask"][:n])))
    corner = int(rng.choice(np.flatnonzero(obs["corner_mask"][area])))
    pattern = int(rng.choice(np.flatnonzero(obs["pattern_mask"][area, corner])))
    return np.array([area, corner, pattern])


def batch_masked_actions(obs: dict[str, np.ndarray], mode: str, rng: np.random.Generator) -> np.ndarray:
    """Vectorised :func:`masked_action` for a batched observation ``(B, ...)``."""

    def pick(mask: np.ndarray) -> np.ndarray:
        return (rng.random(mask.shape) * (mask > 0) + (mask > 0)).argmax(axis=-1)

    if mode == "sequential":
        return pick(obs["action_mask"])
    rows = np.arange(obs["area_mask"].shape[0])
    n = obs["area_mask"].shape[1]
    area = pick(obs["action_mask"][:, :n])
    corner = pick(obs["corner_mask"][rows, area])
    pattern = pick(obs["pattern_mask"][rows, area, corner])
    return np.stack([area, corner, pattern], axis=1)


def rollout(env: Any, rng: np.random.Generator, **reset_kwargs: Any) -> tuple[list, float, dict]:
    """Play one episode with masked random actions.

    :return: the observations (the first after reset), the return and the last info
    """
    obs, _ = env.reset(**reset_kwargs)
    observations, ret, done, info = [obs], 0.0, False, {}
    while not done:
        obs, reward, term, trunc, info = env.step(masked_action(obs, env.config.action_mode, rng))
        observations.append(obs)
        ret += reward
        done = term or trunc
    return observations, ret, info


class DirectionHead(Head):
    """Toy head for plug-in tests: spiral direction (0 ccw, 1 cw); only the spiral has a choice,
    lawnmowers take 0. Its choice changes nothing (same length either way in this toy)."""

    name = "direction"
    mask_key = "direction_mask"
    pending_key = "pending_direction"

    def n_actions(self) -> int:
        return 2

    def table(self, state, rows, shape):
        t = np.zeros(shape[1:], dtype=bool)
        t[..., 0] = True
        t[:, :, 2, 1] = True  # pattern 2 (spiral): both directions
        return t[None]

    def apply(self, state, rows, choices):
        pass


# A small RouteFormerPolicy for the policy tests (one config, so the tests compare like with like).
SMALL_POLICY = {"embed_dim": 32, "n_layers": 2, "n_attention_heads": 4, "mode_dim": 16}


def small_policy(n: int, seed: int = 0, **kwargs: Any) -> Any:
    """A :data:`SMALL_POLICY` ``RouteFormerPolicy`` for ``n`` areas, initialised from torch seed
    ``seed``, in evaluation mode; ``kwargs`` override the config."""
    import torch as th

    from rf_sb3.policy import RouteFormerPolicy
    from rf_sb3.policy.observation import action_space, observation_space

    th.manual_seed(seed)
    policy = RouteFormerPolicy(
        observation_space(n), action_space(n), lambda _: 1e-3, **{**SMALL_POLICY, **kwargs}
    )
    policy.set_training_mode(False)
    return policy


def save_tiny_maskable_ppo(path: Path, n_areas: int, max_areas: int) -> Path:
    """Save a tiny untrained MaskablePPO + RouteFormerPolicy (CPU, seed 0) on
    ``CoverageRoutingEnv(n_areas, max_areas)`` to ``path`` and return ``path``."""
    from sb3_contrib import MaskablePPO

    from envs import CoverageRoutingEnv
    from rf_sb3.policy import RouteFormerPolicy

    env = CoverageRoutingEnv(n_areas=n_areas, max_areas=max_areas)
    model = MaskablePPO(
        RouteFormerPolicy,
        env,
        n_steps=16,
        batch_size=16,
        policy_kwargs={"embed_dim": 16, "n_layers": 1, "n_attention_heads": 2, "mode_dim": 8},
        seed=0,
        device="cpu",
    )
    model.save(path)
    return path


# `rf-sb3 tune` in its smallest form: one REINFORCE trial of 100 steps, scored once on 8 missions
# of 5 areas by a tiny policy (append --reference, --study-name and the outputs).
TINY_TUNE_ARGV = [
    "tune",
    "--algo",
    "reinforce",
    "--n-trials",
    "1",
    "-n",
    "100",
    "--n-evaluations",
    "1",
    "--n-val",
    "8",
]
TINY_TUNE_PARAMS = [
    "n_envs:8",
    "baseline_kwargs:{n_eval: 8}",
    "policy_kwargs:{embed_dim: 16, n_attention_heads: 2, n_layers: 1}",
]
TINY_TUNE_OVERRIDES = ["--env-kwargs", "n_areas:5", "--params", *TINY_TUNE_PARAMS]
