"""Loading a model zip: a shipped model by name, a weights-only zip, or a trained SB3 checkpoint.

:func:`load_model` tells the file's kind from its ``data`` JSON alone
(:mod:`rf_sb3.models.file_format`) before any SB3 loading: a weights-only zip is read as data
(:mod:`rf_sb3.models.weights`), a checkpoint is unpickled by its algorithm only when trusted
(:mod:`rf_sb3.models.checkpoints`). :func:`with_max_areas` gives a loaded model a policy for larger
missions with the same weights.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from rf_sb3.models.checkpoints import load_checkpoint
from rf_sb3.models.registry import DEFAULT_MODEL, MODELS_DIR, resolve

#: the default shipped model's weights (``rf_sb3.models``; ``pyproject.toml`` packages ``rf_sb3/models/*.zip``)
SHIPPED_MODEL = MODELS_DIR / f"{DEFAULT_MODEL}.zip"


def load_model(
    path: str | os.PathLike | None = None,
    algo: str | None = None,
    device: str = "cpu",
    max_areas: int | None = None,
    trusted: bool = False,
) -> Any:
    """Load a model: a shipped one by name, a weights-only zip, or a trained SB3 model zip.

    A weights-only zip (format 2, :mod:`rf_sb3.models.file_format`) is pure data: it is read and
    checked without unpickling anything. A training checkpoint (and a weights-only zip of format
    1) is loaded by SB3, which **unpickles** objects stored in it (code can run): only with
    ``trusted=True``. The file's kind is told from its ``data`` JSON alone, before any SB3 loading.

    :param path: a ``.zip`` (``MaskablePPO`` / ``REINFORCE`` / ``Imitation`` checkpoint, or a
        weights-only zip of ``rf_sb3.models.weights``), a shipped model's name
        (``rf_sb3.models.shipped_names()``), or ``None``: the default shipped model
    :param algo: ``"maskable_ppo"``, ``"reinforce"`` or ``"imitation"`` for a checkpoint; ``None``: detected
    :param device: torch device
    :param max_areas: serve missions of up to this many areas (``N``) instead of the size the model
        was trained with: the policy is rebuilt for ``N`` with the same weights (no parameter of a
        ``RouteFormerPolicy`` depends on ``N``; see :func:`with_max_areas`). ``None``: as trained
    :param trusted: load a checkpoint or a format-1 zip (SB3 unpickles it): a file you trained or
        otherwise trust. Without it such a file raises ``UntrustedCheckpointError`` saying how to
        export a weights-only copy (``rf-sb3 model export``)
    :return: the SB3 algorithm, or a ``WeightsOnlyModel`` (its ``env_kwargs`` are the env
        keyword arguments the model needs)
    :raises ModelNotFoundError: for a missing file or a name with no shipped weights (naming it
        and the shipped names)
    :raises ValueError: for a ``max_areas`` that is not a positive integer, a model whose
        policy is not a ``RouteFormerPolicy``, a malformed weights-only zip (``ModelFileError``) or
        an untrusted checkpoint (``UntrustedCheckpointError``)
    """
    from rf_sb3.models.file_format import read_data, untrusted_error, zip_kind

    if max_areas is not None:
        check_max_areas(max_areas)
    path = resolve(path)
    kind = zip_kind(read_data(path))
    if kind == "weights":
        from rf_sb3.models.weights import load_weights

        model = load_weights(path, device=device)
    elif not trusted:
        raise untrusted_error(path, kind)
    elif kind == "legacy_weights":
        from rf_sb3.models.weights import load_trusted_legacy_weights

        model = load_trusted_legacy_weights(path, device=device)
    else:
        model = load_checkpoint(path, algo, device=device)
    return model if max_areas is None else with_max_areas(model, int(max_areas))


def check_max_areas(max_areas: object) -> None:
    """Raise ``ValueError`` unless ``max_areas`` is a positive integer."""
    if isinstance(max_areas, bool) or not isinstance(max_areas, (int, np.integer)) or max_areas < 1:
        raise ValueError(f"max_areas must be a positive integer, got {max_areas!r}")


def with_max_areas(model: Any, max_areas: int) -> Any:
    """Give a loaded model a policy for missions of up to ``max_areas`` areas, same weights.

    The model's ``policy``, ``observation_space`` and ``action_space`` are replaced in place (the
    model is for planning afterwards: an SB3 algorithm's rollout buffer keeps the trained size).

    :param model: an SB3 algorithm or a ``WeightsOnlyModel`` with a ``RouteFormerPolicy``
    :param max_areas: ``N`` of the rebuilt policy
    :return: ``model``
    :raises ValueError: for a bad ``max_areas`` or a policy of another class
    """
    from rf_sb3.policy import RouteFormerPolicy

    check_max_areas(max_areas)
    policy = getattr(model, "policy", None)
    if not isinstance(policy, RouteFormerPolicy):
        raise ValueError(
            f"max_areas= rebuilds a RouteFormerPolicy; this model's policy is {type(policy).__name__}"
        )
    if int(policy.observation_space["area_mask"].shape[0]) == max_areas:
        return model
    k = int(policy.observation_space["corners"].shape[1])
    new = policy.with_max_areas(int(max_areas))
    if int(new.observation_space["corners"].shape[1]) != k:
        raise ValueError(
            f"max_areas= cannot rebuild a policy for {k}-corner areas (only the default corners)"
        )
    model.policy = new
    model.observation_space = new.observation_space
    model.action_space = new.action_space
    return model


def planning_env_kwargs(model: Any) -> dict:
    """The env keyword arguments a loaded model plans with: a weights-only model's ``env_kwargs``,
    else the episode options a ``REINFORCE`` / ``Imitation`` checkpoint saved (``episode_kwargs``),
    else none (a ``MaskablePPO`` checkpoint does not know its env).

    :param model: what :func:`load_model` returned
    """
    from rf_sb3.models.weights import WeightsOnlyModel

    if isinstance(model, WeightsOnlyModel):
        return dict(model.env_kwargs)
    return dict(getattr(model, "episode_kwargs", None) or {})


__all__ = [
    "SHIPPED_MODEL",
    "check_max_areas",
    "load_model",
    "planning_env_kwargs",
    "with_max_areas",
]
