"""rl-baselines3-zoo integration: ``python -m rf_sb3.zoo train|enjoy|optimize [rl-zoo options]``.

rl-zoo3 knows neither sb3-contrib's MaskablePPO nor this project's REINFORCE, and resolves the
``policy`` hyper-parameter through each algorithm's ``policy_aliases``. :func:`register`:

* adds ``ppo_mask`` and ``reinforce`` to ``rl_zoo3.ALGOS`` and ``"RouteFormerPolicy"`` to both
  algorithms' aliases (importing ``envs`` registers the env id);
* adds their hyper-parameter samplers to rl-zoo's ``HYPERPARAMS_SAMPLER`` (the search spaces of
  ``tuning.search_spaces``, the ones ``rf-sb3 tune`` searches, merged over the YAML's nested
  ``policy_kwargs``/``baseline_kwargs`` and fitted to the env by ``tuning.constraints``; ``n_envs``
  stays the YAML's, since rl-zoo builds the envs before it samples, and REINFORCE's shared
  baseline gets an ``n_rollouts`` that divides it) and converters to
  ``HYPERPARAMS_CONVERTER`` (for ``--trial-id``), so ``-optimize`` works;
* makes rl-zoo use the ``ExperimentManager`` subclass below, which builds the evaluation env with the
  YAML's ``env_kwargs`` unless ``--eval-env-kwargs`` is given (rl-zoo 2.9 builds it without them,
  and every tuned YAML carries ``env_kwargs``), and which passes ``norm_obs_keys`` =
  ``envs.normalizable_keys(...)`` to ``VecNormalize`` for ``normalize: true`` (the masks are
  ``MultiBinary`` and must not be normalized) unless the YAML names its own keys, and which
  seeds the sampler of a stored study (``--storage``) per process (``tuning.samplers.sampler_seed``),
  so concurrent ``optimize`` processes do not repeat each other's trials.

Commands (the first argument; none means ``train``)::

    python -m rf_sb3.zoo train --algo reinforce --env RouteFormer/CoverageRouting-v0 \\
        -conf zoo_configs/reinforce.yml -n 100000 -f logs/
    python -m rf_sb3.zoo optimize --algo ppo_mask --env RouteFormer/CoverageRouting-v0 \\
        -conf zoo_configs/ppo_mask.yml -n 20000 --n-trials 10
    python -m rf_sb3.zoo enjoy --algo reinforce --env RouteFormer/CoverageRouting-v0 -f logs/ -n 40

``optimize`` is ``train -optimize``. ``enjoy`` renders in a matplotlib window (``render_mode
"human"``; add ``--no-render`` on a machine without a display).
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from typing import Any

COMMANDS: tuple[str, ...] = ("train", "enjoy", "optimize")
ALGOS: tuple[str, ...] = ("reinforce", "ppo_mask")
#: what :class:`ExperimentManager` tells the samplers about the running optimization
_CONTEXT: dict[str, Any] = {}
_MANAGER: list[type] = []


def zoo_sampler(algo: str) -> Callable[..., dict[str, Any]]:
    """rl-zoo's sampler signature ``(trial, n_actions, n_envs, additional_args) -> hyperparams``
    around the search space of ``algo`` (``tuning.search_spaces``).

    :param algo: ``"reinforce"`` or ``"ppo_mask"``
    """

    def sample(trial: Any, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
        import optuna

        from tuning.constraints import fit_config
        from tuning.params import PinnedTrial, deep_merge
        from tuning.search_spaces import search_space

        base = dict(_CONTEXT.get("hyperparams") or {})
        sampled = search_space(algo)(PinnedTrial(trial, {"n_envs": n_envs}))
        config = deep_merge(base, sampled)
        config["n_envs"] = n_envs
        n_areas = int(_CONTEXT.get("n_areas", 20))
        chunk = int(_CONTEXT.get("chunk_steps", 1))
        config, notes = fit_config(algo, config, n_areas, chunk, dict(_CONTEXT.get("fixed") or {}))
        if config.get("baseline") == "shared":  # fit_config fitted n_rollouts to divide n_envs (rows)
            kwargs = dict(config.get("baseline_kwargs") or {})
            group = int(kwargs.get("n_rollouts", 8)) * int(kwargs.get("augment", 1))
            if n_envs % group:
                raise optuna.TrialPruned(
                    f"the shared baseline needs n_envs divisible by n_rollouts * augment (n_envs={n_envs})"
                )
        trial.set_user_attr("notes", notes)
        config.pop("n_envs")
        return config

    sample.__name__ = f"sample_{algo}_params"
    return sample


def convert_params(params: dict[str, Any]) -> dict[str, Any]:
    """A trial's dotted parameters (``policy_kwargs.embed_dim``) as nested hyper-parameters."""
    from tuning.params import unflatten

    out = unflatten(params)
    out.pop("n_envs", None)
    return out


