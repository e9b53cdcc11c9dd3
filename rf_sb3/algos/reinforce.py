"""REINFORCE with greedy-rollout, critic, shared (POMO), exponential or no baseline, as an SB3 algorithm."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.save_util import load_from_zip_file
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule, TensorDict
from stable_baselines3.common.utils import safe_mean
from torch import nn

from envs import Mission, make_corners
from rf_sb3.algos.baselines import Baseline, make_baseline
from rf_sb3.algos.batched_env import env_from_id
from rf_sb3.algos.mission_arrays import arrays_for_missions, missions_for_arrays
from rf_sb3.algos.route_algorithm import RouteFormerAlgorithm
from rf_sb3.algos.warm_start import init_policy_from
from rf_sb3.callbacks import TimeBudgetCallback, call_update_end
from rf_sb3.policy.routeformer_policy import RouteFormerPolicy

SelfREINFORCE = TypeVar("SelfREINFORCE", bound="REINFORCE")


def _runs_of_the_same_mission(missions: list[Mission]) -> tuple[list[Mission], th.Tensor | None]:
    """The first mission of each run of consecutive rows holding the same ``Mission`` object, and
    the ``(len(missions),)`` index of each row's run (``None`` when every row is its own run)."""
    starts = [i for i in range(len(missions)) if i == 0 or missions[i] is not missions[i - 1]]
    if len(starts) == len(missions):
        return missions, None
    lengths = th.diff(th.tensor([*starts, len(missions)]))
    return [missions[i] for i in starts], th.repeat_interleave(th.arange(len(starts)), lengths)


def _check_mission_sizes(
    sizes: list[int] | None, weights: list[float] | None, baseline: Baseline
) -> tuple[list[int] | None, list[float] | None]:
    """``mission_sizes`` as ints and ``mission_size_weights`` as probabilities (lists: saved as JSON).

    :raises ValueError: naming the bad size or weight, or a baseline that cannot mix sizes
    """
    if sizes is None:
        if weights is not None:
            raise ValueError("mission_size_weights needs mission_sizes")
        return None, None
    sizes = list(sizes) if isinstance(sizes, (list, tuple)) else [sizes]
    if not sizes:
        raise ValueError("mission_sizes is empty (None: the env's n_areas)")
    for i, n in enumerate(sizes):
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 2:
            raise ValueError(f"mission_sizes[{i}] = {n!r}: every size must be an integer >= 2")
    if not baseline.mixes_sizes:
        raise ValueError(
            f"mission_sizes needs a baseline that judges each mission by its own rows (shared, "
            f"exponential, critic, none); baseline {baseline.name!r} holds missions of one size"
        )
    if min(sizes) < baseline.n_rollouts:
        raise ValueError(
            f"mission_sizes: {min(sizes)} areas are fewer than the shared baseline's "
            f"n_rollouts={baseline.n_rollouts} (its forced first areas)"
        )
    if weights is None:
        probs = np.full(len(sizes), 1.0 / len(sizes))
    else:
        weights = list(weights) if isinstance(weights, (list, tuple)) else [weights]
        if len(weights) != len(sizes):
            raise ValueError(
                f"mission_size_weights has {len(weights)} entries for {len(sizes)} mission_sizes"
            )
        for i, w in enumerate(weights):
            if isinstance(w, bool) or not isinstance(w, (int, float, np.number)) or not w >= 0:
                raise ValueError(f"mission_size_weights[{i}] = {w!r}: weights must be numbers >= 0")
        total = float(sum(weights))
        if not total > 0 or not np.isfinite(total):
            raise ValueError(f"mission_size_weights sum to {total}: at least one must be > 0 (and finite)")
        probs = np.asarray(weights, dtype=np.float64) / total
    return [int(n) for n in sizes], [float(p) for p in probs]


