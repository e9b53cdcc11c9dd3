"""Planning with a trained model: load an SB3 model zip and roll it out through the env.

:class:`PolicyBackend` is the small interface the :class:`~rf_sb3.planner.Planner` needs from a
learned planner: the largest mission it accepts and one rollout per mission.
:class:`SB3PolicyBackend` implements it for any SB3 ``BaseAlgorithm`` whose observation follows
``docs/observation.md`` (``MaskablePPO`` with ``RouteFormerPolicy``, this project's ``REINFORCE``):
each mission is loaded into an ``envs.CoverageRoutingEnv`` (joint mode) with
``reset(options={"mission": ...})``, and all missions of a batch step in lock step, with one
``model.predict`` call per step on the stacked observations (the ``action_mask`` key is also
passed as ``action_masks`` when ``predict`` accepts it, as ``MaskablePPO`` does while training).
"""

from __future__ import annotations

import inspect
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from envs import Mission
from rf_sb3.models.registry import DEFAULT_MODEL, MODELS_DIR, ModelNotFoundError, read_info, resolve

#: the default shipped model's weights (``rf_sb3.models``; ``pyproject.toml`` packages ``rf_sb3/models/*.zip``)
SHIPPED_MODEL = MODELS_DIR / f"{DEFAULT_MODEL}.zip"
ALGOS = ("maskable_ppo", "reinforce")
__all__ = [
    "ALGOS",
    "SHIPPED_MODEL",
    "Decisions",
    "ModelNotFoundError",
    "PolicyBackend",
    "SB3PolicyBackend",
    "detect_algo",
    "load_model",
]


@dataclass(frozen=True)
class Decisions:
    """One rollout's decisions, in visiting order."""

    order: np.ndarray
    corners: np.ndarray
    patterns: np.ndarray


class PolicyBackend(Protocol):
    """What the planner needs from a learned policy."""

    max_areas: int
    n_corners: int

    def rollout(self, missions: Sequence[Mission], deterministic: bool) -> list[Decisions]:
        """One episode per mission: greedy (``deterministic``) or sampled decisions."""
        ...


def _algo_class(name: str) -> Any:
    if name == "maskable_ppo":
        from sb3_contrib import MaskablePPO

        return MaskablePPO
    if name == "reinforce":
        from rf_sb3 import REINFORCE

        return REINFORCE
    raise ValueError(f"unknown algo {name!r}; choose one of {list(ALGOS)}")


def detect_algo(path: Path) -> str:
    """Which algorithm saved a model zip: ``MaskablePPO`` saves PPO's ``clip_range``, this
    project's ``REINFORCE`` its ``baseline_name``.

    :raises ValueError: for an unreadable zip or one saved by another algorithm
    """
    from stable_baselines3.common.save_util import load_from_zip_file

    try:
        data, _, _ = load_from_zip_file(path, load_data=True, device="cpu")
    except Exception as exc:  # a corrupt zip or a policy class that cannot be imported
        raise ValueError(f"{path}: not a readable SB3 model zip ({type(exc).__name__}: {exc})") from exc
    data = data or {}
    if "clip_range" in data:
        return "maskable_ppo"
    if "baseline_name" in data:
        return "reinforce"
    raise ValueError(
        f"{path}: cannot tell which algorithm saved this model (neither MaskablePPO nor REINFORCE); "
        f"pass algo= one of {list(ALGOS)}"
    )


