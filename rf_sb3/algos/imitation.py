"""Imitation learning (behaviour cloning by teacher forcing on solver plans), as an SB3 algorithm."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from torch import nn

from envs import Mission, make_corners
from envs.heads import DEFAULT_CYCLE
from rf_sb3.algos.labels import FileLabels, LabelBatch, LabelSource, SolverLabels, check_solver
from rf_sb3.algos.local_view_labels import ViewSamples, view_samples
from rf_sb3.algos.mission_arrays import missions_for_arrays
from rf_sb3.algos.mission_sizes import (
    SizeViews,
    check_mission_sizes,
    check_sizes_fit,
    greedy_costs_by_size,
    spread_over_sizes,
)
from rf_sb3.algos.route_algorithm import RouteFormerAlgorithm
from rf_sb3.algos.step_callbacks import emulate_env_steps
from rf_sb3.policy.routeformer_policy import RouteFormerPolicy
from rf_sb3.policy.state import DecodeState
from rf_sb3.policy.teacher import batched_log_probs_apply, episode_log_probs

SelfImitation = TypeVar("SelfImitation", bound="Imitation")

#: the wall clock of ``max_minutes``
_clock = time.perf_counter
#: entropy-tuple tag of the validation draws (never one of the training batches' ``[seed, i]``)
_VAL_STREAM = (2**32 - 1, 7)


class Imitation(RouteFormerAlgorithm):
    """
    Imitation learning for coverage routing: behaviour cloning of a learning-free solver.

    Every update takes ``batch_size`` missions with an expert plan each from a label source and
    minimises the cross-entropy of the expert's decisions, ``−mean(log p(expert plan))``, with the
    joint log-probability of all its (area, corner, pattern) decisions computed by teacher
    forcing through the :class:`~rf_sb3.policy.player.EpisodePlayer` (one encoding per mission).
    A closed tour has ``n`` equivalent starting areas, so with ``rotate`` each expert plan is
    started at a random one of its areas per sample; with ``augment`` each labelled mission is
    also seen through a random one of the 8 symmetries of the unit square per sample
    (:meth:`~rf_sb3.algos.label_file.LabelBatch.transformed`: the mirrored plan of the mirrored
    mission; POMO's instance augmentation, used here for the labels).

    Labels come from ``solver`` (``"two_stage"`` by default, or ``"local_search"``; any name of
    ``rf_sb3.solvers.SOLVERS``) on fresh missions of the env's regime and size, solved inline
    (``n_workers=0``) or ahead in ``n_workers`` background processes, or from a ``label_file``
    (:func:`~rf_sb3.algos.labels.save_labels`). Batch ``i`` is a pure function of the seed and
    ``i``, and ``save`` stores the position, so a loaded model resumes the same label sequence.

    Warm start: :func:`init_policy_from` copies an imitation model's policy weights into another
    model (e.g. a :class:`~rf_sb3.algos.reinforce.REINFORCE` model) before it learns.

    :param policy: the policy model (``"RouteFormerPolicy"`` or a subclass)
    :param env: the VecEnv (``CoverageRoutingVecEnv``; it gives the spaces, the regime, the size
        and the cost model; it is not stepped), or the gym id ``"RouteFormer/CoverageRouting-v0"``
        to build a batched VecEnv of ``batch_size`` missions with ``env_kwargs``
    :param learning_rate: Adam learning rate (constant or schedule)
    :param batch_size: missions per update; with an env given, ``env.num_envs``
    :param solver: the expert solver (ignored with ``label_file``)
    :param solver_kwargs: the solver's options
    :param label_file: an ``.npz`` label file to learn from instead of solving
    :param mission_sizes: mixed-size imitation: the areas per mission of each solver label batch
        are drawn from these (a pure function of the seed and the batch's position), and the
        batch is teacher-forced by the policy's view for its size (padded to its own size; the
        gradients land on the trained policy); validation missions are spread evenly over
        them. ``None``: the env's ``n_areas``. The env's ``max_areas`` must hold the largest.
        Not with ``label_file``
    :param mission_size_weights: relative probabilities of ``mission_sizes`` (default: equal)
    :param local_view: learn the step decisions of local-view decoding
        (:class:`~rf_sb3.local_view.LocalViewDecoder`, ``Planner.plan(decode="local_view")``)
        instead of whole plans: each expert tour is cut into ``views_per_mission`` views of
        ``N - 2`` unvisited areas (``N`` the policy's ``max_areas``), each teacher-forced on up to
        ``view_steps`` of the expert's next visits (:func:`~rf_sb3.algos.local_view_labels.view_samples`);
        the policy only ever sees views, so ``mission_sizes`` may exceed ``max_areas`` (e.g. 50-200
        with ``N = 20``), and validation decodes with local views
    :param views_per_mission: views drawn per labelled mission (``local_view``)
    :param view_steps: the expert's visits teacher-forced per view, at most (``local_view``)
    :param n_workers: background label processes (0: solve inline)
    :param max_pending: label batches solved ahead at most
    :param rotate: start each expert plan at a random area per sample
    :param augment: show each labelled mission through a random square symmetry per sample
    :param max_grad_norm: gradient-norm clipping
    :param eval_freq: updates between validation runs (greedy cost of ``val_missions``); 0: none
    :param val_missions: missions (or a count, drawn once from the env's regime, apart from the
        training draws) decoded greedily every ``eval_freq`` updates
    :param reference_costs: ``(len(val_missions),)`` reference costs for the validation gap
        ``cost / reference − 1``; by default the expert solver's costs on the validation missions
        (``two_stage``'s with a ``label_file``), solved inline at construction
    :param max_minutes: stop ``learn`` after this many minutes of wall clock (``None``: no limit)
    :param init_from: warm start: a saved model zip (an Imitation, REINFORCE or weights-only
        shipped model with a RouteFormerPolicy of the same architecture) whose policy weights
        replace the initial ones before learning (:func:`init_policy_from`); not re-applied when a
        saved Imitation model is loaded or resumed
    :param env_kwargs: keyword arguments of the batched env when ``env`` is the gym id
    :param stats_window_size: window of the episode statistics
    :param tensorboard_log: tensorboard log directory
    :param policy_kwargs: policy keyword arguments
    :param verbose: 0 none, 1 training information
    :param seed: seed of the labels, the rotations, the validation draws and torch/numpy
    :param device: ``"auto"``, ``"cpu"`` or ``"cuda"``
    :param _init_setup_model: build the network at creation
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"RouteFormerPolicy": RouteFormerPolicy}
    #: the wall-clock budget of the ``learn`` call in progress, in minutes
    _budget_minutes: float | None = None

    def __init__(
        self,
        policy: str | type[RouteFormerPolicy],
        env: GymEnv | str,
        learning_rate: float | Schedule = 3e-4,
        batch_size: int = 128,
        solver: str = "two_stage",
        solver_kwargs: dict[str, Any] | None = None,
        label_file: str | None = None,
        mission_sizes: list[int] | None = None,
        mission_size_weights: list[float] | None = None,
        local_view: bool = False,
        views_per_mission: int = 8,
        view_steps: int = 4,
        n_workers: int = 1,
        max_pending: int = 4,
        rotate: bool = True,
        augment: bool = False,
        max_grad_norm: float = 1.0,
        eval_freq: int = 500,
        val_missions: list[Mission] | int | None = 256,
        reference_costs: np.ndarray | None = None,
        max_minutes: float | None = None,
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
        super().__init__(
            policy,
            env,
            learning_rate,
            n_env_rows=batch_size,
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
        if self.env is not None:
            batch_size = self.env.num_envs
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        if max_minutes is not None and not max_minutes > 0:
            raise ValueError(f"max_minutes must be positive or None, got {max_minutes!r}")
        if eval_freq < 0:
            raise ValueError(f"eval_freq must be >= 0, got {eval_freq}")
        self.batch_size = int(batch_size)
        self.solver = solver
        self.solver_kwargs = dict(solver_kwargs or {})
        self.label_file = None if label_file is None else str(label_file)
        self.mission_sizes, self.mission_size_weights = check_mission_sizes(
            mission_sizes, mission_size_weights
        )
        if self.mission_sizes is not None and self.label_file is not None:
            raise ValueError(
                "mission_sizes draws solver labels of several sizes; a label_file holds one size"
            )
        for name, value in (("views_per_mission", views_per_mission), ("view_steps", view_steps)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        self.local_view = bool(local_view)
        self.views_per_mission = int(views_per_mission)
        self.view_steps = int(view_steps)
        self.n_workers = int(n_workers)
        self.max_pending = int(max_pending)
        self.rotate = bool(rotate)
        self.augment = bool(augment)
        self.eval_freq = int(eval_freq)
        self.max_minutes = max_minutes
        # labels need a fixed seed to be resumable: without one, one is drawn now and saved
        self.label_seed = int(seed) if seed is not None else int(np.random.SeedSequence().entropy % 2**32)
        self._label_position = 0
        self._decisions = np.zeros(0, dtype=np.int64)  # of the last update (train)
        self.label_source: LabelSource | None = None
        self._deadline: float | None = None  # of the ``learn`` call in progress
        if _init_setup_model:
            self._setup_and_warm_start(init_from)

    # ------------------------------------------------------------------ setup
    def _setup_model(self) -> None:
        self._build_policy()
        self._size_views = SizeViews(self.policy)  # views of the (new) policy for smaller sizes
        self.val_missions = missions_for_arrays(self.val_missions)  # a loaded model holds arrays
        if tuple(self.policy.heads) != DEFAULT_CYCLE:
            raise ValueError(
                f"Imitation learns the heads {DEFAULT_CYCLE} of a solver plan; the policy has {self.policy.heads}"
            )
        if self.local_view and not batched_log_probs_apply(self.policy):
            raise ValueError(
                "local_view scores partial episodes: it needs the policy's default decoder classes"
            )
        if self.local_view and self.view_areas < 1:
            raise ValueError(
                f"local_view needs a policy of at least 3 areas (max_areas), got {self.view_areas + 2}"
            )
        self._take_saved_rng_state()  # applied when it learns: ``load`` leaves the global RNG alone
        if self.env is not None:
            cfg = self._set_episode_kwargs()
            if cfg.fixed_heads and cfg.cost_model != "tsp":
                raise ValueError(
                    f"Imitation learns every head from the solver's plan; the env fixes {dict(cfg.fixed_heads)}"
                )
            if not self.local_view:  # local views have at most max_areas areas, whatever the mission's
                check_sizes_fit(self.mission_sizes, cfg.max_areas)
            self.label_source = self._make_label_source()  # checks the solver or the label file now
            if isinstance(self.val_missions, int):
                self._setup_validation(self.val_missions)

    def _make_label_source(self) -> LabelSource:
        cfg = self._env_config()
        if self.label_file is not None:
            source = FileLabels(self.label_file, self.batch_size, self.label_seed, self._label_position)
            problems = []
            if source.n_areas > cfg.max_areas:
                problems.append(f"{source.n_areas} areas per mission (the env takes at most {cfg.max_areas})")
            if source.n_corners != self.observation_space["corners"].shape[1]:
                problems.append(f"{source.n_corners}-corner areas")
            if not np.isclose(source.sweep_width, cfg.sweep_width):
                problems.append(f"sweep width {source.sweep_width} (the env's is {cfg.sweep_width})")
            if source.cost_model != cfg.cost_model:
                problems.append(
                    f"plans for cost model {source.cost_model!r} (the env's is {cfg.cost_model!r})"
                )
            if problems:
                raise ValueError(f"label file {self.label_file} does not fit the env: " + "; ".join(problems))
            return source
        return SolverLabels(
            self.solver,
            self.solver_kwargs,
            regime=cfg.regime,
            n_areas=cfg.n_areas,
            sweep_width=cfg.sweep_width,
            cost_model=cfg.cost_model,
            batch_size=self.batch_size,
            seed=self.label_seed,
            n_workers=self.n_workers,
            max_pending=self.max_pending,
            position=self._label_position,
            mission_sizes=self.mission_sizes,
            mission_size_weights=self.mission_size_weights,
        )

    def _setup_validation(self, count: int) -> None:
        """Draw ``count`` validation missions apart from the training draws (of the env's size, or
        spread evenly over ``mission_sizes``: the first ``count mod len(mission_sizes)`` sizes get
        one more); unless reference costs were given, solve them with the expert solver (inline)
        for the validation gap."""
        cfg = self._env_config()
        rng = np.random.default_rng([self.label_seed, *_VAL_STREAM])
        self.val_missions = [
            Mission(c, sweep_width=cfg.sweep_width, validate=False)
            for n, share in spread_over_sizes(count, self.mission_sizes or [cfg.n_areas])
            for c in make_corners(cfg.regime, n, share, rng)
        ]
        if self.reference_costs is None and count > 0:
            solver = self.solver if self.label_file is None else "two_stage"
            kwargs = self.solver_kwargs if self.label_file is None else {}
            check_solver(solver, kwargs, cfg.cost_model)
            from rf_sb3.solvers import solve

            self.reference_costs = np.array(
                [solve(m, solver, cost_model=cfg.cost_model, **kwargs).cost for m in self.val_missions]
            )

    # ------------------------------------------------------------- episodes
    def teacher_forced(self, labels: LabelBatch, sweep_width: float) -> tuple[th.Tensor, th.Tensor]:
        """Log-probabilities and costs of the expert plans under the policy (gradients flow when
        grad is enabled).

        :param labels: the missions and expert plans
        :param sweep_width: the missions' sweep width
        :return: plan log-probabilities ``(B,)`` and plan costs ``(B,)`` (from the geometry)
        """
        player = self.player_for(self._size_views(labels.order.shape[1]))
        obs = player.observe(labels.missions(sweep_width))
        actions = th.as_tensor(labels.actions(), device=self.device)
        ep = player.play(obs, actions=actions)
        return ep.log_prob, ep.costs

    @property
    def view_areas(self) -> int:
        """Unvisited areas per local view: the policy's ``max_areas`` minus the two forced visits."""
        return int(self.observation_space["area_mask"].shape[0]) - 2

    def teacher_forced_views(self, samples: ViewSamples) -> th.Tensor:
        """Step log-probabilities of local-view samples under the policy (gradients flow when grad
        is enabled).

        :param samples: sub-missions of at most ``max_areas`` areas and their teacher-forced steps
        :return: ``(V, 2 + view_steps)``, 0 where not ``samples.live``
        """
        obs = self.player.observe(samples.missions)
        enc = self.policy.encode(obs)
        actions = th.as_tensor(samples.actions, device=self.device)
        live = th.as_tensor(samples.live, device=self.device)
        return episode_log_probs(self.policy, enc, DecodeState.from_obs(obs), actions, live)

    def greedy_costs(self, missions: list[Mission]) -> np.ndarray:
        """Greedy costs of the policy (eval mode, no autograd); the missions of each size are
        played together by the policy's view for that size. With ``local_view``: the costs of the
        local-view decode's orders with their exact modes.

        :return: ``(len(missions),)``
        """
        if not self.local_view:
            return greedy_costs_by_size(self.player_for, self._size_views, missions)
        from envs.mode_dp import mode_dp
        from rf_sb3.local_view import LocalViewDecoder
        from rf_sb3.policy_backend import SB3PolicyBackend
        from rf_sb3.solvers import make_problem

        kwargs = getattr(self, "episode_kwargs", {})
        backend = SB3PolicyBackend(self, env_kwargs=kwargs, batch_size=self.eval_batch_size)
        orders = LocalViewDecoder(backend, self.view_areas).orders(missions)
        cost_model = kwargs.get("cost_model", "transit")
        return np.array([mode_dp(make_problem(m, cost_model).D, o)[0] for m, o in zip(missions, orders)])

    # --------------------------------------------------------------- update
    def _next_labels(self) -> LabelBatch:
        source = self.label_source
        assert source is not None
        labels = source.next_batch()
        if self.rotate:  # a pure function of (seed, position): the same rotations after a resume
            labels = labels.rotated(np.random.default_rng([self.label_seed, source.position, 1]))
        if self.augment:  # as the rotations: a pure function of (seed, position)
            labels = labels.transformed(np.random.default_rng([self.label_seed, source.position, 2]))
        self._label_position = source.position
        return labels

    def train(self, labels: LabelBatch) -> None:
        """One gradient step of cross-entropy on a label batch (with ``local_view``: on the
        batch's local-view decisions, :func:`~rf_sb3.algos.local_view_labels.view_samples`); the
        decisions learned from, per row (mission or view), are left in ``_decisions``.

        :param labels: ``B`` missions with their expert plans
        """
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        assert self.label_source is not None
        sweep_width = self.label_source.sweep_width
        if self.local_view:
            rng = np.random.default_rng([self.label_seed, self._label_position, 3])
            solved = bool(getattr(self, "episode_kwargs", {}).get("solved_heads"))
            samples = view_samples(
                labels, sweep_width, self.view_areas, self.views_per_mission, self.view_steps, rng, not solved
            )
            if not len(samples):
                raise ValueError("no local-view decision in this label batch (every expert left its views)")
            labelled = th.as_tensor(samples.labelled, device=self.device)
            step_lp = self.teacher_forced_views(samples)
            decisions = samples.labelled.sum(1)
            loss = -(step_lp * labelled).sum() / labelled.sum()
            nll_per_decision = float(loss.item())
            costs = th.as_tensor(labels.costs)
        else:
            log_prob, costs = self.teacher_forced(labels, sweep_width)
            loss = -log_prob.mean()
            decisions = np.full(labels.order.shape[0], labels.order.shape[1])
            nll_per_decision = float(loss.item()) / labels.order.shape[1]
        self.policy.optimizer.zero_grad()
        loss.backward()
        grad_norm = nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
        self.policy.optimizer.step()
        self._n_updates += 1
        self._train_logs = {
            "train/loss": float(loss.item()),
            "train/nll_per_decision": nll_per_decision,
            "train/expert_cost": float(costs.detach().double().mean().item()),
            "train/grad_norm": float(grad_norm.item()),
        }
        self._decisions = decisions

    def _one_update(self, callback: BaseCallback) -> bool:
        callback.on_rollout_start()
        labels = self._next_labels()
        callback.on_rollout_end()
        self.train(labels)
        self._missions_done += labels.order.shape[0]
        # one env step per decision learned from (as REINFORCE counts its missions' decisions)
        return emulate_env_steps(self, callback, self._decisions, int(self._decisions.max()))

    def _logs_after_update(self) -> dict[str, float]:
        """Every ``eval_freq`` updates, the greedy cost (and gap) of ``val_missions``."""
        if not (self.eval_freq and self.val_missions and self._n_updates % self.eval_freq == 0):
            return {}
        return self._greedy_gap_logs(self.greedy_costs(self.val_missions))  # type: ignore[arg-type]

    def _dump_due(self, log_interval: int, logs: dict[str, float]) -> bool:
        """After every validation run, and every ``log_interval`` updates."""
        return bool(logs) or super()._dump_due(log_interval, logs)

    def _learn_callback(self, callback: MaybeCallback, max_minutes: float | None) -> MaybeCallback:
        """``callback``; the budget (``max_minutes``, else the constructor's) is checked before
        each update (:meth:`_out_of_time`)."""
        if max_minutes is not None and not max_minutes > 0:
            raise ValueError(f"max_minutes must be positive or None, got {max_minutes!r}")
        self._budget_minutes = self.max_minutes if max_minutes is None else max_minutes
        return callback

    @contextlib.contextmanager
    def _updates_session(self) -> Iterator[None]:
        """The label source (background label workers run during the updates and are shut down
        after them, also on an error) and the deadline of the budget."""
        if self.label_source is None:
            self.label_source = self._make_label_source()
        budget = self._budget_minutes
        self._deadline = None if budget is None else _clock() + 60.0 * budget
        try:
            if isinstance(self.label_source, SolverLabels):
                self.label_source.start()
            yield
        finally:
            self.label_source.close()
            self._deadline = None

    def _out_of_time(self) -> bool:
        return self._deadline is not None and _clock() >= self._deadline

    def learn(
        self: SelfImitation,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 100,
        tb_log_name: str = "Imitation",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
        max_minutes: float | None = None,
    ) -> SelfImitation:
        """Train for ``total_timesteps`` env steps (one step = one area decision of one mission),
        or until the time budget has passed, checked before each update
        (:meth:`RouteFormerAlgorithm.learn`). Background label workers run during the call and are
        shut down when it returns (or raises).

        :param total_timesteps: env steps to train for
        :param callback: SB3 callback(s), called once per decision of each update's missions
        :param log_interval: dump the logs every ``log_interval`` updates (and after every validation run)
        :param tb_log_name: tensorboard run name
        :param reset_num_timesteps: start the step count at zero
        :param progress_bar: show a progress bar
        :param max_minutes: this call's wall-clock budget (as ``REINFORCE.learn``'s); ``None``: the
            constructor's ``max_minutes``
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
    @classmethod
    def load(cls: type[SelfImitation], *args: Any, **kwargs: Any) -> SelfImitation:  # type: ignore[override]
        """:meth:`RouteFormerAlgorithm.load` (the caller's global RNG states are left alone; the
        saved policy, optimizer, label position and torch RNG state resume the run). The
        constructor's ``max_minutes`` is one call's budget, not a property of the run, so it is
        cleared: a resumed run gets only the budget its own call sets (``learn(max_minutes=...)``,
        ``rf-sb3 train --max-minutes``)."""
        model = super().load(*args, **kwargs)
        model.max_minutes = None
        return model

    def _excluded_save_params(self) -> list[str]:
        return [
            *super()._excluded_save_params(),
            "label_source",
            "_deadline",
            "_budget_minutes",
            "_size_views",
            "_decisions",
        ]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        return ["policy", "policy.optimizer"], []


__all__ = ["Imitation"]
