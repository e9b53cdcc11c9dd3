"""rl-zoo style training configurations: load a YAML entry, validate every key, build the model.

No ``eval``: values are YAML scalars, lists and dicts; a string value of a key ending in
``_class`` (e.g. ``optimizer_class: torch.optim.AdamW``) is resolved as a dotted import path, and
rl-zoo's schedule strings are read for the keys in :data:`SCHEDULE_KEYS`: ``learning_rate:
lin_3e-4`` decays linearly from ``3e-4`` to 0 over the run (SB3's progress, ``n_timesteps``).

One merge rule for every override (``rf-sb3 train --params``, ``rf-sb3 tune --params``, the
tuner's sampled values): :func:`deep_merge` — nested mappings merge key by key, any other value
replaces. ``--params "policy_kwargs:{embed_dim: 64}"`` changes ``embed_dim`` and keeps the
config's other ``policy_kwargs``; ``policy_kwargs.embed_dim:64`` says the same.
"""

from __future__ import annotations

import importlib
import importlib.resources
import inspect
import re
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from envs import ENV_ID

ALGORITHMS: dict[str, str] = {
    "reinforce": "rf_sb3.algos.reinforce.REINFORCE",
    "imitation": "rf_sb3.algos.imitation.Imitation",
    "ppo_mask": "sb3_contrib.MaskablePPO",
}
#: keys of a config entry that are not constructor arguments of the algorithm
META_KEYS: tuple[str, ...] = ("n_envs", "n_timesteps", "policy", "env_kwargs")
#: keys whose value may be an rl-zoo schedule string ``lin_<float>`` (linear decay to 0 over the run)
SCHEDULE_KEYS: tuple[str, ...] = ("learning_rate", "clip_range", "clip_range_vf")
_SCHEDULE = re.compile(r"^lin_(.*)$")
#: folder of the default configs, ``zoo_configs/<algo>.yml``: package data, so it is there after a
#: regular (wheel) install as well as in a source checkout
DEFAULT_CONFIGS = Path(str(importlib.resources.files("zoo_configs")))


class ConfigLoader(yaml.SafeLoader):
    """PyYAML's safe loader with YAML 1.2's exponent rule: ``1e-5``, ``3E+4`` and ``1.5e5`` are floats.

    Plain ``yaml.safe_load`` follows YAML 1.1, where an exponent needs a dot and a sign
    (``1.0e-5``), so ``--params learning_rate:1e-5`` used to arrive as the string ``'1e-5'``. The
    one resolver added here covers exactly the exponent forms YAML 1.1 misses; every other scalar
    resolves as before.
    """


ConfigLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."),
)


def load_yaml(text: Any) -> Any:
    """Parse YAML text (or a stream) with :class:`ConfigLoader`."""
    return yaml.load(text, Loader=ConfigLoader)  # a SafeLoader subclass: no arbitrary objects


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


def _resolve_schedules(kwargs: dict[str, Any]) -> dict[str, Any]:
    """``kwargs`` with rl-zoo's ``lin_<float>`` strings of :data:`SCHEDULE_KEYS` as SB3 linear schedules.

    :raises ValueError: naming the key and the value for any other string, or ``lin_`` not followed
        by a positive number
    """
    from stable_baselines3.common.utils import LinearSchedule

    out = dict(kwargs)
    for key in SCHEDULE_KEYS:
        value = out.get(key)
        if not isinstance(value, str):
            continue
        match = _SCHEDULE.match(value)
        try:
            start = float(match.group(1)) if match else float("nan")
        except ValueError:
            start = float("nan")
        if not np.isfinite(start) or start <= 0:
            raise ValueError(
                f"{key}: {value!r} is not a schedule; write lin_<positive number>, e.g. lin_3e-4"
            )
        out[key] = LinearSchedule(start, 0.0, 1.0)
    return out


def default_config_path(algo: str) -> Path:
    """The shipped default config of an algorithm name, ``zoo_configs/<algo>.yml``.

    :raises ValueError: naming the algorithm and the file when no default config ships for it
    """
    path = DEFAULT_CONFIGS / f"{algo}.yml"
    if not path.is_file():
        shipped = sorted(p.stem for p in DEFAULT_CONFIGS.glob("*.yml"))
        raise ValueError(
            f"no default config for algorithm {algo!r} ({path} does not exist; shipped: {shipped}); "
            "pass one with --conf"
        )
    return path