def _manager_class() -> type:
    """:class:`rl_zoo3.exp_manager.ExperimentManager` with this project's two fixes (built once)."""
    if _MANAGER:
        return _MANAGER[0]
    from gymnasium import spaces
    from rl_zoo3.exp_manager import ExperimentManager as ZooManager

    import envs

    class ExperimentManager(ZooManager):
        """rl-zoo's manager; the eval env gets the YAML's ``env_kwargs``; masks are not normalized."""

        def create_envs(self, n_envs: int, eval_env: bool = False, no_log: bool = False):
            if eval_env and self._eval_env_kwargs_args is None:
                self.eval_env_kwargs = dict(self.env_kwargs)
            return super().create_envs(n_envs, eval_env=eval_env, no_log=no_log)

        def _maybe_normalize(self, env, eval_env: bool):
            space = env.observation_space
            if (
                self.normalize
                and "norm_obs_keys" not in self.normalize_kwargs
                and isinstance(space, spaces.Dict)
                and "action_mask" in space.spaces
            ):
                self.normalize_kwargs["norm_obs_keys"] = envs.normalizable_keys(space)
            return super()._maybe_normalize(env, eval_env)

        def _create_sampler(self, sampler_method: str):
            if self.storage is None:
                return super()._create_sampler(sampler_method)
            from tuning.samplers import sampler_seed

            seed = self.seed  # a shared study: each process draws its own points (as rf-sb3 tune)
            self.seed = sampler_seed(seed, 0, 0, shared=True)
            try:
                return super()._create_sampler(sampler_method)
            finally:
                self.seed = seed

        def hyperparameters_optimization(self) -> None:
            _CONTEXT.update(
                hyperparams=dict(self._hyperparams),
                fixed=dict(self.custom_hyperparams or {}),
                n_areas=int(self.env_kwargs.get("n_areas", 20)),
                chunk_steps=max(1, self.n_timesteps // max(1, self.n_evaluations or 1)),
            )
            super().hyperparameters_optimization()

    _MANAGER.append(ExperimentManager)
    return ExperimentManager


def register() -> None:
    """Make ``ppo_mask``, ``reinforce``, their samplers and ``RouteFormerPolicy`` known to rl-zoo3."""
    import rl_zoo3
    import rl_zoo3.train
    from rl_zoo3.hyperparams_opt import HYPERPARAMS_CONVERTER, HYPERPARAMS_SAMPLER
    from sb3_contrib import MaskablePPO

    import envs  # noqa: F401  (registers RouteFormer/CoverageRouting-v0)
    from rf_sb3.algos.reinforce import REINFORCE
    from rf_sb3.policy.routeformer_policy import RouteFormerPolicy

    rl_zoo3.ALGOS.setdefault("ppo_mask", MaskablePPO)
    rl_zoo3.ALGOS.setdefault("reinforce", REINFORCE)
    MaskablePPO.policy_aliases.setdefault("RouteFormerPolicy", RouteFormerPolicy)
    REINFORCE.policy_aliases.setdefault("RouteFormerPolicy", RouteFormerPolicy)
    for algo in ALGOS:
        HYPERPARAMS_SAMPLER.setdefault(algo, zoo_sampler(algo))
        HYPERPARAMS_CONVERTER.setdefault(algo, convert_params)
    rl_zoo3.train.ExperimentManager = _manager_class()


def main(argv: Sequence[str] | None = None) -> None:
    """Run rl-zoo's ``train`` (also for ``optimize``, with ``-optimize``) or ``enjoy``.

    :param argv: the arguments (default ``sys.argv[1:]``); a first argument in :data:`COMMANDS`
        picks the command, otherwise it is ``train``
    """
    args = list(sys.argv[1:] if argv is None else argv)
    command = args.pop(0) if args and args[0] in COMMANDS else "train"
    if command == "optimize" and "-optimize" not in args and "--optimize-hyperparameters" not in args:
        args.append("-optimize")
    register()
    saved = sys.argv
    sys.argv = [f"rf_sb3.zoo {command}", *args]
    try:
        if command == "enjoy":
            from rl_zoo3.enjoy import enjoy

            enjoy()
        else:
            rl_zoo3_train()
    finally:
        sys.argv = saved


def rl_zoo3_train() -> None:
    """rl-zoo's trainer (after :func:`register`)."""
    from rl_zoo3.train import train

    train()


if __name__ == "__main__":
    main()
