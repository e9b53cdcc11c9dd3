"""REINFORCE with greedy-rollout, critic, shared (POMO), exponential or no baseline, as an SB3 algorithm."""

from __future__ import annotations

from pathlib import Path
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.save_util import load_from_zip_file
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule, TensorDict
from torch import nn

from envs import Mission
from rf_sb3.algos.baselines import Baseline, make_baseline
from rf_sb3.algos.episodes import play_rows
from rf_sb3.algos.mission_arrays import arrays_for_missions, missions_for_arrays
from rf_sb3.algos.mission_sizes import MixedSizeMissions, SizeViews, check_mission_sizes, check_sizes_fit
from rf_sb3.algos.route_algorithm import RouteFormerAlgorithm
from rf_sb3.algos.step_callbacks import emulate_env_steps
from rf_sb3.policy.routeformer_policy import RouteFormerPolicy

SelfREINFORCE = TypeVar("SelfREINFORCE", bound="REINFORCE")


class REINFORCE(MixedSizeMissions, RouteFormerAlgorithm):
    """
    REINFORCE (Williams, 1992) for coverage routing, with the baselines of the RouteFormer paper.

    Every update plays ``batch_size`` missions to the end with the
    :class:`~rf_sb3.policy.player.EpisodePlayer`: the policy encodes each mission **once per
    episode** and every decoder step reuses that encoding, with the env's dynamics and cost
    computed in torch (the VecEnv gives the spaces, the regime and the cost model; it is not
    stepped). The loss is ``mean((cost − b(s)) · log p(plan)) − ent_coef · mean(entropy)``. The
    missions of each update are drawn by the algorithm (from the env's regime and size) so that
    the rollout baseline and the shared baseline can replay them.

    Papers: Kool et al., "Attention, learn to solve routing problems!" (rollout baseline);
    Kwon et al., "POMO" (shared baseline).

    :param policy: the policy model (``"RouteFormerPolicy"`` or a subclass)
    :param env: the VecEnv (``CoverageRoutingVecEnv``, or any VecEnv of ``CoverageRoutingEnv``
        in joint mode), or the gym id ``"RouteFormer/CoverageRouting-v0"`` to build a batched
        VecEnv of ``batch_size * rows_per_mission`` rows with ``env_kwargs``
    :param learning_rate: Adam learning rate (constant or schedule)
    :param batch_size: distinct missions drawn per update. Each is played as the baseline's
        ``rows_per_mission`` rows (1; the shared baseline: ``n_rollouts`` starts × ``augment``
        symmetries), so with an env given it is ``env.num_envs // rows_per_mission`` and may be
        left ``None``; a different value raises ``ValueError``. With the gym id form of ``env``
        it sizes the env (default 128)
    :param epoch_size: missions per epoch (the baseline's test at each epoch end)
    :param baseline: ``"rollout"``, ``"critic"``, ``"shared"``, ``"exponential"`` or ``"none"``
    :param baseline_kwargs: the baseline's options (``n_eval``, ``alpha``, ``warmup_epochs``,
        ``warmup_beta`` for rollout; ``learning_rate`` for critic; ``n_rollouts`` and ``augment`` for shared;
        ``beta`` for exponential)
    :param max_grad_norm: gradient-norm clipping
    :param ent_coef: entropy bonus coefficient
    :param val_missions: missions (or a count, drawn once from the env's regime) decoded greedily
        at each epoch end to log the validation cost
    :param reference_costs: ``(len(val_missions),)`` costs of a reference solver on them, to log
        the validation gap ``cost / reference − 1``
    :param eval_freq: updates between two validation decodes of ``val_missions``; ``None``: at
        every epoch end
    :param mission_sizes: mixed-size training: the areas per mission are drawn anew for every
        update from these sizes (all missions of one update share a size), e.g.
        ``[20, 30, 50, 75, 100]``; each size is played by a view of the policy for that size
        (:meth:`RouteFormerPolicy.with_max_areas` with shared parameters), so a batch is padded to
        its own size, not to the largest. Every size must be at least 2 and at most the env's
        ``max_areas``. ``None``: the env's ``n_areas`` for every update. Needs a baseline that
        works at any size (all but ``"rollout"``, whose frozen policy and held
        evaluation set are of one size)
    :param mission_size_weights: relative probabilities of ``mission_sizes`` (default: equal);
        e.g. ``1 / n`` spends about the same time on each size
    :param init_from: warm start: a saved model zip (REINFORCE or MaskablePPO with a
        RouteFormerPolicy of the same architecture) whose policy weights replace the initial
        ones; the baseline is set up around them (the rollout baseline's frozen copy included)
    :param env_kwargs: keyword arguments of the batched env when ``env`` is the gym id
    :param stats_window_size: window of the episode statistics
    :param tensorboard_log: tensorboard log directory
    :param policy_kwargs: policy keyword arguments
    :param verbose: 0 none, 1 training information
    :param seed: seed of the mission draws and of torch/numpy
    :param device: ``"auto"``, ``"cpu"`` or ``"cuda"``
    :param _init_setup_model: build the network at creation
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"RouteFormerPolicy": RouteFormerPolicy}
    #: ``None`` only between SB3's ``load`` constructing the model and ``_setup_model``
    baseline: Baseline

    def __init__(
        self,
        policy: str | type[RouteFormerPolicy],
        env: GymEnv | str,
        learning_rate: float | Schedule = 1e-4,
        batch_size: int | None = None,
        epoch_size: int = 128_000,
        baseline: str = "rollout",
        baseline_kwargs: dict[str, Any] | None = None,
        max_grad_norm: float = 1.0,
        ent_coef: float = 0.0,
        val_missions: list[Mission] | int | None = None,
        reference_costs: np.ndarray | None = None,
        eval_freq: int | None = None,
        mission_sizes: list[int] | None = None,
        mission_size_weights: list[float] | None = None,
        init_from: str | Path | None = None,
        env_kwargs: dict[str, Any] | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ):
        self.baseline_name = baseline
        self.baseline_kwargs = dict(baseline_kwargs or {})
        self.mission_sizes, self.mission_size_weights = mission_sizes, mission_size_weights
        # The baseline is built once. SB3's ``load`` constructs the model with the default
        # arguments and ``_init_setup_model=False``, then sets the saved attributes: a loaded
        # model's baseline is built by ``_setup_model`` from the saved name and options.
        self.baseline = None  # type: ignore[assignment]
        if _init_setup_model:
            self.baseline = make_baseline(baseline, **self.baseline_kwargs)
            self.mission_sizes, self.mission_size_weights = check_mission_sizes(
                mission_sizes, mission_size_weights, self.baseline
            )
        per_mission = 1 if self.baseline is None else self.baseline.rows_per_mission
        super().__init__(
            policy,
            env,
            learning_rate,
            n_env_rows=(batch_size or 128) * per_mission,
            max_grad_norm=max_grad_norm,
            val_missions=val_missions,
            reference_costs=reference_costs,
            env_kwargs=env_kwargs,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
        )
        if self.env is not None and self.baseline is not None:
            batch_size = self.baseline.missions_per_update(self.env.num_envs, batch_size)
            check_sizes_fit(self.mission_sizes, int(self.observation_space["area_mask"].shape[0]))
        elif batch_size is None:
            batch_size = 128 if self.env is None else self.env.num_envs  # load: REINFORCE.load sets it
        if eval_freq is not None and eval_freq < 1:
            raise ValueError(f"eval_freq must be >= 1 update (or None: every epoch end), got {eval_freq}")
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        if epoch_size < batch_size:
            raise ValueError(f"epoch_size ({epoch_size}) must be at least batch_size ({batch_size})")
        self.batch_size = batch_size
        self.epoch_size = epoch_size
        self.ent_coef = ent_coef
        self.eval_freq = eval_freq
        self._epoch = 0
        self._mission_rng = np.random.default_rng(seed)
        if _init_setup_model:
            self._setup_and_warm_start(init_from)

    def _setup_model(self) -> None:
        self._build_policy()
        self._size_views = SizeViews(self.policy)  # views of the (new) policy for smaller sizes
        if self.baseline is None:  # a loaded model (see __init__)
            self.baseline = make_baseline(self.baseline_name, **self.baseline_kwargs)
        saved = self.__dict__.pop("_baseline_state", None)
        if saved is not None:  # saved models hold missions as arrays; rebuild them
            self.baseline.set_state(missions_for_arrays(saved))
        self.val_missions = missions_for_arrays(self.val_missions)
        self._take_saved_rng_state()  # applied when it learns: ``load`` leaves the global RNG alone
        if isinstance(self.val_missions, int) and self.env is not None:
            self.val_missions = self.draw_validation_missions(self.val_missions)
        if self.env is not None:
            self._set_episode_kwargs()
        self.baseline.setup(self)  # REINFORCE is the baseline's context (policy, player, draw_missions)

    # ------------------------------------------------------------- episodes
    def play(
        self,
        policy: RouteFormerPolicy,
        missions: list[Mission],
        deterministic: bool,
        first_areas: np.ndarray | None = None,
        callback: BaseCallback | None = None,
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor, dict[str, th.Tensor]] | None:
        """Play one episode per mission to the end with the :class:`EpisodePlayer` (encode once,
        decode in torch; the env is not stepped; rows of the same mission share one encoding:
        :func:`~rf_sb3.algos.episodes.play_rows`). Missions may have different sizes.

        Gradients flow when called with grad enabled. For a training episode (``callback``
        given) ``callback.on_step`` is called once per decoder step after the episode, the time-step
        counter advancing first by one per mission still deciding
        (:func:`~rf_sb3.algos.step_callbacks.emulate_env_steps`: its locals), the last call with
        ``infos`` holding each mission's ``"episode"`` record (``r`` = −cost, ``l`` = areas).

        Entropy: with ``ent_coef != 0`` the exact per-step joint entropies are summed (with
        gradients); otherwise the plan's ``−log p`` is returned, an unbiased estimate of the
        same quantity (the expected sum of per-step entropies is the plan distribution's
        entropy, by the chain rule), so logging it costs nothing.

        :param policy: the policy that decides
        :param missions: the missions, one row each
        :param deterministic: greedy decoding
        :param first_areas: ``(E,)`` forced first area of each row, or ``None``
        :param callback: SB3 callback of a training episode
        :return: costs ``(E,)``, log-probabilities ``(E,)``, entropies ``(E,)``, reset
            observation tensors; ``None`` when the callback stopped training
        """
        exact_entropy = callback is not None and self.ent_coef != 0 and th.is_grad_enabled()
        ep, obs = play_rows(self.player_for(policy), missions, deterministic, first_areas, exact_entropy)
        entropy = ep.entropy.sum(dim=1) if ep.entropy is not None else -ep.log_prob.detach()
        if callback is not None:
            n_steps = ep.n_steps.cpu().numpy()
            cost = ep.costs.detach().cpu().numpy()
            records = [{"episode": {"r": -float(c), "l": int(n)}} for c, n in zip(cost, n_steps)]
            if not emulate_env_steps(self, callback, n_steps, ep.live.shape[1], records):
                return None
        return ep.costs, ep.log_prob, entropy, obs

    # --------------------------------------------------------------- update
    def train(self, costs: th.Tensor, log_prob: th.Tensor, entropy: th.Tensor, values: th.Tensor) -> None:
        """One gradient step on a played batch.

        :param costs: ``(E,)`` sampled episode costs
        :param log_prob: ``(E,)`` log-probabilities of the sampled plans (with grad)
        :param entropy: ``(E,)`` summed per-step entropies (with grad; zeros without entropy bonus)
        :param values: ``(E,)`` baseline costs
        """
        self._update_learning_rate(self.policy.optimizer)
        advantage = (costs - values).detach()
        pg_loss = (advantage * log_prob).mean()
        loss = pg_loss - self.ent_coef * entropy.mean()
        self.policy.optimizer.zero_grad()
        loss.backward()
        grad_norm = nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
        self.policy.optimizer.step()
        self._n_updates += 1
        self._train_logs = {
            "train/loss": float(loss.item()),
            "train/mean_cost": float(costs.mean().item()),
            "train/baseline_cost": float(values.mean().item()),
            "train/grad_norm": float(grad_norm.item()),
            "train/log_prob": float(log_prob.mean().item()),
        }

    def _one_update(self, callback: BaseCallback) -> bool:
        n_areas = self.draw_size()
        missions = self.draw_missions(self.batch_size, n_areas)
        rows = self.baseline.expand(missions)  # the shared baseline: starts x symmetries per mission
        first = self.baseline.first_areas(len(missions), n_areas)
        self.policy.set_training_mode(True)
        policy = self.policy_for_size(n_areas)
        callback.on_rollout_start()
        played = self.play(policy, rows, deterministic=False, first_areas=first, callback=callback)
        if played is None:
            return False
        costs, log_prob, entropy, obs0 = played
        callback.on_rollout_end()
        values = self.baseline.values(rows, obs0, costs)
        self.train(costs, log_prob, entropy, values)
        self._train_logs.update(self.baseline.update(costs))
        self._train_logs["train/entropy"] = float(entropy.mean().item())
        self._train_logs["train/n_areas"] = float(n_areas)
        self._missions_done += len(missions)
        self._record_batch(costs, values, missions[0].n_areas)
        return True

    def _record_batch(self, costs: th.Tensor, values: th.Tensor, n_steps: int) -> None:
        """Episode statistics and the baseline's error of one played batch (for the logger).

        :param costs: ``(E,)`` sampled episode costs
        :param values: ``(E,)`` baseline costs
        :param n_steps: decisions per episode
        """
        self._record_episodes(costs, n_steps)
        self._train_logs["train/value_loss"] = float(((costs.detach() - values.detach()) ** 2).mean().item())

    def _epoch_end(self) -> dict[str, float]:
        self._epoch += 1
        logs = dict(self.baseline.epoch_end())
        if self.eval_freq is None:
            logs.update(self._validate())
        return logs

    def _validate(self) -> dict[str, float]:
        """Greedy decode of ``val_missions``: ``eval/val_cost`` (and ``eval/val_gap``)."""
        if not self.val_missions:
            return {}
        return self._greedy_gap_logs(self.greedy_costs(self.policy, self.val_missions))

    def _logs_after_update(self) -> dict[str, float]:
        """The epoch end's (the baseline's test; validation without ``eval_freq``) and every
        ``eval_freq`` updates the validation's."""
        logs: dict[str, float] = {}
        if self._n_updates % max(1, self.epoch_size // self.batch_size) == 0:
            logs.update(self._epoch_end())
        if self.eval_freq is not None and self._n_updates % self.eval_freq == 0:
            logs.update(self._validate())
        return logs

    def _dump_logs(self, missions_start: int, t_start: float) -> None:
        self.logger.record("time/epoch", self._epoch)
        super()._dump_logs(missions_start, t_start)

    def learn(
        self: SelfREINFORCE,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 10,
        tb_log_name: str = "REINFORCE",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
        max_minutes: float | None = None,
    ) -> SelfREINFORCE:
        """Train for ``total_timesteps`` env steps (one step = one area decision of one mission),
        in whole updates of ``batch_size`` missions (:meth:`RouteFormerAlgorithm.learn`).

        :param total_timesteps: env steps to train for (stops at the first update boundary at or past it)
        :param callback: SB3 callback(s); ``rf_sb3.callbacks.UpdateEndCallback`` ones also get
            ``on_update_end`` after every update (a ``False`` stops training there)
        :param log_interval: dump the logs every ``log_interval`` updates (0: only at the end)
        :param tb_log_name: tensorboard run name
        :param reset_num_timesteps: restart the step counter (``False`` to continue a run)
        :param progress_bar: show SB3's progress bar (tqdm + rich)
        :param max_minutes: wall-clock budget; training stops after the update in progress
            when it is spent (``rf_sb3.callbacks.TimeBudgetCallback``)
        """
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
            max_minutes=max_minutes,
        )

    # ------------------------------------------------------------ save/load
    def save(self, path: Any, exclude: Any = None, include: Any = None) -> None:
        """Save policy, optimizer, baseline state (frozen policy / critic), mission RNG and torch RNG.

        Missions (the validation set, the rollout baseline's evaluation set) are stored as plain
        arrays, not pickled ``Mission`` objects.
        """
        self._baseline_state = arrays_for_missions(self.baseline.get_state())
        try:
            super().save(path, exclude=exclude, include=include)
        finally:
            del self._baseline_state

    @classmethod
    def load(  # type: ignore[override]
        cls: type[SelfREINFORCE], path: Any, env: GymEnv | None = None, **kwargs: Any
    ) -> SelfREINFORCE:
        """:meth:`RouteFormerAlgorithm.load` (SB3's keywords; the caller's global RNG states are left
        alone; a resumed run continues with the identical next update); with ``env`` given,
        ``batch_size`` follows its number of rows.
        """
        model = super().load(path, env=env, **kwargs)
        if model.env is not None:
            model.batch_size = model.baseline.missions_per_update(model.env.num_envs)
        return model

    def set_parameters(
        self,
        load_path_or_dict: str | TensorDict | Any,
        exact_match: bool = True,
        device: th.device | str = "auto",
    ) -> None:
        """SB3's ``set_parameters``. When the baseline has modules (rollout: the frozen policy;
        critic: its network) and the parameters include none of them
        (a warm start from policy weights: ``{"policy": state_dict}``, a MaskablePPO zip, or a
        REINFORCE zip of another baseline), the baseline is set up again around the new policy
        (as :func:`init_policy_from` does) and told so (:meth:`Baseline.reset_to_policy`), so the
        rollout baseline's frozen copy is the loaded policy, not the initial one.

        :param load_path_or_dict: a saved zip, or a dict of ``state_dict``s by attribute name
        :param exact_match: every module of the model must be given
        :param device: where to load them
        """
        if isinstance(load_path_or_dict, dict):
            params = load_path_or_dict
        else:
            _, params, _ = load_from_zip_file(load_path_or_dict, device=device, load_data=False)
        super().set_parameters(params, exact_match=exact_match, device=device)
        wanted = {f"baseline.{name}" for name in self.baseline.torch_modules()}
        if wanted and not wanted & set(params):
            self.baseline.setup(self)
            self.baseline.reset_to_policy()

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "baseline", "_size_views"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        names = ["policy", "policy.optimizer"]
        names += [f"baseline.{attr}" for attr in self.baseline.torch_modules()]
        return names, []
