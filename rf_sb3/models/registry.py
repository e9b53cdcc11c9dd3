"""The shipped models: a name is a weights-only zip ``rf_sb3/models/<name>.zip`` with its metadata inside.

Nothing but the zips is needed: the registry is the folder's ``*.zip`` files, and each file's
:class:`ModelInfo` (regime, size, recipe, the exact command, budget, ...) is stored in the zip
itself by :func:`rf_sb3.models.weights.save_weights` (``rf-sb3 model export``).

Documented names (see ``docs/models.md``): :data:`DEFAULT_MODEL` (``"paper"``: the paper regime at
n = 20, what ``Planner.load()`` loads) and ``"dense"`` (the dense regime at n = 20).
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

#: the folder of the shipped zips (``pyproject.toml`` packages ``rf_sb3/models/*.zip``)
MODELS_DIR = Path(__file__).resolve().parent
#: the model ``Planner.load()`` loads
DEFAULT_MODEL = "paper"
#: names the documentation promises (whether or not their weights ship in this version)
DOCUMENTED_MODELS: dict[str, str] = {
    "paper": "paper regime, n = 20 (the default)",
    "dense": "dense regime, n = 20",
}
#: key of the metadata in the zip's SB3 ``data`` file
METADATA_KEY = "rf_sb3_model"


class ModelNotFoundError(FileNotFoundError, ValueError):
    """No model file where one was asked for (also a ``ValueError`` for the command line)."""


@dataclass(frozen=True)
class ModelInfo:
    """What a shipped model is and how it was made (JSON-ready; stored inside its zip).

    :param name: registry name (the zip's stem when shipped)
    :param regime: training regime (``envs.REGIMES``)
    :param n: areas per training mission
    :param algo: the training algorithm (``"reinforce"``, ``"maskable_ppo"``, ...)
    :param recipe: the recipe in words
    :param command: the exact command that trained it
    :param zoo_config: the rl-zoo YAML it was trained with (path in the repository)
    :param cpu_hours: training budget in CPU-hours (``None``: not recorded)
    :param missions: training missions played (``None``: not recorded)
    :param learning_curve: path of the learning-curve PNG in the repository (``""``: none)
    :param selection: how the checkpoint was chosen (e.g. the validation set)
    :param env_kwargs: env keyword arguments the planner must use with it (e.g. ``fixed_heads``)
    :param train_env_kwargs: the training env's keyword arguments, for the record
    :param policy_kwargs: the policy's keyword arguments (what rebuilds it)
    :param source: the checkpoint it was exported from (file name and sha256)
    :param notes: anything else worth knowing
    """

    name: str
    regime: str = "paper"
    n: int = 20
    algo: str = ""
    recipe: str = ""
    command: str = ""
    zoo_config: str = ""
    cpu_hours: float | None = None
    missions: int | None = None
    learning_curve: str = ""
    selection: str = ""
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    train_env_kwargs: dict[str, Any] = field(default_factory=dict)
    policy_kwargs: dict[str, Any] = field(default_factory=dict)
    source: dict[str, Any] = field(default_factory=dict)
    notes: str = ""

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (raises ``ValueError`` naming the field that is not JSON)."""
        out = asdict(self)
        for key, value in out.items():
            try:
                json.dumps(value)
            except (TypeError, ValueError) as exc:
                raise ValueError(f"model metadata field {key!r} is not JSON-serializable: {exc}") from exc
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ModelInfo:
        """The inverse of :meth:`to_dict`; unknown keys (a newer format) are ignored."""
        known = {f.name for f in fields(cls)}
        if "name" not in data:
            raise ValueError("model metadata has no 'name'")
        return cls(**{k: v for k, v in data.items() if k in known})


def shipped_names() -> list[str]:
    """Names of the models whose weights ship in this installation (sorted)."""
    return sorted(p.stem for p in MODELS_DIR.glob("*.zip"))


def _missing(name: str) -> ModelNotFoundError:
    shipped = shipped_names()
    listed = ", ".join(repr(s) for s in shipped) if shipped else "none"
    if name == DEFAULT_MODEL:
        head = (
            f"no shipped model exists yet: the default model {name!r} "
            f"(rf_sb3/models/{name}.zip) is not in this version (shipped: {listed})"
        )
    else:
        documented = f" ({DOCUMENTED_MODELS[name]})" if name in DOCUMENTED_MODELS else ""
        head = f"no shipped model named {name!r}{documented} in this version (shipped: {listed})"
    return ModelNotFoundError(
        f"{head}. Train one with `rf-sb3 train` and pass its .zip (Planner.load(path), CLI --model PATH), "
        "or plan with a solver: Planner(method='local_search') / CLI --method local_search"
    )


def model_path(name: str | None = None) -> Path:
    """The weights file of a shipped model.

    :param name: a registry name; ``None``: :data:`DEFAULT_MODEL`
    :raises ModelNotFoundError: naming the model and the shipped names when it does not ship
    """
    name = DEFAULT_MODEL if name is None else name
    if not name or Path(name).name != name or name.startswith("."):
        raise ModelNotFoundError(f"{name!r} is not a model name (shipped: {shipped_names() or 'none'})")
    path = MODELS_DIR / f"{name}.zip"
    if not path.is_file():
        raise _missing(name)
    return path


def looks_like_name(spec: str | os.PathLike) -> bool:
    """Whether ``spec`` is meant as a registry name rather than a file: a plain word, no folder,
    no ``.zip`` suffix, and no such file in the working directory."""
    text = os.fspath(spec)
    return Path(text).name == text and not text.endswith(".zip") and not Path(text).exists()


def resolve(spec: str | os.PathLike | None) -> Path:
    """A model file from a name, a path or ``None`` (the default shipped model).

    :raises ModelNotFoundError: naming the missing model or file
    """
    if spec is None or looks_like_name(spec):
        return model_path(None if spec is None else os.fspath(spec))
    path = Path(spec)
    if not path.is_file():
        raise ModelNotFoundError(f"{path}: no such model file")
    return path


def read_info(path: str | os.PathLike) -> ModelInfo | None:
    """The :class:`ModelInfo` of a weights-only zip, ``None`` for any other zip (read without torch,
    nothing deserialized: the ``data`` member is parsed as JSON and the metadata checked field by
    field, :func:`rf_sb3.models.file_format.check_info`).

    :raises ValueError: for a file that is not a readable zip, or metadata of unknown keys or
        wrong types
    """
    from rf_sb3.models.file_format import ModelFileError, check_info, one_line, read_data

    data = read_data(path)
    meta = None if data is None else data.get(METADATA_KEY)
    if meta is None:
        return None
    try:
        return check_info(meta)
    except ModelFileError:
        raise
    except ValueError as exc:
        raise ModelFileError(f"{path}: {one_line(exc)}") from exc


def info(name: str | os.PathLike | None = None) -> ModelInfo:
    """The :class:`ModelInfo` of a shipped model (by name) or of a weights-only zip (by path).

    :raises ModelNotFoundError: for a missing model
    :raises ValueError: for a zip without metadata (a training checkpoint: export it first)
    """
    path = resolve(name)
    meta = read_info(path)
    if meta is None:
        raise ValueError(
            f"{path}: a training checkpoint, not a weights-only model zip (no metadata); "
            "export it with `rf-sb3 model export CHECKPOINT OUT.zip --trust-checkpoint` (with the card "
            "options --regime, --recipe, --command, ... for a shipped model)"
        )
    return meta
