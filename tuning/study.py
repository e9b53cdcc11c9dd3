"""``run_study``: an Optuna study over one algorithm's search space, with its outputs on disk.

After every finished trial the study writes, atomically, ``<out_dir>/<study_name>_trials.csv``
(every trial) and, once a trial has completed, ``<out_dir>/<study_name>.yml``: the best trial's
full config as an rl-zoo style entry for ``RouteFormer/CoverageRouting-v0``, which
``rf-sb3 train --conf`` and ``python -m rf_sb3.zoo -conf`` read as they are.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import optuna

from rf_sb3.train_config import algorithm_class, load_config, split_config
from tuning.evaluation import Validator, check_reference, env_config, reference_costs, validation_missions
from tuning.objective import Objective
from tuning.params import deep_merge, merged_env_kwargs
from tuning.reports import write_best_yaml, write_trials_csv
from tuning.search_spaces import search_space

SAMPLERS: tuple[str, ...] = ("tpe", "random")
PRUNERS: tuple[str, ...] = ("median", "halving", "none")
#: validation missions are drawn with ``seed + VAL_SEED_OFFSET`` unless ``val_seed`` is given, so
#: they differ from the training missions REINFORCE draws with ``seed``
VAL_SEED_OFFSET = 1_000_003
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")


@dataclass
class StudyResult:
    """What :func:`run_study` leaves.

    :param study: the Optuna study (all its trials, earlier runs of a stored study included)
    :param best_trial: the best completed trial, ``None`` when none completed
    :param yaml_path: the best config's YAML, ``None`` when no trial completed
    :param csv_path: the trials' CSV
    :param metric: what a trial's value is
    """

    study: optuna.Study
    best_trial: optuna.trial.FrozenTrial | None
    yaml_path: Path | None
    csv_path: Path
    metric: str

    @property
    def best_config(self) -> dict[str, Any] | None:
        """The best trial's config entry."""
        return None if self.best_trial is None else dict(self.best_trial.user_attrs["config"])

    def counts(self) -> dict[str, int]:
        """Trials per state name (``COMPLETE``, ``PRUNED``, ``FAIL``, ...)."""
        out: dict[str, int] = {}
        for t in self.study.trials:
            out[t.state.name] = out.get(t.state.name, 0) + 1
        return out


def make_sampler(sampler: str | optuna.samplers.BaseSampler, seed: int | None) -> optuna.samplers.BaseSampler:
    """``"tpe"`` (multivariate TPE, 5 random start-up trials) or ``"random"``, or a sampler instance.

    :param sampler: a name in :data:`SAMPLERS` or an Optuna sampler
    :param seed: the sampler's seed
    """
    if isinstance(sampler, optuna.samplers.BaseSampler):
        return sampler
    if sampler == "tpe":
        return optuna.samplers.TPESampler(seed=seed, n_startup_trials=5, multivariate=True)
    if sampler == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    raise ValueError(f"unknown sampler {sampler!r}; choose one of {list(SAMPLERS)}")


