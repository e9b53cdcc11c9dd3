"""What REINFORCE and Imitation share as SB3 algorithms of a :class:`RouteFormerPolicy`.

The constructor (the env, from an env or the gym id; SB3's arguments; gradient clipping; the
validation missions and their reference costs), the policy's construction and checks, the
episode player with the env's cost model and fixed/solved heads
(:class:`~rf_sb3.policy.player.EpisodePlayer`), SB3's ``time/`` and ``train/`` logs, and the
torch RNG state of a loaded model, kept aside until it learns, so ``load`` leaves the caller's
global RNG states alone while a resumed run continues its own random stream.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import safe_mean

from envs import Mission
from rf_sb3.algos.batched_env import env_from_id
from rf_sb3.algos.mission_arrays import arrays_for_missions
from rf_sb3.algos.rng_state import global_rng_states, set_global_rng_states
from rf_sb3.algos.warm_start import init_policy_from
from rf_sb3.callbacks import call_update_end, with_time_budget
from rf_sb3.policy.player import EpisodePlayer
from rf_sb3.policy.routeformer_policy import RouteFormerPolicy

SelfRouteFormerAlgorithm = TypeVar("SelfRouteFormerAlgorithm", bound="RouteFormerAlgorithm")

#: saved attributes holding the torch CPU / CUDA RNG states (not constructor arguments)
_RNG_ATTRS: tuple[str, str] = ("_torch_rng_state", "_cuda_rng_state")


class RouteFormerAlgorithm(BaseAlgorithm):
    """Base of the algorithms that train a :class:`RouteFormerPolicy` by playing whole episodes
    (the env gives the spaces, the regime, the size and the cost model; it is not stepped).

    Subclasses end their ``__init__`` with :meth:`_setup_and_warm_start` (when
    ``_init_setup_model``), call :meth:`_build_policy` and :meth:`_take_saved_rng_state` in
    ``_setup_model``, and implement :meth:`_one_update` (and, where they differ, the other hooks
    of :meth:`learn`, which applies a loaded model's saved RNG state first); this class's
    :meth:`save` stores the torch RNG states.

    :param policy: the policy model (``"RouteFormerPolicy"`` or a subclass)
    :param env: the VecEnv, or the gym id ``"RouteFormer/CoverageRouting-v0"`` to build a batched
        VecEnv of ``n_env_rows`` rows with ``env_kwargs``
    :param learning_rate: Adam learning rate (constant or schedule)
    :param n_env_rows: the rows of the env built from the gym id (unused with an env given)
    :param max_grad_norm: gradient-norm clipping
    :param val_missions: missions (or their count, drawn by the subclass) decoded greedily to log
        the validation cost
    :param reference_costs: ``(len(val_missions),)`` costs of a reference solver on them, to log
        the validation gap ``cost / reference − 1``
    :param env_kwargs: keyword arguments of the batched env when ``env`` is the gym id
    :param stats_window_size: window of the episode statistics
    :param tensorboard_log: tensorboard log directory
    :param policy_kwargs: policy keyword arguments
    :param verbose: 0 none, 1 training information
    :param seed: seed of torch/numpy (and of the subclass's mission draws)
    :param device: ``"auto"``, ``"cpu"`` or ``"cuda"``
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

    def __init__(
        self,
        policy: str | type[RouteFormerPolicy],
        env: GymEnv | str,
        learning_rate: float | Schedule,
        n_env_rows: int,
        max_grad_norm: float = 1.0,
        val_missions: list[Mission] | int | None = None,
        reference_costs: np.ndarray | None = None,
        env_kwargs: dict[str, Any] | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
    ) -> None:
        env = env_from_id(env, type(self).__name__, n_env_rows, seed, env_kwargs)
        super().__init__(
            policy,
            env,
            learning_rate=learning_rate,
            policy_kwargs=policy_kwargs,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            device=device,
            support_multi_env=True,
            monitor_wrapper=False,
            seed=seed,
            supported_action_spaces=(spaces.MultiDiscrete,),
        )
        self.max_grad_norm = max_grad_norm
        self.val_missions = val_missions
        self.reference_costs = (
            None if reference_costs is None else np.asarray(reference_costs, dtype=np.float64)
        )
        self._n_updates = 0
        self._missions_done = 0

    # ------------------------------------------------------------------ setup
    def _setup_and_warm_start(self, init_from: str | Path | None) -> None:
        """``_setup_model``, then the warm start from ``init_from`` (:func:`init_policy_from`)."""
        self._setup_model()
        if init_from is not None:
            init_policy_from(self, init_from, what="init_from")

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
    def _record_train_logs(self) -> None:
        """One update's values (``_train_logs``): ours under their names, plus SB3's
        ``train/entropy_loss`` (``-mean(entropy)``) when the entropy is among them."""
        for key, value in self._train_logs.items():
            self.logger.record_mean(key, value)
        if "train/entropy" in self._train_logs:
            self.logger.record_mean("train/entropy_loss", -self._train_logs["train/entropy"])

    def _record_episodes(self, costs: th.Tensor, n_steps: int) -> None:
        """SB3's episode statistics (``ep_info_buffer``) of played episodes, from their costs: the
        env is not stepped, so a ``Monitor``/``VecMonitor`` around it counts nothing.

        :param costs: ``(E,)`` episode costs (reward ``r`` = −cost)
        :param n_steps: decisions per episode (``l``)
        """
        if self.ep_info_buffer is None:  # None only outside ``learn``
            return
        elapsed = round((time.time_ns() - self.start_time) / 1e9, 6)
        window = self.ep_info_buffer.maxlen or len(costs)
        for cost in costs.detach()[-window:].cpu().tolist():
            self.ep_info_buffer.append({"r": -cost, "l": n_steps, "t": elapsed})

    def _record_rollout_logs(self) -> None:
        """SB3's ``rollout/ep_rew_mean`` and ``rollout/ep_len_mean`` (when episodes were recorded)."""
        if self.ep_info_buffer:
            self.logger.record("rollout/ep_rew_mean", safe_mean([ep["r"] for ep in self.ep_info_buffer]))
            self.logger.record("rollout/ep_len_mean", safe_mean([ep["l"] for ep in self.ep_info_buffer]))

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

    def _dump_logs(self, missions_start: int, t_start: float) -> None:
        """SB3's ``rollout/``, ``time/`` and ``train/n_updates`` keys with ours, then dump.

        :param missions_start: missions played when this ``learn`` call started
        :param t_start: ``time.perf_counter()`` when it started
        """
        self._record_rollout_logs()
        self._record_time_logs(self._num_timesteps_at_start, missions_start, time.perf_counter() - t_start)
        self.logger.dump(step=self.num_timesteps)

    # --------------------------------------------------------------- learning
    def _one_update(self, callback: BaseCallback) -> bool:
        """One update (play or label a batch, one gradient step, the callbacks' ``on_step``s).

        :return: ``False`` when a callback stopped training
        """
        raise NotImplementedError

    def _learn_callback(self, callback: MaybeCallback, max_minutes: float | None) -> MaybeCallback:
        """The callbacks of a ``learn`` call: ``callback`` and, with ``max_minutes``, a
        :class:`~rf_sb3.callbacks.TimeBudgetCallback` (the stop lands after the update in progress)."""
        return with_time_budget(callback, max_minutes, self.verbose)

    @contextlib.contextmanager
    def _updates_session(self) -> Iterator[None]:
        """Around the updates of one ``learn`` call (Imitation: its label workers run in it)."""
        yield

    def _out_of_time(self) -> bool:
        """Stop before the next update (a budget checked between updates)."""
        return False

    def _logs_after_update(self) -> dict[str, float]:
        """Values to record after an update (epoch ends, validation runs)."""
        return {}

    def _dump_due(self, log_interval: int, logs: dict[str, float]) -> bool:
        """Dump the logs after this update (``logs``: :meth:`_logs_after_update`'s)."""
        return bool(log_interval) and self._n_updates % log_interval == 0

    def learn(  # type: ignore[override]
        self: SelfRouteFormerAlgorithm,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 10,
        tb_log_name: str = "run",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
        max_minutes: float | None = None,
    ) -> SelfRouteFormerAlgorithm:
        """SB3's training loop in whole updates (one env step = one area decision of one mission):
        updates until ``total_timesteps`` is reached, a callback stops training or the budget is
        spent; after each, the train logs, :meth:`_logs_after_update`, a dump when
        :meth:`_dump_due`, and ``rf_sb3.callbacks.call_update_end`` (checkpoints, signals and time
        budgets land between two updates); the logs of updates not dumped yet are dumped at the end.

        :param total_timesteps: env steps to train for (stops at the first update boundary at or past it)
        :param callback: SB3 callback(s)
        :param log_interval: dump the logs every ``log_interval`` updates (0: only at the end)
        :param tb_log_name: tensorboard run name
        :param reset_num_timesteps: restart the step counter (``False`` to continue a run)
        :param progress_bar: show SB3's progress bar (tqdm + rich)
        :param max_minutes: this call's wall-clock budget (:meth:`_learn_callback`)
        """
        self._check_reference_costs()
        if log_interval < 0:
            raise ValueError(f"log_interval must be >= 0 updates, got {log_interval}")
        callback = self._learn_callback(callback, max_minutes)
        self._apply_saved_rng_state()
        total_timesteps, callback = self._setup_learn(
            total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar
        )
        callback.on_training_start(locals(), globals())
        t_start, missions_start = time.perf_counter(), self._missions_done
        dumped = True
        with self._updates_session():
            while self.num_timesteps < total_timesteps and not self._out_of_time():
                self._update_current_progress_remaining(self.num_timesteps, total_timesteps)
                if not self._one_update(callback):
                    break
                self._record_train_logs()
                dumped = False
                logs = self._logs_after_update()
                for key, value in logs.items():
                    self.logger.record(key, value)
                if self._dump_due(log_interval, logs):
                    self._dump_logs(missions_start, t_start)
                    dumped = True
                if not call_update_end(callback):
                    break
        if not dumped:
            self._dump_logs(missions_start, t_start)
        callback.on_training_end()
        return self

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
        """SB3's ``save``, plus the torch RNG states (a loaded model's own, if it has not learned
        since); the validation missions are stored as plain arrays, not pickled ``Mission`` objects
        (which also hold their cached mode geometry: a file several times larger)."""
        if self._pending_rng_state is not None:
            self._torch_rng_state, self._cuda_rng_state = self._pending_rng_state
        else:
            self._torch_rng_state = th.get_rng_state()
            self._cuda_rng_state = th.cuda.get_rng_state(self.device) if self.device.type == "cuda" else None
        val_missions = self.val_missions
        self.val_missions = arrays_for_missions(val_missions)
        try:
            super().save(path, exclude=exclude, include=include)
        finally:
            self.val_missions = val_missions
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
