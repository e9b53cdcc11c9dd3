"""The Optuna objective: build a trial's model, train it in chunks, report the greedy validation score.

A trial's config is ``base ⊕ fixed ⊕ sampled`` (nested merges, later wins; dimensions pinned by
``fixed`` are not sampled), with the env keyword arguments and the budget written in, then fitted
to the env (:func:`tuning.constraints.fit_config`). The model comes from
``rf_sb3.train_config.build_model``; after each of ``n_evaluations`` chunks of
``n_timesteps / n_evaluations`` env steps it decodes the validation missions greedily, reports the
score (mean gap to the reference solver, or mean cost without one) at step = env steps so far
(the chunk's target, equal across trials), and stops when the pruner says so. The trial's full
config, its adjustments and its last validation numbers are kept as user attributes.
"""

from __future__ import annotations

import gc
import math
from collections.abc import Mapping
from typing import Any

import optuna
from stable_baselines3.common.vec_env import VecMonitor, is_vecenv_wrapped

from rf_sb3.train_config import build_model
from tuning.constraints import fit_config
from tuning.evaluation import Validator
from tuning.params import PinnedTrial, deep_merge, flatten, merged_env_kwargs
from tuning.search_spaces import search_space


class Objective:
    """Callable ``(trial) -> score`` (minimized).

    :param algo: ``"reinforce"`` or ``"ppo_mask"``
    :param base_config: the algorithm's config entry (e.g. ``zoo_configs/<algo>.yml``)
    :param fixed: fixed hyper-parameters, merged over the base; they pin the dimensions they name
    :param env_kwargs: env keyword arguments (merged over the base's and the fixed ``env_kwargs``)
    :param n_timesteps: env steps of training per trial
    :param n_evaluations: validation reports per trial (training chunks)
    :param validator: the validation missions and the score
    :param seed: seed of every trial's model (the same for all: trials differ by hyper-parameters)
    :param device: torch device
    :param verbose: verbosity of the models
    :param run_id: written into every trial's ``run`` user attribute (which call ran it)
    """

    def __init__(
        self,
        algo: str,
        base_config: Mapping[str, Any],
        fixed: Mapping[str, Any],
        env_kwargs: Mapping[str, Any],
        n_timesteps: int,
        n_evaluations: int,
        validator: Validator,
        seed: int = 0,
        device: str = "auto",
        verbose: int = 0,
        run_id: str | None = None,
    ) -> None:
        if n_timesteps < 1:
            raise ValueError(f"n_timesteps must be >= 1, got {n_timesteps}")
        if n_evaluations < 1:
            raise ValueError(f"n_evaluations must be >= 1, got {n_evaluations}")
        self.algo = algo
        self.space = search_space(algo)
        self.base_config = dict(base_config)
        self.fixed = dict(fixed)
        self.env_kwargs = merged_env_kwargs(self.base_config, self.fixed, env_kwargs)
        self.n_timesteps = int(n_timesteps)
        self.n_evaluations = int(n_evaluations)
        self.chunk_steps = math.ceil(self.n_timesteps / self.n_evaluations)
        self.validator = validator
        self.seed = seed
        self.device = device
        self.verbose = verbose
        self.run_id = run_id
        #: number of the last trial started in this process (``None`` before the first)
        self.last_trial: int | None = None

    def trial_config(self, trial: optuna.Trial) -> tuple[dict[str, Any], list[str]]:
        """Sample the trial's hyper-parameters and build its full config entry.

        :param trial: the Optuna trial
        :return: ``(config, notes)``: the entry and the adjustments made to fit the env
        """
        sampled = self.space(PinnedTrial(trial, flatten(self.fixed)))
        config = deep_merge(deep_merge(self.base_config, self.fixed), sampled)
        config["env_kwargs"] = dict(self.env_kwargs)
        config["n_timesteps"] = self.n_timesteps
        n_areas = int(self.env_kwargs.get("n_areas", 20))
        return fit_config(self.algo, config, n_areas, self.chunk_steps, self.fixed)

    def __call__(self, trial: optuna.Trial) -> float:
        """Train and validate one trial.

        :param trial: the Optuna trial
        :return: the last validation score
        :raises optuna.TrialPruned: when the pruner stops the trial
        """
        self.last_trial = trial.number
        try:
            return self._run(trial)
        except optuna.TrialPruned:
            raise
        except (Exception, KeyboardInterrupt) as exc:
            message = (
                str(exc)
                if isinstance(exc, KeyboardInterrupt) and str(exc)
                else f"{type(exc).__name__}: {exc}"
            )
            try:
                trial.set_user_attr("error", message)
            except Exception:  # the storage may be what failed; keep the original error
                pass
            raise
        finally:
            gc.collect()

    def _run(self, trial: optuna.Trial) -> float:
        if trial.user_attrs.get("error"):  # a retry starts with the failed trial's attributes
            trial.set_user_attr("error", "")
        if self.run_id is not None:  # a retried trial counts for the call that runs it
            trial.set_user_attr("run", self.run_id)
        config, notes = self.trial_config(trial)
        trial.set_user_attr("config", config)
        trial.set_user_attr("notes", notes)
        trial.set_user_attr("model_seed", self.seed)
        model, _ = build_model(self.algo, config, seed=self.seed, device=self.device, verbose=self.verbose)
        env = model.get_env()
        if env is not None and not is_vecenv_wrapped(env, VecMonitor):  # rollout/ep_rew_mean in the logs
            model.set_env(VecMonitor(env))
        value = math.nan
        for i in range(self.n_evaluations):
            target = min(self.n_timesteps, (i + 1) * self.chunk_steps)
            remaining = target - (model.num_timesteps if i else 0)
            if remaining > 0:  # a chunk can be covered by the previous one's last update
                model.learn(remaining, reset_num_timesteps=i == 0)
            scores = self.validator.score(self.validator.costs(model))
            value = scores["value"]
            for key, val in scores.items():
                if key != "value":
                    trial.set_user_attr(key, val)
            trial.set_user_attr("timesteps", int(model.num_timesteps))
            if model.ep_info_buffer:  # VecMonitor's episodes: what rollout/ep_rew_mean logs
                trial.set_user_attr(
                    "train_ep_rew_mean",
                    float(sum(e["r"] for e in model.ep_info_buffer) / len(model.ep_info_buffer)),
                )
            if not math.isfinite(value):
                raise RuntimeError(f"validation score is {value} after {model.num_timesteps} steps")
            trial.report(value, step=target)
            if trial.should_prune():
                raise optuna.TrialPruned(f"pruned at {target} env steps (score {value:.5g})")
        return value
