"""Weights-only model zips: a policy's state dict and what rebuilds the policy, nothing else.

The file is an SB3 zip (``stable_baselines3.common.save_util.save_to_zip_file``) holding:

* ``data``: the observation and action spaces (as SB3 stores them), the policy class name, its
  keyword arguments and the :class:`~rf_sb3.models.registry.ModelInfo` under ``"rf_sb3_model"``;
* ``policy.pth``: ``policy.state_dict()`` (tensors only, read back with ``weights_only=True``).

No optimizer state, no baseline, no replay of the training run: a few hundred kB for the default
policy. :class:`WeightsOnlyModel` is what loading gives: the policy with the ``predict`` /
``observation_space`` / ``action_space`` / ``policy`` attributes the planner uses from an SB3
algorithm.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Any

import numpy as np

from rf_sb3.models.registry import METADATA_KEY, ModelInfo, read_info

#: the largest weights-only zip :func:`save_weights` writes (the issue's limit)
MAX_BYTES = 5 * 1024 * 1024
#: policy classes a weights-only zip may name (no import of arbitrary names from a file)
POLICY_CLASSES = ("RouteFormerPolicy",)
#: env keyword arguments the planner sets per mission (not storable in ``ModelInfo.env_kwargs``)
PLANNER_ENV_KWARGS = ("n_areas", "max_areas", "action_mode", "mode", "sweep_width", "invalid_action")
#: policy keyword arguments that only matter for training (dropped on export)
TRAINING_ONLY_KWARGS = ("optimizer_class", "optimizer_kwargs")


def _policy_class(name: str) -> type:
    if name not in POLICY_CLASSES:
        raise ValueError(
            f"unsupported policy class {name!r} in a model zip; supported: {list(POLICY_CLASSES)}"
        )
    from rf_sb3.policy import RouteFormerPolicy

    return RouteFormerPolicy


def _constant_lr(_: float) -> float:
    return 0.0


class WeightsOnlyModel:
    """A policy rebuilt from a weights-only zip, with the inference face of an SB3 algorithm.

    :param policy: the policy (eval mode)
    :param info: its metadata
    """

    def __init__(self, policy: Any, info: ModelInfo) -> None:
        self.policy = policy
        self.info = info
        self.observation_space = policy.observation_space
        self.action_space = policy.action_space
        self.device = policy.device
        #: env keyword arguments the planner uses with this model
        self.env_kwargs = dict(info.env_kwargs)

    def predict(
        self,
        observation: dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
        action_masks: np.ndarray | None = None,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """The policy's action for a batch of observations, as ``MaskablePPO.predict``.

        :param observation: the Dict observation, ``(B, ...)`` per key
        :param deterministic: greedy (``True``) or sampled actions
        :param action_masks: ``(B, sum(nvec))`` masks, or ``None`` (the observation's own)
        :return: ``(B, 3)`` actions and ``None``
        """
        return self.policy.predict(
            observation, state, episode_start, deterministic, action_masks=action_masks
        )


def file_sha256(path: str | os.PathLike) -> str:
    """Hex sha256 of a file."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def save_weights(model: Any, path: str | os.PathLike, info: ModelInfo) -> Path:
    """Write ``model``'s policy as a weights-only zip (atomically; nothing is left on error).

    :param model: an SB3 algorithm (``REINFORCE``, ``MaskablePPO``) or a :class:`WeightsOnlyModel`
        whose policy is a ``RouteFormerPolicy``
    :param path: destination ``.zip``
    :param info: the metadata to store (its ``policy_kwargs`` is filled from the policy)
    :raises ValueError: for another policy class, kwargs that are not JSON, a file over
        :data:`MAX_BYTES`, or weights that do not load back into a rebuilt policy
    """
    from stable_baselines3.common.save_util import save_to_zip_file

    from rf_sb3.io.atomic import atomic_path
    from rf_sb3.policy.legacy_names import translate_policy_kwargs

    path = Path(path)
    if path.suffix != ".zip":
        raise ValueError(f"{path}: a model file must end in .zip")
    policy = model.policy
    cls_name = type(policy).__name__
    _policy_class(cls_name)  # raises for an unsupported class
    kwargs = dict(getattr(model, "policy_kwargs", None) or {})
    if isinstance(model, WeightsOnlyModel):
        kwargs = dict(model.info.policy_kwargs)
    kwargs = {k: v for k, v in translate_policy_kwargs(kwargs).items() if k not in TRAINING_ONLY_KWARGS}
    clash = sorted(set(info.env_kwargs) & set(PLANNER_ENV_KWARGS))
    if clash:
        raise ValueError(
            f"model metadata env_kwargs {clash} are set by the planner per mission; keep only what the "
            "policy needs beyond them (e.g. fixed_heads) and record the training env in train_env_kwargs"
        )
    meta = ModelInfo.from_dict({**info.to_dict(), "policy_kwargs": kwargs}).to_dict()
    data = {
        "observation_space": policy.observation_space,
        "action_space": policy.action_space,
        "policy_class": cls_name,
        "policy_kwargs": kwargs,
        METADATA_KEY: meta,
    }
    state = {k: v.detach().cpu() for k, v in policy.state_dict().items()}
    with atomic_path(path) as tmp:
        save_to_zip_file(tmp, data=data, params={"policy": state})
        size = tmp.stat().st_size
        if size > MAX_BYTES:
            raise ValueError(
                f"{path}: the weights-only zip would be {size / 2**20:.1f} MiB, over the "
                f"{MAX_BYTES / 2**20:.0f} MiB limit; ship a smaller policy"
            )
        check = load_weights(tmp, device="cpu")  # the file must rebuild the same weights
        for k, v in check.policy.state_dict().items():
            if not np.array_equal(v.numpy(), state[k].numpy()):
                raise ValueError(f"{path}: weight {k!r} did not round-trip")
    return path


def load_weights(path: str | os.PathLike, device: str = "cpu") -> WeightsOnlyModel:
    """Rebuild the policy of a weights-only zip.

    :param path: the zip (see :func:`save_weights`)
    :param device: torch device (``"cpu"``, ``"cuda"``, ``"auto"``: CUDA when present)
    :raises ValueError: for a zip that is not a weights-only model or whose weights do not fit
    """
    from stable_baselines3.common.save_util import load_from_zip_file
    from stable_baselines3.common.utils import get_device

    from rf_sb3.policy.legacy_names import translate_policy_kwargs

    info = read_info(path)
    if info is None:
        raise ValueError(f"{path}: not a weights-only model zip (no {METADATA_KEY!r} metadata)")
    data, params, _ = load_from_zip_file(path, device="cpu")
    if data is None or "policy" not in params:
        raise ValueError(f"{path}: model zip lacks its data or its policy weights")
    for key in ("observation_space", "action_space", "policy_class"):
        if key not in data:
            raise ValueError(f"{path}: model zip lacks {key!r}")
    cls = _policy_class(data["policy_class"])
    kwargs = translate_policy_kwargs(data.get("policy_kwargs"))  # saved before a rename: silently
    policy = cls(data["observation_space"], data["action_space"], _constant_lr, **kwargs)
    try:
        policy.load_state_dict(params["policy"], strict=True)
    except RuntimeError as exc:
        raise ValueError(f"{path}: weights do not fit the policy its metadata describes: {exc}") from exc
    policy = policy.to(get_device(device))
    policy.set_training_mode(False)
    return WeightsOnlyModel(policy, info)


def export_checkpoint(
    checkpoint: str | os.PathLike,
    out: str | os.PathLike,
    info: ModelInfo,
    algo: str | None = None,
) -> Path:
    """Turn a training checkpoint (a full SB3 zip) into a weights-only zip.

    :param checkpoint: the checkpoint (``model.save`` of ``REINFORCE`` or ``MaskablePPO``)
    :param out: destination ``.zip``
    :param info: metadata (``algo`` and ``source`` are filled in when empty; a checkpoint trained
        with solved heads adds its ``solved_heads`` to ``env_kwargs`` unless they are given there)
    :param algo: the checkpoint's algorithm (default: detected)
    """
    from rf_sb3.policy_backend import detect_algo, load_model

    checkpoint = Path(checkpoint)
    algo = algo or detect_algo(checkpoint)
    model = load_model(checkpoint, algo=algo, device="cpu")
    meta = info.to_dict()
    meta["algo"] = meta["algo"] or algo
    meta["source"] = meta["source"] or {"checkpoint": checkpoint.name, "sha256": file_sha256(checkpoint)}
    solved = (getattr(model, "episode_kwargs", None) or {}).get("solved_heads")
    if solved and "solved_heads" not in meta["env_kwargs"]:  # the planner must solve them too
        meta["env_kwargs"] = {**meta["env_kwargs"], "solved_heads": list(solved)}
    return save_weights(model, out, ModelInfo.from_dict(meta))