def load_model(path: str | os.PathLike | None = None, algo: str | None = None, device: str = "cpu") -> Any:
    """Load a model: a shipped one by name, a weights-only zip, or a trained SB3 model zip.

    :param path: a ``.zip`` (``MaskablePPO`` / ``REINFORCE`` checkpoint, or a weights-only zip of
        ``rf_sb3.models.weights``), a shipped model's name (``rf_sb3.models.shipped_names()``), or
        ``None``: the default shipped model
    :param algo: ``"maskable_ppo"`` or ``"reinforce"`` for a checkpoint; ``None``: detected
    :param device: torch device
    :return: the SB3 algorithm, or a ``WeightsOnlyModel`` (its ``env_kwargs`` are the env
        keyword arguments the model needs)
    :raises ModelNotFoundError: for a missing file or a name with no shipped weights (naming it
        and the shipped names)
    """
    path = resolve(path)
    if read_info(path) is not None:
        from rf_sb3.models.weights import load_weights

        return load_weights(path, device=device)
    name = algo or detect_algo(path)
    return _algo_class(name).load(path, device=device)


class SB3PolicyBackend:
    """Roll out a loaded SB3 model through ``envs.CoverageRoutingEnv``.

    :param model: an SB3 algorithm with a ``Dict`` observation space as in ``docs/observation.md``
    :param env_kwargs: extra keyword arguments of the env (for example ``fixed_heads``), the same
        as the model was trained with
    """

    def __init__(self, model: Any, env_kwargs: dict | None = None) -> None:
        space = getattr(model, "observation_space", None)
        spaces = getattr(space, "spaces", None)
        if not spaces or "area_mask" not in spaces or "corners" not in spaces:
            raise ValueError(
                "model's observation space is not the coverage-routing Dict observation "
                "(docs/observation.md): it needs 'area_mask' and 'corners'"
            )
        if "head" in spaces:
            raise ValueError(
                "model was trained in the env's sequential mode; the planner needs a joint-mode model"
            )
        self.model = model
        self.max_areas = int(spaces["area_mask"].shape[0])
        self.n_corners = int(spaces["corners"].shape[1])
        self.env_kwargs = dict(env_kwargs or {})
        self._pass_masks = "action_masks" in inspect.signature(model.predict).parameters

    def _make_env(self, mission: Mission) -> Any:
        from envs import CoverageRoutingEnv

        kwargs = {
            "n_areas": mission.n_areas,
            "max_areas": self.max_areas,
            "mode": "joint",
            "sweep_width": mission.sweep_width,
            "invalid_action": "raise",
            **self.env_kwargs,
        }
        return CoverageRoutingEnv(**kwargs)

    def rollout(self, missions: Sequence[Mission], deterministic: bool) -> list[Decisions]:
        """Run one episode per mission, all missions stepping together.

        :param missions: missions with at most :attr:`max_areas` areas of :attr:`n_corners` corners
        :param deterministic: greedy decoding (``True``) or sampling from the policy
        """
        envs_ = [self._make_env(m) for m in missions]
        obs = [env.reset(options={"mission": m})[0] for env, m in zip(envs_, missions)]
        steps: list[list[np.ndarray]] = [[] for _ in missions]
        active = list(range(len(missions)))
        while active:
            batch = {k: np.stack([obs[b][k] for b in active]) for k in obs[active[0]]}
            extra = (
                {"action_masks": batch["action_mask"]} if self._pass_masks and "action_mask" in batch else {}
            )
            actions, _ = self.model.predict(batch, deterministic=deterministic, **extra)
            actions = np.asarray(actions).reshape(len(active), -1)
            still = []
            for j, b in enumerate(active):
                obs[b], _, terminated, truncated, _ = envs_[b].step(actions[j])
                steps[b].append(actions[j, :3].astype(np.int64))
                if not (terminated or truncated):
                    if len(steps[b]) >= missions[b].n_areas:
                        raise RuntimeError(f"mission {b}: episode did not end after {len(steps[b])} steps")
                    still.append(b)
                elif len(steps[b]) != missions[b].n_areas:
                    raise RuntimeError(
                        f"mission {b}: episode ended after {len(steps[b])} steps, "
                        f"expected {missions[b].n_areas}"
                    )
            active = still
        out = []
        for s in steps:
            a = np.stack(s)
            out.append(Decisions(a[:, 0].copy(), a[:, 1].copy(), a[:, 2].copy()))
        return out
