"""Weights-only model zips: a policy's state dict and what rebuilds the policy, as pure data.

The format is :mod:`rf_sb3.models.file_format` (format 2): a zip of a ``data`` JSON (the
observation and action spaces as plain JSON, the policy class name, its keyword arguments and the
:class:`~rf_sb3.models.registry.ModelInfo` under ``"rf_sb3_model"``) and ``policy.pth``
(``policy.state_dict()``, read back with ``weights_only=True``). Loading one never calls pickle,
cloudpickle or ``eval`` on anything from the file: every field is parsed and checked first
(:func:`~rf_sb3.models.file_format.read_weights_zip`), the weights' names and shapes are compared
with a policy built on torch's ``meta`` device, and only then is the policy built.

No optimizer state, no baseline, no replay of the training run: a few hundred kB for the default
policy. :class:`WeightsOnlyModel` is what loading gives: the policy with the ``predict`` /
``observation_space`` / ``action_space`` / ``policy`` attributes the planner uses from an SB3
algorithm. Full SB3 checkpoints (and the format-1 weights-only zips, whose spaces SB3 pickled)
load only when trusted explicitly (``docs/security.md``).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Any

import numpy as np

from rf_sb3.models.file_format import (
    PLANNER_ENV_KWARGS,
    POLICY_CLASSES,
    ModelFileError,
    WeightsFile,
    one_line,
    read_data,
    read_weights_zip,
    untrusted_error,
    write_weights_zip,
    zip_kind,
)
from rf_sb3.models.registry import METADATA_KEY, ModelInfo

#: the largest weights-only zip :func:`save_weights` writes (the issue's limit)
MAX_BYTES = 5 * 1024 * 1024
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
    from rf_sb3.io.atomic import atomic_path

    path = Path(path)
    if path.suffix != ".zip":
        raise ValueError(f"{path}: a model file must end in .zip")
    policy = model.policy
    cls_name = type(policy).__name__
    _policy_class(cls_name)  # raises for an unsupported class
    kwargs = dict(getattr(model, "policy_kwargs", None) or {})
    if isinstance(model, WeightsOnlyModel):
        kwargs = dict(model.info.policy_kwargs)
    kwargs = {k: v for k, v in kwargs.items() if k not in TRAINING_ONLY_KWARGS}
    clash = sorted(set(info.env_kwargs) & set(PLANNER_ENV_KWARGS))
    if clash:
        raise ValueError(
            f"model metadata env_kwargs {clash} are set by the planner per mission; keep only what the "
            "policy needs beyond them (e.g. fixed_heads) and record the training env in train_env_kwargs"
        )
    meta = ModelInfo.from_dict({**info.to_dict(), "policy_kwargs": kwargs})
    meta.to_dict()  # raises naming a field that is not JSON
    state = {k: v.detach().cpu() for k, v in policy.state_dict().items()}
    with atomic_path(path) as tmp:
        write_weights_zip(
            tmp, policy.observation_space, policy.action_space, cls_name, meta.policy_kwargs, meta, state
        )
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


def build_policy(contents: WeightsFile, where: str, device: str = "cpu") -> Any:
    """The policy of a checked weights-only file (:func:`~rf_sb3.models.file_format.read_weights_zip`).

    The policy is first built on torch's ``meta`` device (nothing allocated) and its weights'
    names and shapes compared with the file's; only a file that fits gets a real policy.

    :param contents: the checked file
    :param where: how errors name the file
    :param device: torch device
    :raises ModelFileError: for keyword arguments the policy refuses, or weights that do not fit
    """
    import torch as th
    from stable_baselines3.common.utils import get_device

    cls = _policy_class(contents.policy_class)
    kwargs = dict(contents.policy_kwargs)
    obs, act = contents.observation_space, contents.action_space
    try:
        with th.device("meta"):
            skeleton = cls(obs, act, _constant_lr, **kwargs)
    except Exception as exc:  # anything the constructor refuses: the file describes no policy
        raise ModelFileError(
            f"{where}: its spaces and policy_kwargs do not build a policy ({one_line(exc)})"
        ) from exc
    want = {k: tuple(v.shape) for k, v in skeleton.state_dict().items()}
    del skeleton
    got = {k: tuple(v.shape) for k, v in contents.state.items()}
    missing, unexpected = sorted(set(want) - set(got)), sorted(set(got) - set(want))
    shapes = sorted(k for k in set(want) & set(got) if want[k] != got[k])
    if missing or unexpected or shapes:
        detail = [f"missing {missing[:3]}"] if missing else []
        detail += [f"unexpected {unexpected[:3]}"] if unexpected else []
        detail += [f"{k} {got[k]} where the policy has {want[k]}" for k in shapes[:3]]
        raise ModelFileError(
            f"{where}: the weights do not fit the policy its data describes: {'; '.join(detail)}"
        )
    policy = cls(obs, act, _constant_lr, **kwargs)
    try:
        policy.load_state_dict(contents.state, strict=True)
    except RuntimeError as exc:  # dtypes: checked by read_weights_zip, so not expected
        raise ModelFileError(f"{where}: weights do not fit the policy ({one_line(exc)})") from exc
    policy = policy.to(get_device(device))
    policy.set_training_mode(False)
    return policy


def load_weights(path: str | os.PathLike, device: str = "cpu") -> WeightsOnlyModel:
    """Rebuild the policy of a weights-only zip: pure data, nothing from the file is executed.

    :param path: the zip (see :func:`save_weights`)
    :param device: torch device (``"cpu"``, ``"cuda"``, ``"auto"``: CUDA when present)
    :raises ModelFileError: (a ``ValueError``) one line naming the problem: not a weights-only zip
        of format 2 (a format-1 zip or a checkpoint: :class:`UntrustedCheckpointError`), a
        ``:serialized:`` entry, an unknown key, a wrong type, an oversized member, a corrupt zip,
        weights that do not fit the policy the file describes
    """
    path = Path(path)
    data = read_data(path)
    if data is None:
        raise ModelFileError(f"{path}: not a model zip (no 'data' member)")
    kind = zip_kind(data)
    if kind != "weights":
        raise untrusted_error(path, kind)
    contents = read_weights_zip(path)
    return WeightsOnlyModel(build_policy(contents, str(path), device), contents.info)


def load_trusted_legacy_weights(path: str | os.PathLike, device: str = "cpu") -> WeightsOnlyModel:
    """Load a weights-only zip of format 1 (spaces pickled by SB3): **unpickles** its ``data``.

    Only for files you trust (your own exports before format 2): re-export them with
    ``rf-sb3 model export OLD.zip NEW.zip --trust-checkpoint``.

    :param path: the zip
    :param device: torch device
    :raises ValueError: for a zip that is not a format-1 weights-only zip
    """
    from stable_baselines3.common.save_util import load_from_zip_file

    from rf_sb3.models.file_format import check_info, check_policy_kwargs

    path = Path(path)
    data_json = read_data(path)
    if zip_kind(data_json) != "legacy_weights":
        raise ValueError(f"{path}: not a weights-only zip of format 1")
    info = check_info(data_json[METADATA_KEY])
    data, params, _ = load_from_zip_file(path, device="cpu")  # unpickles: trusted by the caller
    if data is None or "policy" not in params:
        raise ValueError(f"{path}: model zip lacks its data or its policy weights")
    for key in ("observation_space", "action_space", "policy_class"):
        if key not in data:
            raise ValueError(f"{path}: model zip lacks {key!r}")
    contents = WeightsFile(
        data["observation_space"],
        data["action_space"],
        data["policy_class"],
        check_policy_kwargs(data.get("policy_kwargs") or {}),
        info,
        dict(params["policy"]),
    )
    return WeightsOnlyModel(build_policy(contents, str(path), device), info)


def export_checkpoint(
    checkpoint: str | os.PathLike,
    out: str | os.PathLike,
    info: ModelInfo | None = None,
    algo: str | None = None,
    *,
    trusted: bool = False,
) -> Path:
    """Turn a model zip into a weights-only zip of format 2: a training checkpoint (a full SB3
    zip), a weights-only zip of format 1, or one of format 2 (written again).

    :param checkpoint: the zip (``model.save`` of ``REINFORCE``, ``MaskablePPO`` or ``Imitation``,
        or a weights-only zip)
    :param out: destination ``.zip``
    :param info: metadata (``algo`` and ``source`` are filled in when empty; a checkpoint trained
        with solved heads adds its ``solved_heads`` to ``env_kwargs`` unless they are given there);
        ``None``: a weights-only zip's own metadata, else ``ModelInfo(name=<out's stem>)``
    :param algo: the checkpoint's algorithm (default: detected)
    :param trusted: a checkpoint or a format-1 zip is unpickled to read it: only with ``True``
        (a file you trained or otherwise trust)
    :raises UntrustedCheckpointError: for a checkpoint or a format-1 zip without ``trusted``
    """
    from rf_sb3.models.checkpoints import detect_algo, load_checkpoint

    checkpoint = Path(checkpoint)
    kind = zip_kind(read_data(checkpoint))
    if kind != "weights" and not trusted:
        raise untrusted_error(checkpoint, kind)
    if kind == "checkpoint":
        algo = algo or detect_algo(checkpoint)
        model = load_checkpoint(checkpoint, algo, device="cpu")  # trusted: checked above
    else:
        loader = load_weights if kind == "weights" else load_trusted_legacy_weights
        model = loader(checkpoint, device="cpu")
        algo = algo or model.info.algo
    if info is None:
        info = model.info if isinstance(model, WeightsOnlyModel) else ModelInfo(name=Path(out).stem)
    meta = info.to_dict()
    meta["algo"] = meta["algo"] or algo
    meta["source"] = meta["source"] or {"checkpoint": checkpoint.name, "sha256": file_sha256(checkpoint)}
    solved = (getattr(model, "episode_kwargs", None) or {}).get("solved_heads")
    if solved and "solved_heads" not in meta["env_kwargs"]:  # the planner must solve them too
        meta["env_kwargs"] = {**meta["env_kwargs"], "solved_heads": list(solved)}
    return save_weights(model, out, ModelInfo.from_dict(meta))