def load_config(path: str | Path | None, env_id: str = ENV_ID, algo: str | None = None) -> dict[str, Any]:
    """Read one env id's entry of an rl-zoo style YAML file.

    :param path: the YAML file; ``None``: the shipped default of ``algo``
    :param env_id: the entry to read
    :param algo: the algorithm the config is for (named in errors)
    :raises ValueError: missing, unreadable or malformed file, missing entry, or an entry that is not a
        mapping; the message names the file and the algorithm
    """
    if path is None:
        if algo is None:
            raise ValueError("load_config needs a path or an algorithm name")
        path = default_config_path(algo)
    path = Path(path)
    what = f"config file {path}" + (f" (algorithm {algo!r})" if algo else "")
    if not path.is_file():
        raise ValueError(f"{what} does not exist or is not a file")
    try:
        with path.open(encoding="utf-8") as f:
            data = load_yaml(f)
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise ValueError(f"{what} cannot be read: {exc}") from exc
    if not isinstance(data, Mapping) or env_id not in data:
        raise ValueError(f"{what}: no entry for env id {env_id!r}")
    entry = data[env_id]
    if not isinstance(entry, Mapping):
        raise ValueError(f"{what}: entry {env_id!r} must be a mapping of hyper-parameters")
    return dict(entry)