def make_pruner(pruner: str | optuna.pruners.BasePruner, n_timesteps: int) -> optuna.pruners.BasePruner:
    """``"median"`` (after 5 trials, from a third of the budget on, as rl-zoo), ``"halving"``,
    ``"none"``, or a pruner instance.

    :param pruner: a name in :data:`PRUNERS` or an Optuna pruner
    :param n_timesteps: env steps per trial (reports are made at env-step counts)
    """
    if isinstance(pruner, optuna.pruners.BasePruner):
        return pruner
    if pruner == "median":
        return optuna.pruners.MedianPruner(n_startup_trials=5, n_warmup_steps=n_timesteps // 3)
    if pruner == "halving":
        return optuna.pruners.SuccessiveHalvingPruner()
    if pruner == "none":
        return optuna.pruners.NopPruner()
    raise ValueError(f"unknown pruner {pruner!r}; choose one of {list(PRUNERS)}")


def _check_counts(n_trials: int, timeout: float | None, n_timesteps: int, n_evaluations: int) -> None:
    if isinstance(n_trials, bool) or not isinstance(n_trials, int) or n_trials < 1:
        raise ValueError(f"n_trials must be an integer >= 1, got {n_trials!r}")
    if timeout is not None and not timeout > 0:
        raise ValueError(f"timeout must be positive seconds (or None), got {timeout!r}")
    if n_timesteps < 1:
        raise ValueError(f"n_timesteps must be >= 1, got {n_timesteps}")
    if not 1 <= n_evaluations <= n_timesteps:
        raise ValueError(f"n_evaluations must be in [1, n_timesteps={n_timesteps}], got {n_evaluations}")


def run_study(
    algo: str,
    n_trials: int,
    timeout: float | None = None,
    n_timesteps: int = 200_000,
    storage: str | None = None,
    study_name: str | None = None,
    sampler: str | optuna.samplers.BaseSampler = "tpe",
    pruner: str | optuna.pruners.BasePruner = "median",
    seed: int = 0,
    env_kwargs: Mapping[str, Any] | None = None,
    out_dir: str | Path = "tuning_results",
    conf: str | Path | None = None,
    params: Mapping[str, Any] | None = None,
    n_evaluations: int = 5,
    n_val: int = 128,
    val_seed: int | None = None,
    reference: str | None = "local_search",
    device: str = "auto",
    verbose: int = 0,
) -> StudyResult:
    """Search one algorithm's hyper-parameters with Optuna and write the best as YAML.

    :param algo: ``"reinforce"`` or ``"ppo_mask"``
    :param n_trials: trials to run in this call (>= 1)
    :param timeout: stop starting trials after this many seconds (``None``: no limit)
    :param n_timesteps: env steps of training per trial
    :param storage: Optuna storage URL (``"sqlite:///tune.db"``) to keep and resume the study;
        ``None``: in memory
    :param study_name: the study's name (also the output files' stem); default ``rf_<algo>``
    :param sampler: ``"tpe"``, ``"random"`` or an Optuna sampler
    :param pruner: ``"median"``, ``"halving"``, ``"none"`` or an Optuna pruner
    :param seed: seed of the sampler and of every trial's model
    :param env_kwargs: env keyword arguments (``{"n_areas": 10}``)
    :param out_dir: folder of the outputs (created)
    :param conf: the base YAML config (default ``zoo_configs/<algo>.yml``)
    :param params: fixed hyper-parameters merged over the base; they pin the dimensions they name
    :param n_evaluations: validation reports per trial
    :param n_val: validation missions
    :param val_seed: their seed (default ``seed + VAL_SEED_OFFSET``)
    :param reference: solver whose costs the score is a gap to (``None``: score = mean cost)
    :param device: torch device of the models
    :param verbose: verbosity of the models
    :raises ValueError: for a bad argument, before any training; or when every trial of this call
        failed (the message gives the first error; the CSV is still written)
    """
    search_space(algo)
    _check_counts(n_trials, timeout, n_timesteps, n_evaluations)
    name = study_name or f"rf_{algo}"
    if not _NAME.match(name):
        raise ValueError(f"study name {name!r} must be letters, digits, '.', '_' or '-' (it names files)")
    if reference is not None:
        check_reference(reference)
    the_sampler, the_pruner = make_sampler(sampler, seed), make_pruner(pruner, n_timesteps)
    base = load_config(conf, algo=algo)
    fixed = dict(params or {})
    split_config(algorithm_class(algo), deep_merge(base, fixed))  # unknown keys fail here, by name
    env_kw = merged_env_kwargs(base, fixed, env_kwargs)
    cfg = env_config(env_kw)
    missions = validation_missions(cfg, n_val, seed + VAL_SEED_OFFSET if val_seed is None else val_seed)
    ref = None if reference is None else reference_costs(missions, reference, cfg.cost_model)
    metric = "mean cost" if reference is None else f"mean gap to {reference}"
    objective = Objective(
        algo,
        base,
        fixed,
        env_kw,
        n_timesteps,
        n_evaluations,
        Validator(missions, env_kw, ref),
        seed=seed,
        device=device,
        verbose=verbose,
    )
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    yaml_path, csv_path = out / f"{name}.yml", out / f"{name}_trials.csv"

    study = optuna.create_study(
        storage=storage,
        sampler=the_sampler,
        pruner=the_pruner,
        study_name=name,
        direction="minimize",
        load_if_exists=True,
    )
    for key, value in (("algo", algo), ("metric", metric)):
        stored = study.user_attrs.get(key)
        if stored is not None and stored != value:
            raise ValueError(
                f"study {name!r} in {storage} has {key} {stored!r}, not {value!r}: use a new name"
            )
    study.set_user_attr("algo", algo)
    study.set_user_attr("metric", metric)
    first_new = len(study.trials)

    def write_outputs(study: optuna.Study, _trial: optuna.trial.FrozenTrial | None = None) -> None:
        write_trials_csv(csv_path, study.trials)
        best = _best(study)
        if best is not None:
            write_best_yaml(yaml_path, best, name, algo, metric)

    study.optimize(
        objective,
        n_trials=n_trials,
        timeout=timeout,
        catch=(ValueError, RuntimeError),
        callbacks=[write_outputs],
    )
    write_outputs(study)
    best = _best(study)
    new = study.trials[first_new:]
    if new and all(t.state == optuna.trial.TrialState.FAIL for t in new):
        error = new[0].user_attrs.get("error", "see the Optuna log")
        raise ValueError(f"all {len(new)} trials of study {name!r} failed; first error: {error}")
    return StudyResult(study, best, yaml_path if best is not None else None, csv_path, metric)


def _best(study: optuna.Study) -> optuna.trial.FrozenTrial | None:
    done = [
        t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE and "config" in t.user_attrs
    ]
    return min(done, key=lambda t: t.value) if done else None