class REINFORCE(RouteFormerAlgorithm):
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
        ones; the baseline is built around them (the rollout baseline's frozen copy included)
    :param env_kwargs: keyword arguments of the batched env when ``env`` is the gym id
    :param stats_window_size: window of the episode statistics
    :param tensorboard_log: tensorboard log directory
    :param policy_kwargs: policy keyword arguments
    :param verbose: 0 none, 1 training information
    :param seed: seed of the mission draws and of torch/numpy
    :param device: ``"auto"``, ``"cpu"`` or ``"cuda"``
    :param _init_setup_model: build the network at creation
    """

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
        self.baseline: Baseline = make_baseline(baseline, **self.baseline_kwargs)
        self.mission_sizes, self.mission_size_weights = _check_mission_sizes(
            mission_sizes, mission_size_weights, self.baseline
        )
        per_mission = self.baseline.rows_per_mission
        env = env_from_id(env, "REINFORCE", (batch_size or 128) * per_mission, seed, env_kwargs)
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
        if self.env is not None:
            rows = self.missions_per_update(self.env.num_envs, self.baseline)
            if batch_size is not None and batch_size != rows:
                raise ValueError(
                    f"batch_size={batch_size} conflicts with the env: {self.env.num_envs} env rows / "
                    f"{self._rows_text(self.baseline)} give {rows} missions per update (leave "
                    f"batch_size unset, or give an env of batch_size * {per_mission} rows)"
                )
            batch_size = rows
        elif batch_size is None:
            batch_size = 128
        if self.env is not None and self.mission_sizes is not None:
            largest = int(self.observation_space["area_mask"].shape[0])
            if max(self.mission_sizes) > largest:
                raise ValueError(
                    f"mission_sizes: {max(self.mission_sizes)} areas exceed the env's max_areas={largest} "
                    f"(give env_kwargs max_areas >= {max(self.mission_sizes)})"
                )
        if eval_freq is not None and eval_freq < 1:
            raise ValueError(f"eval_freq must be >= 1 update (or None: every epoch end), got {eval_freq}")
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        if epoch_size < batch_size:
            raise ValueError(f"epoch_size ({epoch_size}) must be at least batch_size ({batch_size})")
        self.batch_size = batch_size
        self.epoch_size = epoch_size
        self.max_grad_norm = max_grad_norm
        self.ent_coef = ent_coef
        self.eval_freq = eval_freq
        self.val_missions = val_missions
        self.reference_costs = (
            None if reference_costs is None else np.asarray(reference_costs, dtype=np.float64)
        )
        self._n_updates = 0
        self._epoch = 0
        self._missions_done = 0
        self._mission_rng = np.random.default_rng(seed)
        self._size_views: dict[int, RouteFormerPolicy] = {}
        if _init_setup_model:
            self._setup_model()
            if init_from is not None:
                init_policy_from(self, init_from, what="init_from")

    # ------------------------------------------------------------------ setup
    def _setup_model(self) -> None:
        self._build_policy()
        self._size_views = {}  # views of the (new) policy for smaller mission sizes
        # The baseline is built once, in __init__; a load replaces the pickled attributes
        # (baseline_name, baseline_kwargs) after __init__ ran with the defaults, so it is rebuilt
        # only when those differ from what it was built from.
        built = getattr(self, "baseline", None)
        if (
            built is None
            or built.name != self.baseline_name
            or getattr(built, "kwargs", None) != self.baseline_kwargs
        ):
            self.baseline = make_baseline(self.baseline_name, **self.baseline_kwargs)
        saved = self.__dict__.pop("_baseline_state", None)
        if saved is not None:
            # Saved models hold missions as arrays; rebuild them.
            self.baseline.set_state(missions_for_arrays(saved))
        self.val_missions = missions_for_arrays(self.val_missions)
        self._take_saved_rng_state()  # applied when it learns: ``load`` leaves the global RNG alone
        if isinstance(self.val_missions, int) and self.env is not None:
            self.val_missions = self.draw_validation_missions(self.val_missions)
        if self.env is not None:
            self._set_episode_kwargs()
        self.baseline.setup(self)  # REINFORCE is the baseline's context (policy, player, draw_missions)

    @staticmethod
    def _rows_text(baseline: Baseline) -> str:
        if baseline.augment > 1:
            return (
                f"(n_rollouts={baseline.n_rollouts} starts x augment={baseline.augment} symmetries "
                f"= {baseline.rows_per_mission} rows per mission)"
            )
        return f"n_rollouts={baseline.n_rollouts}"

    @classmethod
    def missions_per_update(cls, num_envs: int, baseline: Baseline) -> int:
        """Distinct missions per update of an env of ``num_envs`` rows: ``num_envs`` is
        missions × starts × symmetries (``baseline.rows_per_mission``).

        :raises ValueError: ``num_envs`` is not a multiple of ``baseline.rows_per_mission``
        """
        if num_envs % baseline.rows_per_mission:
            raise ValueError(
                f"env.num_envs={num_envs} is not a multiple of {cls._rows_text(baseline)}: "
                f"n_envs counts rows, missions x starts x symmetries"
            )
        return num_envs // baseline.rows_per_mission

    def draw_missions(self, count: int, n_areas: int | None = None) -> list[Mission]:
        """Draw ``count`` missions of the env's regime (seeded by the algorithm's seed).

        :param count: number of missions
        :param n_areas: their areas (default: the env's ``n_areas``)
        """
        cfg = self._env_config()
        n = cfg.n_areas if n_areas is None else int(n_areas)
        corners = make_corners(cfg.regime, n, count, self._mission_rng)
        return [Mission(c, sweep_width=cfg.sweep_width, validate=False) for c in corners]

    def draw_size(self) -> int:
        """The areas per mission of the next update: the env's ``n_areas``, or with
        ``mission_sizes`` one of them drawn with ``mission_size_weights`` (the mission RNG)."""
        if self.mission_sizes is None:
            return int(self._env_config().n_areas)
        if len(self.mission_sizes) == 1:  # no draw: the same missions as without mission_sizes
            return int(self.mission_sizes[0])
        index = self._mission_rng.choice(len(self.mission_sizes), p=self.mission_size_weights)
        return int(self.mission_sizes[index])

    def policy_for_size(self, n_areas: int) -> RouteFormerPolicy:
        """The trained policy, or for a smaller ``n_areas`` a view of it for that size sharing its
        parameters (cached), in the same training mode: batches of small missions are padded to
        their own size, and gradients land on the trained policy's tensors.

        :param n_areas: the areas of every mission of the batch
        """
        if n_areas >= int(self.policy.observation_space["area_mask"].shape[0]):
            return self.policy
        view = self._size_views.get(n_areas)
        if view is None:
            view = self._size_views[n_areas] = self.policy.with_max_areas(n_areas, share_parameters=True)
        if view.training != self.policy.training:
            view.set_training_mode(self.policy.training)
        return view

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
        decode in torch; the env is not stepped). Missions may have different sizes.

        Gradients flow when called with grad enabled. For a training episode (``callback``
        given) the time-step counter advances by one per decision of each mission and
        ``callback.on_step`` is called once per decoder step after the episode, the last call
        with ``infos`` holding each mission's ``"episode"`` record (``r`` = −cost, ``l`` = areas).

        Consecutive rows holding the same ``Mission`` object (a mission's starts, as
        :meth:`Baseline.expand` gives them) share one encoder pass: the policy encodes each run
        once and the rows reuse its encoding (as POMO's reference code does), which plays the
        same episodes as encoding every row.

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
        player = self.player_for(policy)
        distinct, repeat = _runs_of_the_same_mission(missions)
        obs = player.observe(distinct)
        encoding = None
        if repeat is not None:  # one encoding per run of rows of the same mission
            repeat = repeat.to(self.device)
            encoding = policy.encode(obs).index(repeat)
            obs = {key: value[repeat] for key, value in obs.items()}
        exact_entropy = callback is not None and self.ent_coef != 0 and th.is_grad_enabled()
        ep = player.play(
            obs,
            deterministic=deterministic,
            first_areas=first_areas,
            with_entropy=exact_entropy,
            encoding=encoding,
        )
        entropy = ep.entropy.sum(dim=1) if ep.entropy is not None else -ep.log_prob.detach()
        if callback is not None:
            n_steps = ep.n_steps.cpu().numpy()
            t_total = ep.live.shape[1]
            for t in range(t_total):
                alive = n_steps > t
                self.num_timesteps += int(alive.sum())
                dones = n_steps == t + 1
                infos: list[dict[str, Any]] = [{} for _ in missions]
                if t == t_total - 1:
                    cost = ep.costs.detach().cpu().numpy()
                    for row in range(len(missions)):
                        infos[row]["episode"] = {"r": -float(cost[row]), "l": int(n_steps[row])}
                    self._update_info_buffer(infos, dones)
                callback.update_locals(locals())
                if not callback.on_step():
                    return None
        return ep.costs, ep.log_prob, entropy, obs

    def greedy_costs(self, policy: RouteFormerPolicy, missions: list[Mission]) -> np.ndarray:
        """Greedy costs of ``policy`` on any number of missions of any sizes (eval mode, no autograd).

        For the trained policy, the missions of each size are played together by its view for
        that size (:meth:`policy_for_size`), so small missions are not padded to the largest.

        :return: ``(len(missions),)``
        """
        if policy is not self.policy:
            return self.player_for(policy).greedy_costs(missions)
        sizes = np.array([m.n_areas for m in missions])
        costs = np.empty(len(missions), dtype=np.float64)
        for n in np.unique(sizes):
            rows = np.flatnonzero(sizes == n)
            player = self.player_for(self.policy_for_size(int(n)))
            costs[rows] = player.greedy_costs([missions[i] for i in rows])
        return costs

    def draw_validation_missions(self, count: int) -> list[Mission]:
        """``count`` validation missions: of the env's size, or spread evenly over
        ``mission_sizes`` (the first ``count mod len(mission_sizes)`` sizes get one more).

        :param count: number of missions
        """
        if self.mission_sizes is None:
            return self.draw_missions(count)
        k = len(self.mission_sizes)
        return [
            m
            for i, n in enumerate(self.mission_sizes)
            for m in self.draw_missions(count // k + (i < count % k), n)
        ]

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
        if self.ep_info_buffer is not None:  # None only outside ``learn``
            elapsed = round((time.time_ns() - self.start_time) / 1e9, 6)
            window = self.ep_info_buffer.maxlen or len(costs)
            for cost in costs.detach()[-window:].cpu().tolist():
                self.ep_info_buffer.append({"r": -cost, "l": n_steps, "t": elapsed})
        self._train_logs["train/value_loss"] = float(((costs.detach() - values.detach()) ** 2).mean().item())

    def _update_info_buffer(self, infos: list[dict[str, Any]], dones: np.ndarray | None = None) -> None:
        """Unused: episode statistics come from the played costs (:meth:`_record_batch`), so a
        ``Monitor``/``VecMonitor`` around the env does not count episodes twice."""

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

    def _record_train_logs(self) -> None:
        """One update's values: ours under their names, plus SB3's standard names."""
        for key, value in self._train_logs.items():
            self.logger.record_mean(key, value)
        if "train/entropy" in self._train_logs:  # SB3: entropy_loss = -mean(entropy)
            self.logger.record_mean("train/entropy_loss", -self._train_logs["train/entropy"])

    def _dump_logs(self, m_start: int, t_start: float) -> None:
        """SB3's standard keys (``rollout/``, ``time/``, ``train/n_updates``) and ours, then dump."""
        if self.ep_info_buffer:
            self.logger.record("rollout/ep_rew_mean", safe_mean([ep["r"] for ep in self.ep_info_buffer]))
            self.logger.record("rollout/ep_len_mean", safe_mean([ep["l"] for ep in self.ep_info_buffer]))
        self._record_time_logs(self._num_timesteps_at_start, m_start, time.perf_counter() - t_start)
        self.logger.record("time/epoch", self._epoch)
        self.logger.dump(step=self.num_timesteps)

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
        """Train for ``total_timesteps`` env steps (one step = one area decision of one mission).

        Training runs in whole updates of ``batch_size`` missions, so it stops at the first update
        boundary at or past ``total_timesteps``.

        :param callback: SB3 callback(s); ``rf_sb3.callbacks.UpdateEndCallback`` ones also get
            ``on_update_end`` after every update (a ``False`` stops training there)
        :param log_interval: dump the logs every ``log_interval`` updates (0: only at the end)
        :param tb_log_name: tensorboard run name
        :param reset_num_timesteps: restart the step counter (``False`` to continue a run)
        :param progress_bar: show SB3's progress bar (tqdm + rich)
        :param max_minutes: wall-clock budget; training stops after the update in progress
            when it is spent (``rf_sb3.callbacks.TimeBudgetCallback``)
        """
        self._check_reference_costs()
        if log_interval < 0:
            raise ValueError(f"log_interval must be >= 0 updates, got {log_interval}")
        if max_minutes is not None:
            budget = TimeBudgetCallback(max_minutes, verbose=self.verbose)
            if callback is None:
                callback = [budget]
            elif isinstance(callback, list):
                callback = [*callback, budget]
            else:
                callback = [callback, budget]
        self._apply_saved_rng_state()
        total_timesteps, callback = self._setup_learn(
            total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar
        )
        callback.on_training_start(locals(), globals())
        updates_per_epoch = max(1, self.epoch_size // self.batch_size)
        t_start, m_start = time.perf_counter(), self._missions_done
        dumped = True
        while self.num_timesteps < total_timesteps:
            self._update_current_progress_remaining(self.num_timesteps, total_timesteps)
            if not self._one_update(callback):
                break
            self._record_train_logs()
            dumped = False
            if self._n_updates % updates_per_epoch == 0:
                for key, value in self._epoch_end().items():
                    self.logger.record(key, value)
            if self.eval_freq is not None and self._n_updates % self.eval_freq == 0:
                for key, value in self._validate().items():
                    self.logger.record(key, value)
            if log_interval and self._n_updates % log_interval == 0:
                self._dump_logs(m_start, t_start)
                dumped = True
            if not call_update_end(callback):
                break
        if not dumped:
            self._dump_logs(m_start, t_start)
        callback.on_training_end()
        return self

    # ------------------------------------------------------------ save/load
    def save(self, path: Any, exclude: Any = None, include: Any = None) -> None:
        """Save policy, optimizer, baseline state (frozen policy / critic), mission RNG and torch RNG.

        Missions (the validation set, the rollout baseline's evaluation set) are stored as plain
        arrays, not pickled ``Mission`` objects.
        """
        self._baseline_state = arrays_for_missions(self.baseline.get_state())
        val_missions = self.val_missions
        self.val_missions = arrays_for_missions(val_missions)
        try:
            super().save(path, exclude=exclude, include=include)
        finally:
            self.val_missions = val_missions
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
            model.batch_size = model.missions_per_update(model.env.num_envs, model.baseline)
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
        REINFORCE zip of another baseline), the baseline is rebuilt around the new policy, so
        the rollout baseline's frozen copy is the loaded policy, not the initial one.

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
            self.baseline = make_baseline(self.baseline_name, **self.baseline_kwargs)
            self.baseline.setup(self)

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "baseline", "_size_views"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        names = ["policy", "policy.optimizer"]
        names += [f"baseline.{attr}" for attr in self.baseline.torch_modules()]
        return names, []