def deep_merge(base: Mapping[str, Any], update: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with ``update`` merged in; nested mappings merge key by key, other values replace.

    :param base: the starting mapping (not modified)
    :param update: the values that win
    """
    out: dict[str, Any] = {k: (dict(v) if isinstance(v, Mapping) else v) for k, v in base.items()}
    for key, value in update.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = deep_merge(out[key], value)
        elif isinstance(value, Mapping):
            out[key] = deep_merge({}, value)
        else:
            out[key] = value
    return out


def parse_overrides(items: list[str] | None) -> dict[str, Any]:
    """``["learning_rate:1e-3", "policy_kwargs:{embed_dim: 64}", "baseline_kwargs.alpha:0.1"]`` → dict.

    Values are parsed as YAML. A dotted key ``a.b:v`` means ``a:{b: v}``; items are merged in
    order with :func:`deep_merge`, so ``policy_kwargs.n_attention_heads:4 policy_kwargs.embed_dim:64``
    sets both.

    :raises ValueError: naming an item that is not ``key:value``
    """
    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, value = item.partition(":")
        key = key.strip()
        if not sep or not key or any(not part for part in key.split(".")):
            raise ValueError(f"override {item!r} must look like key:value (or a.b:value)")
        try:
            parsed = load_yaml(value)
        except yaml.YAMLError as exc:
            raise ValueError(f"override {item!r}: value is not valid YAML ({exc})") from exc
        for part in reversed(key.split(".")[1:]):
            parsed = {part: parsed}
        out = deep_merge(out, {key.split(".")[0]: parsed})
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
    return meta, _resolve_schedules(_resolve_classes(kwargs))


def _legacy_masks(path: Path, env: Any) -> bool:
    """Whether ``path`` was saved before the mask keys became ``MultiBinary``: every key the same
    except 0/1 ``int8`` boxes where the env now has ``MultiBinary`` of the same shape. Such a
    checkpoint loads onto today's env unchanged (same values, same dtype)."""
    from gymnasium import spaces
    from stable_baselines3.common.save_util import load_from_zip_file

    try:
        data, _, _ = load_from_zip_file(path, load_data=True, device="cpu")
    except Exception:  # unreadable: the load below says why
        return False
    saved, now = (data or {}).get("observation_space"), env.observation_space
    if not isinstance(saved, spaces.Dict) or not isinstance(now, spaces.Dict) or saved.keys() != now.keys():
        return False
    upgraded = False
    for key, new in now.spaces.items():
        old = saved[key]
        if old == new:
            continue
        if not (isinstance(new, spaces.MultiBinary) and isinstance(old, spaces.Box)):
            return False
        if old.shape != new.shape or old.dtype != np.int8 or old.low.min() != 0 or old.high.max() != 1:
            return False
        upgraded = True
    return upgraded


def _space_shapes(space) -> dict[str, tuple]:
    from gymnasium import spaces

    if isinstance(space, spaces.Dict):
        return {k: tuple(v.shape or ()) for k, v in space.spaces.items()}
    return {"": tuple(space.shape or ())}


def load_problem(path: Path, env, exc: Exception, max_keys: int = 3) -> str:
    """Why ``path`` does not load for ``env``, in one short line (SB3's own messages dump both
    observation spaces, kilobytes long, or name a parameter: ``Key baseline.policy is an invalid
    object name``).

    :param path: the model or checkpoint zip (already trusted: it was being loaded)
    :param env: the env it was loaded for
    :param exc: the error SB3 raised
    :param max_keys: the most differing observation keys named
    """
    text = str(exc).strip()
    first = text.splitlines()[0] if text else type(exc).__name__
    if first.startswith(("Observation spaces do not match", "Action spaces do not match")):
        which = "observation" if first.startswith("Observation") else "action"
        try:
            from stable_baselines3.common.save_util import load_from_zip_file

            data, _, _ = load_from_zip_file(path, device="cpu", load_data=True, print_system_info=False)
            saved = _space_shapes(data[f"{which}_space"])
        except Exception:  # unreadable: fall back to the short form
            saved = None
        here = _space_shapes(getattr(env, f"{which}_space"))
        if saved is not None:
            diffs = [
                f"{k or which} {saved.get(k, 'absent')} there, {here.get(k, 'absent')} here"
                for k in [*saved, *(k for k in here if k not in saved)]
                if saved.get(k) != here.get(k)
            ]
            more = f" and {len(diffs) - max_keys} more" if len(diffs) > max_keys else ""
            return (
                f"its {which} space differs from this env's: {'; '.join(diffs[:max_keys])}{more}; "
                "it was trained with other env kwargs (n_areas, max_areas, action_mode, heads?)"
            )
        return f"its {which} space differs from this env's (other env kwargs?)"
    if "is an invalid object name" in first:
        try:
            with zipfile.ZipFile(path) as zf:
                names = zf.namelist()
        except (OSError, zipfile.BadZipFile):
            names = []
        saver = " (REINFORCE: it holds a baseline policy)" if "baseline.policy.pth" in names else ""
        key = first.removeprefix("Key ").split(" is an invalid object name")[0]
        return f"it holds parameters {key!r} this algorithm does not have: saved by another algorithm{saver}; pass the --algo that saved it"
    return f"{type(exc).__name__}: {first[:300]}{'...' if len(first) > 300 else ''}"


def build_model(
    algo: str,
    config: Mapping[str, Any],
    env_kwargs: Mapping[str, Any] | None = None,
    seed: int | None = None,
    device: str = "auto",
    tensorboard_log: str | None = None,
    verbose: int = 0,
    load_path: str | Path | None = None,
) -> tuple[Any, int]:
    """Build the model of a config entry on the batched ``CoverageRoutingVecEnv``.

    Algorithms other than REINFORCE get the env inside a ``VecMonitor``, so SB3 logs their
    ``rollout/ep_rew_mean`` and ``rollout/ep_len_mean`` (REINFORCE records its episodes itself).

    :param algo: ``"reinforce"``, ``"imitation"``, ``"ppo_mask"`` or a dotted algorithm class path
    :param config: the entry (after overrides)
    :param env_kwargs: keyword arguments of the env (merged over the entry's ``env_kwargs``)
    :param load_path: load this saved model (a checkpoint to resume) onto the env instead of
        building a new one; its hyper-parameters come from the file
    :return: ``(model, n_timesteps)``
    """
    from stable_baselines3.common.vec_env import VecMonitor

    from envs.vec_env import CoverageRoutingVecEnv
    from rf_sb3.policy.routeformer_policy import RouteFormerPolicy

    algo_cls = algorithm_class(algo)
    meta, kwargs = split_config(algo_cls, config)
    env_kw = {**dict(meta.get("env_kwargs") or {}), **dict(env_kwargs or {})}
    # n_envs counts env rows, as in rl-zoo: REINFORCE's shared baseline plays each drawn mission as
    # n_rollouts starts x augment symmetries of them, so it draws n_envs / (n_rollouts * augment)
    n_envs = int(meta.get("n_envs", 1))
    env = CoverageRoutingVecEnv(n_envs, seed=seed, **env_kw)
    if algo_cls.__name__ != "REINFORCE":
        env = VecMonitor(env)
    n_timesteps = int(float(meta.get("n_timesteps", 0)))
    if load_path is not None:
        load_path = Path(load_path)
        if not load_path.is_file():
            raise ValueError(f"model file {load_path} does not exist")
        custom = {"observation_space": env.observation_space} if _legacy_masks(load_path, env) else None
        try:
            model = algo_cls.load(
                load_path,
                env=env,
                device=device,
                verbose=verbose,
                tensorboard_log=tensorboard_log,
                custom_objects=custom,
            )
        except (KeyError, TypeError, ValueError, RuntimeError, OSError, zipfile.BadZipFile) as exc:
            raise ValueError(
                f"cannot load {load_path} as a {algo_cls.__name__} model for this env ({load_problem(load_path, env, exc)})"
            ) from exc
        return model, n_timesteps
    policy = meta.get("policy", "RouteFormerPolicy")
    if policy == "RouteFormerPolicy":
        policy = RouteFormerPolicy
    elif isinstance(policy, str) and "." in policy:
        policy = resolve_dotted(policy)
    model = algo_cls(
        policy, env, seed=seed, device=device, tensorboard_log=tensorboard_log, verbose=verbose, **kwargs
    )
    return model, n_timesteps


def steps_per_update(model: Any) -> int:
    """Env steps one update of ``model`` takes: a REINFORCE or Imitation batch played to the end
    (rows × areas), or an on-policy rollout (``n_steps × num_envs``); 1 when unknown."""
    env = model.get_env()
    if env is None:
        return 1
    if getattr(model, "calls_update_end", False):  # REINFORCE, Imitation: one decision per area and row
        return env.num_envs * int(env.get_attr("config", indices=[0])[0].n_areas)
    n_steps = getattr(model, "n_steps", None)
    return int(n_steps) * env.num_envs if isinstance(n_steps, int) else 1
