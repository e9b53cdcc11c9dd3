"""Training checkpoints: which algorithm saved a zip, and loading it with that algorithm.

A checkpoint is a full SB3 zip (``model.save`` of ``MaskablePPO``, ``REINFORCE`` or ``Imitation``):
:func:`detect_algo` reads only its ``data`` JSON, :func:`load_checkpoint` **unpickles** it through
SB3 (callers load one only when the user trusts it: :func:`rf_sb3.models.loading.load_model`).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

#: the algorithms whose checkpoints :func:`load_checkpoint` loads
ALGOS = ("maskable_ppo", "reinforce", "imitation")


def _algo_class(name: str) -> Any:
    """The SB3 algorithm class of ``name`` (imported on first use)."""
    if name == "maskable_ppo":
        from sb3_contrib import MaskablePPO

        return MaskablePPO
    if name == "reinforce":
        from rf_sb3 import REINFORCE

        return REINFORCE
    if name == "imitation":
        from rf_sb3.algos.imitation import Imitation

        return Imitation
    raise ValueError(f"unknown algo {name!r}; choose one of {list(ALGOS)}")


def detect_algo(path: Path) -> str:
    """Which algorithm saved a model zip: ``MaskablePPO`` saves PPO's ``clip_range``, this
    project's ``REINFORCE`` its ``baseline_name``, ``Imitation`` its ``solver`` and ``rotate``.

    Only the names of the zip's ``data`` JSON are looked at (:func:`rf_sb3.models.file_format.read_data`):
    nothing is unpickled, so it is safe on any file.

    :raises ValueError: for an unreadable zip, a weights-only zip (no algorithm to load it with)
        or one saved by another algorithm
    """
    from rf_sb3.models.file_format import read_data, zip_kind

    data = read_data(path)
    if zip_kind(data) != "checkpoint":
        raise ValueError(
            f"{path}: a weights-only model zip, not a training checkpoint (no algorithm to detect)"
        )
    data = data or {}
    if "clip_range" in data:
        return "maskable_ppo"
    if "baseline_name" in data:
        return "reinforce"
    if "solver" in data and "rotate" in data:
        return "imitation"
    raise ValueError(
        f"{path}: cannot tell which algorithm saved this model (not MaskablePPO, REINFORCE or Imitation); "
        f"pass algo= one of {list(ALGOS)}"
    )


def load_checkpoint(path: str | os.PathLike, algo: str | None = None, device: str = "cpu") -> Any:
    """Load a trusted checkpoint with the algorithm that saved it (SB3 unpickles it: code can run).

    :param path: the zip
    :param algo: ``"maskable_ppo"``, ``"reinforce"`` or ``"imitation"`` (``None``: :func:`detect_algo`)
    :param device: torch device
    :return: the SB3 algorithm
    """
    path = Path(path)
    return _algo_class(algo or detect_algo(path)).load(path, device=device)


__all__ = ["ALGOS", "detect_algo", "load_checkpoint"]
