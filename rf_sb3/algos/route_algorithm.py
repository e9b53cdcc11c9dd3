"""What REINFORCE and Imitation share as SB3 algorithms of a :class:`RouteFormerPolicy`.

The policy is built and checked the same way, both play episodes with the env's cost model and
fixed/solved heads through an :class:`~rf_sb3.policy.player.EpisodePlayer`, both log SB3's
``time/`` keys, and both keep a loaded model's torch RNG state aside until it learns, so
``load`` leaves the caller's global RNG states alone while a resumed run continues its own
random stream.
"""

from __future__ import annotations

from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv

from rf_sb3.algos.rng_state import global_rng_states, set_global_rng_states
from rf_sb3.policy.player import EpisodePlayer
from rf_sb3.policy.routeformer_policy import RouteFormerPolicy

SelfRouteFormerAlgorithm = TypeVar("SelfRouteFormerAlgorithm", bound="RouteFormerAlgorithm")

#: saved attributes holding the torch CPU / CUDA RNG states (not constructor arguments)
_RNG_ATTRS: tuple[str, str] = ("_torch_rng_state", "_cuda_rng_state")


class RouteFormerAlgorithm(BaseAlgorithm):
    """Base of the algorithms that train a :class:`RouteFormerPolicy` by playing whole episodes
    (the env gives the spaces, the regime, the size and the cost model; it is not stepped).

    Subclasses call :meth:`_build_policy` and :meth:`_take_saved_rng_state` in ``_setup_model``,
    :meth:`_apply_saved_rng_state` at the start of ``learn``, and save through this class's
    :meth:`save`, which stores the torch RNG states.
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"RouteFormerPolicy": RouteFormerPolicy}
    policy: RouteFormerPolicy
    #: validation missions (or their count before they are drawn) and their reference costs ``(M,)``
    val_missions: list[Any] | int | None
    reference_costs: np.ndarray | None
    #: ``learn`` calls ``rf_sb3.callbacks.call_update_end`` after every update, so checkpoints,
    #: signals and time budgets land exactly between two updates
    calls_update_end: ClassVar[bool] = True
    #: missions per batch when grading a set greedily (validation, the rollout baseline's
    #: evaluation set of ``n_eval`` missions): 256 instead of the player's 1024 keeps a grading
    #: pass's edge tensors to a quarter (about 115 MB less peak memory at n = 20, d = 128) and was
    #: faster on this CPU (3.52 against 4.15 s for 1,024 missions); a subclass may raise it for a GPU
    eval_batch_size: ClassVar[int] = 256
    #: ``(cpu, cuda or None)`` torch RNG states of a loaded model, applied when it learns
    _pending_rng_state: tuple[th.Tensor, th.Tensor | None] | None = None

    # ------------------------------------------------------------------ setup
    def _build_policy(self) -> None:
        """SB3's policy construction (learning-rate schedule, seeding, device), checked to be a
        :class:`RouteFormerPolicy`."""
        self._setup_lr_schedule()
        self.set_random_seed(self.seed)
        self.policy = self.policy_class(  # type: ignore[assignment]
            self.observation_space, self.action_space, self.lr_schedule, **self.policy_kwargs
        )
        self.policy = self.policy.to(self.device)
        if not isinstance(self.policy, RouteFormerPolicy):
            raise TypeError(
                f"{type(self).__name__} needs a RouteFormerPolicy, got {type(self.policy).__name__}"
            )

    def _env_config(self) -> Any:
        """The ``envs.config.EnvConfig`` of the env (batched or a VecEnv of single envs)."""
        return self.env.get_attr("config", indices=[0])[0]

    def _set_episode_kwargs(self) -> Any:
        """Store the env's cost model and fixed/solved heads as ``episode_kwargs`` (saved with the
        model, so a model loaded without an env plays the same episodes).

        :return: the env's ``EnvConfig``
        """
        cfg = self._env_config()
        self.episode_kwargs = {
            "cost_model": cfg.cost_model,
            "fixed_heads": dict(cfg.fixed_heads),
            "solved_heads": tuple(cfg.solved_heads),
        }
        return cfg

    def player_for(self, policy: RouteFormerPolicy) -> EpisodePlayer:
        """The :class:`EpisodePlayer` of ``policy`` with the env's cost model, fixed and solved heads."""
        return EpisodePlayer(policy, batch_size=self.eval_batch_size, **getattr(self, "episode_kwargs", {}))

    @property
    def player(self) -> EpisodePlayer:
        """The :class:`EpisodePlayer` of the trained policy."""
        return self.player_for(self.policy)

    # ------------------------------------------------------------ validation
    def _check_reference_costs(self) -> None:
        """``reference_costs`` (when given) has one entry per validation mission."""
        missions, ref = self.val_missions, self.reference_costs
        if isinstance(missions, list) and missions and ref is not None and len(ref) != len(missions):
            raise ValueError(f"reference_costs has {len(ref)} entries for {len(missions)} val_missions")

    def _greedy_gap_logs(self, costs: np.ndarray) -> dict[str, float]:
        """``eval/val_cost`` of greedy validation costs ``(M,)``, and ``eval/val_gap`` against
        ``reference_costs`` when it is set."""
        logs = {"eval/val_cost": float(costs.mean())}
        if self.reference_costs is not None:
            logs["eval/val_gap"] = float((costs / self.reference_costs - 1.0).mean())
        return logs

    # ---------------------------------------------------------------- logging
    def _record_time_logs(self, steps_start: int, missions_start: int, elapsed: float) -> None:
        """SB3's ``time/fps``, ``time/time_elapsed``, ``time/total_timesteps``, ``train/n_updates``
        and our ``time/missions_per_s`` over the ``elapsed`` seconds since ``learn`` started at
        ``steps_start`` env steps and ``missions_start`` missions."""
        elapsed = max(elapsed, 1e-9)
        self.logger.record("time/fps", int((self.num_timesteps - steps_start) / elapsed))
        self.logger.record("time/time_elapsed", int(elapsed), exclude="tensorboard")
        self.logger.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
        self.logger.record("time/missions_per_s", (self._missions_done - missions_start) / elapsed)
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")

    # ------------------------------------------------------------- RNG state
    def _take_saved_rng_state(self) -> None:
        """Set a loaded model's saved torch RNG states aside (applied when it learns)."""
        cpu_state, cuda_state = (self.__dict__.pop(name, None) for name in _RNG_ATTRS)
        self._pending_rng_state = None if cpu_state is None else (cpu_state, cuda_state)

    def _apply_saved_rng_state(self) -> None:
        """A loaded model continues its own random stream: its saved states become the global ones."""
        if self._pending_rng_state is None:
            return
        cpu_state, cuda_state = self._pending_rng_state
        th.set_rng_state(cpu_state)
        if cuda_state is not None and self.device.type == "cuda":
            th.cuda.set_rng_state(cuda_state, self.device)
        self._pending_rng_state = None

    def predict(  # type: ignore[override]
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
        action_masks: np.ndarray | None = None,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """The policy's action, as ``MaskablePPO.predict`` (with ``action_masks``).

        :param observation: the env's observation (one, or a VecEnv batch)
        :param state: unused (no recurrent state)
        :param episode_start: unused
        :param deterministic: greedy actions
        :param action_masks: optional flat ``(B, N + K + P)`` mask, AND-ed with the observation's
        :return: ``(actions, state)``
        """
        return self.policy.predict(
            observation, state, episode_start, deterministic, action_masks=action_masks
        )

    # ------------------------------------------------------------ save/load
    def save(self, path: Any, exclude: Any = None, include: Any = None) -> None:
        """SB3's ``save``, plus the torch RNG states (a loaded model's own, if it has not learned since)."""
        if self._pending_rng_state is not None:
            self._torch_rng_state, self._cuda_rng_state = self._pending_rng_state
        else:
            self._torch_rng_state = th.get_rng_state()
            self._cuda_rng_state = th.cuda.get_rng_state(self.device) if self.device.type == "cuda" else None
        try:
            super().save(path, exclude=exclude, include=include)
        finally:
            for name in _RNG_ATTRS:
                self.__dict__.pop(name, None)

    @classmethod
    def load(  # type: ignore[override]
        cls: type[SelfRouteFormerAlgorithm],
        path: Any,
        env: GymEnv | None = None,
        device: th.device | str = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        **kwargs: Any,
    ) -> SelfRouteFormerAlgorithm:
        """SB3's ``load``; the caller's global python/numpy/torch RNG states are left as they were.

        The saved torch RNG state is applied when the loaded model starts to ``learn``, so a run
        saved between two updates continues with the identical next update.
        """
        states = global_rng_states()
        try:
            return super().load(
                path,
                env=env,
                device=device,
                custom_objects=custom_objects,
                print_system_info=print_system_info,
                force_reset=force_reset,
                **kwargs,
            )
        finally:
            set_global_rng_states(states)

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_train_logs", "_pending_rng_state"]


__all__ = ["RouteFormerAlgorithm"]
