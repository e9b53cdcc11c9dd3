"""rl-zoo style training configurations: load a YAML entry, validate every key, build the model.

No ``eval``: values are YAML scalars, lists and dicts; a string value of a key ending in
``_class`` (e.g. ``optimizer_class: torch.optim.AdamW``) is resolved as a dotted import path.
"""

from __future__ import annotations

import importlib
import inspect
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from envs import ENV_ID

ALGORITHMS: dict[str, str] = {
    "reinforce": "rf_sb3.algos.reinforce.REINFORCE",
    "imitation": "rf_sb3.algos.imitation.Imitation",
    "ppo_mask": "sb3_contrib.MaskablePPO",
}
#: keys of a config entry that are not constructor arguments of the algorithm
META_KEYS: tuple[str, ...] = ("n_envs", "n_timesteps", "policy", "env_kwargs")
DEFAULT_CONFIGS = Path(__file__).resolve().parent.parent / "zoo_configs"


def resolve_dotted(path: str) -> Any:
    """Import ``package.module.Name`` and return ``Name``.

    :raises ValueError: naming the path when it does not resolve
    """
    module, _, name = path.rpartition(".")
    if not module:
        raise ValueError(f"{path!r} is not a dotted path (package.module.Name)")
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"cannot resolve {path!r}: {exc}") from exc


def algorithm_class(algo: str) -> type:
    """The SB3 algorithm class of a name in :data:`ALGORITHMS` (or a dotted path)."""
    path = ALGORITHMS.get(algo, algo)
    if "." not in path:
        raise ValueError(
            f"unknown algorithm {algo!r}; choose one of {sorted(ALGORITHMS)} or a dotted class path"
        )
    return resolve_dotted(path)


def _resolve_classes(value: Any, key: str = "") -> Any:
    if isinstance(value, Mapping):
        return {k: _resolve_classes(v, k) for k, v in value.items()}
    if isinstance(value, str) and key.endswith("_class"):
        return resolve_dotted(value)
    return value


def load_config(path: str | Path, env_id: str = ENV_ID) -> dict[str, Any]:
    """Read one env id's entry of an rl-zoo style YAML file.

    :raises ValueError: missing file or entry, or an entry that is not a mapping
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"config file {path} does not exist")
    with path.open() as f:
        data = yaml.safe_load(f)
    if not isinstance(data, Mapping) or env_id not in data:
        raise ValueError(f"{path}: no entry for env id {env_id!r}")
    entry = data[env_id]
    if not isinstance(entry, Mapping):
        raise ValueError(f"{path}: entry {env_id!r} must be a mapping of hyper-parameters")
    return dict(entry)


def parse_overrides(items: list[str] | None) -> dict[str, Any]:
    """``["lr:1e-3", "policy_kwargs:{embed_dim: 64}"]`` → dict; values parsed as YAML."""
    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, value = item.partition(":")
        if not sep or not key:
            raise ValueError(f"override {item!r} must look like key:value")
        out[key.strip()] = yaml.safe_load(value)
    return out


def split_config(algo_cls: type, config: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """Split a config entry into meta keys and constructor keyword arguments, rejecting unknown keys.

    :return: ``(meta, algo_kwargs)``
    """
    params = inspect.signature(algo_cls.__init__).parameters
    allowed = {p for p in params if p not in ("self", "policy", "env") and not p.startswith("_")}
    meta = {k: v for k, v in config.items() if k in META_KEYS}
    kwargs = {k: v for k, v in config.items() if k not in META_KEYS}
    unknown = sorted(set(kwargs) - allowed)
    if unknown:
        raise ValueError(
            f"unknown hyper-parameter(s) {unknown} for {algo_cls.__name__}; known: {sorted(allowed | set(META_KEYS))}"
        )
    return meta, _resolve_classes(kwargs)


def build_model(
    algo: str,
    config: Mapping[str, Any],
    env_kwargs: Mapping[str, Any] | None = None,
    seed: int | None = None,
    device: str = "auto",
    tensorboard_log: str | None = None,
    verbose: int = 0,
) -> tuple[Any, int]:
    """Build the model of a config entry on the batched ``CoverageRoutingVecEnv``.

    :param algo: ``"reinforce"``, ``"imitation"``, ``"ppo_mask"`` or a dotted algorithm class path
    :param config: the entry (after overrides)
    :param env_kwargs: keyword arguments of the env (merged over the entry's ``env_kwargs``)
    :return: ``(model, n_timesteps)``
    """
    from envs.vec_env import CoverageRoutingVecEnv
    from rf_sb3.policy.routeformer_policy import RouteFormerPolicy

    algo_cls = algorithm_class(algo)
    meta, kwargs = split_config(algo_cls, config)
    env_kw = {**dict(meta.get("env_kwargs") or {}), **dict(env_kwargs or {})}
    n_envs = int(meta.get("n_envs", 1))
    rollouts = 1
    if algo_cls.__name__ == "REINFORCE" and kwargs.get("baseline") == "shared":
        rollouts = int((kwargs.get("baseline_kwargs") or {}).get("n_rollouts", 8))
    env = CoverageRoutingVecEnv(n_envs * rollouts, seed=seed, **env_kw)
    policy = meta.get("policy", "RouteFormerPolicy")
    if policy == "RouteFormerPolicy":
        policy = RouteFormerPolicy
    elif isinstance(policy, str) and "." in policy:
        policy = resolve_dotted(policy)
    model = algo_cls(
        policy, env, seed=seed, device=device, tensorboard_log=tensorboard_log, verbose=verbose, **kwargs
    )
    return model, int(float(meta.get("n_timesteps", 0)))
