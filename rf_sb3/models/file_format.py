"""The weights-only model file as pure data: read, checked and written without pickle or ``eval``.

A weights-only zip (format :data:`FORMAT_VERSION`) has exactly two members:

* ``data``: UTF-8 JSON, an object with exactly the keys of :data:`DATA_KEYS`:
  ``"rf_sb3_format"`` (the integer :data:`FORMAT_VERSION`), ``"policy_class"`` (a name of
  :data:`POLICY_CLASSES`), ``"observation_space"`` and ``"action_space"`` (spaces as plain JSON,
  :func:`space_to_json`), ``"policy_kwargs"`` (:data:`POLICY_KWARGS`: known keys, known types) and
  the :class:`~rf_sb3.models.registry.ModelInfo` under ``"rf_sb3_model"`` (every field typed);
* ``policy.pth``: the policy's ``state_dict``, written by ``torch.save`` and read back with
  ``torch.load(..., weights_only=True)`` (tensors only: float32 / int64, strided, finite).

Everything is refused with a one-line :class:`ModelFileError` naming the problem, before any
policy is built: a ``:serialized:`` (pickled) entry, an unknown key, a wrong type, a shape out of
bounds, a member over its size limit, a truncated or corrupt zip. The weights' names and shapes
are then compared with a policy built on torch's ``meta`` device (no memory allocated) before the
real one is built.

The same module tells the three kinds of SB3-style zip apart from their ``data`` JSON alone
(:func:`zip_kind`), never unpickling anything: ``"weights"`` (this format), ``"legacy_weights"``
(the weights-only zips of format 1, whose spaces SB3 pickled) and ``"checkpoint"`` (a full SB3
training checkpoint: ``MaskablePPO`` / ``REINFORCE`` / ``Imitation`` ``model.save``). Loading the
last two runs SB3's ``cloudpickle`` loader, so it needs the caller's explicit trust
(:class:`UntrustedCheckpointError`); see ``docs/security.md``.
"""

from __future__ import annotations

import io
import json
import math
import os
import re
import zipfile
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from envs.config import OBSERVATION_KEYS as ENV_OBSERVATION_KEYS
from envs.costs import PENALTY_KEY
from rf_sb3.models.registry import METADATA_KEY, ModelInfo

#: the ``data`` key holding the format version (absent in format 1, the SB3-pickled spaces)
FORMAT_KEY = "rf_sb3_format"
#: the format :func:`write_weights_zip` writes and :func:`read_weights_zip` reads
FORMAT_VERSION = 2
#: the keys of a format-2 ``data`` object, no more, no less
DATA_KEYS = (FORMAT_KEY, "policy_class", "observation_space", "action_space", "policy_kwargs", METADATA_KEY)
#: the members of a format-2 zip
MEMBERS = ("data", "policy.pth")
#: policy classes a weights-only zip may name (no import of arbitrary names from a file)
POLICY_CLASSES = ("RouteFormerPolicy",)
#: env keyword arguments the planner sets per mission (not storable in ``ModelInfo.env_kwargs``)
PLANNER_ENV_KWARGS = ("n_areas", "max_areas", "action_mode", "sweep_width", "invalid_action")

#: the largest weights-only zip read at all (bytes on disk)
MAX_FILE_BYTES = 64 * 2**20
#: the largest ``data`` member (uncompressed), in any zip whose kind is asked
MAX_DATA_BYTES = 4 * 2**20
#: the largest ``policy.pth`` member (uncompressed)
MAX_WEIGHTS_BYTES = 48 * 2**20
#: the most members a zip may list before it is read
MAX_MEMBERS = 64
#: the most elements of all observation arrays together (the spaces' bounds are allocated)
MAX_OBSERVATION_ELEMENTS = 2**22
#: the most nesting of the ``data`` JSON
MAX_JSON_DEPTH = 32

#: policy keyword arguments a file may hold: name -> (allowed JSON types, inclusive bounds or None)
POLICY_KWARGS: dict[str, tuple[tuple[type, ...], tuple[float, float] | None]] = {
    "n_layers": ((int,), (0, 64)),
    "embed_dim": ((int,), (1, 8192)),
    "n_attention_heads": ((int,), (1, 1024)),
    "norm": ((str,), None),
    "aggregation": ((str,), None),
    "knn": ((int, type(None)), (1, 1_000_000)),
    "tanh_clip": ((int, float), (0.0, 1e6)),
    "mode_dim": ((int,), (1, 8192)),
    "head_context": ((bool,), None),
    "heads": ((list,), None),
    "compile_encoder": ((bool,), None),
    "normalize_images": ((bool,), None),
    "edge_features": ((str,), None),
    "distance_bias": ((int, float), (-1e6, 1e6)),
    "learn_distance_bias": ((bool,), None),
    "candidate_areas": ((int, type(None)), (1, 1_000_000)),
}

#: observation keys of ``docs/observation.md`` (joint mode), plus a registered head's ``*_mask``
OBSERVATION_KEYS = (*ENV_OBSERVATION_KEYS, PENALTY_KEY)
_HEAD_MASK_KEY = re.compile(r"^[a-z][a-z0-9_]{0,30}_mask$")
_WEIGHT_KEY = re.compile(r"^[A-Za-z0-9_.]{1,200}$")
_BOUND_WORDS = {"inf": math.inf, "-inf": -math.inf}
_FLOAT32_MAX = 3.4028234663852886e38

#: what the error of an untrusted checkpoint tells a user to do instead
EXPORT_HINT = (
    "export a weights-only copy once, where you trust the file: "
    "`rf-sb3 model export CHECKPOINT.zip OUT.zip --trust-checkpoint`, then load OUT.zip"
)


class ModelFileError(ValueError):
    """A model file that is not what it must be (one line, naming the file and the problem)."""


class UntrustedCheckpointError(ModelFileError):
    """A zip whose loading unpickles Python objects (a full SB3 checkpoint, or a weights-only zip
    of format 1), asked for without ``trusted=True`` / ``--trust-checkpoint``."""


def one_line(exc: BaseException, limit: int = 300) -> str:
    """``exc``'s message on one line, at most ``limit`` characters."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= limit else text[: limit - 3] + "..."


# --------------------------------------------------------------------------- zip members
def _open_zip(path: Path, max_file_bytes: int | None) -> zipfile.ZipFile:
    try:
        size = path.stat().st_size
    except OSError as exc:
        raise ModelFileError(f"{path}: cannot read the model file ({one_line(exc)})") from exc
    if max_file_bytes is not None and size > max_file_bytes:
        raise ModelFileError(
            f"{path}: {size / 2**20:.1f} MiB, over the {max_file_bytes / 2**20:.0f} MiB limit of a model file"
        )
    try:
        zf = zipfile.ZipFile(path)
    except (OSError, zipfile.BadZipFile, zipfile.LargeZipFile, ValueError, EOFError) as exc:
        raise ModelFileError(f"{path}: not a readable SB3 model zip ({one_line(exc)})") from exc
    if len(zf.infolist()) > MAX_MEMBERS:
        zf.close()
        raise ModelFileError(f"{path}: {len(zf.infolist())} zip members, more than {MAX_MEMBERS}")
    return zf


def _read_member(zf: zipfile.ZipFile, name: str, limit: int, path: Path) -> bytes:
    """A member's bytes, never more than ``limit`` (the header's size is checked, then the stream)."""
    try:
        info = zf.getinfo(name)
    except KeyError:
        raise ModelFileError(f"{path}: the zip has no {name!r} member") from None
    if info.file_size > limit:
        raise ModelFileError(
            f"{path}: member {name!r} is {info.file_size / 2**20:.1f} MiB, over its {limit / 2**20:.0f} MiB limit"
        )
    try:
        with zf.open(info) as fh:
            raw = fh.read(limit + 1)
    except (
        OSError,
        zipfile.BadZipFile,
        zlib.error,
        EOFError,
        RuntimeError,
        NotImplementedError,
        ValueError,
    ) as exc:
        raise ModelFileError(f"{path}: member {name!r} is truncated or corrupt ({one_line(exc)})") from exc
    if len(raw) > limit:
        raise ModelFileError(f"{path}: member {name!r} inflates past its {limit / 2**20:.0f} MiB limit")
    return raw


def _depth(value: Any, limit: int) -> int:
    stack = [(value, 1)]
    deepest = 0
    while stack:
        item, d = stack.pop()
        deepest = max(deepest, d)
        if deepest > limit:
            return deepest
        if isinstance(item, dict):
            stack.extend((v, d + 1) for v in item.values())
        elif isinstance(item, list):
            stack.extend((v, d + 1) for v in item)
    return deepest


def _parse_json(raw: bytes, path: Path) -> Any:
    try:
        text = raw.decode("utf-8")
        value = json.loads(text, parse_constant=_refuse_constant)
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError, ValueError) as exc:
        raise ModelFileError(f"{path}: its 'data' member is not JSON ({one_line(exc)})") from exc
    if _depth(value, MAX_JSON_DEPTH) > MAX_JSON_DEPTH:
        raise ModelFileError(f"{path}: its 'data' JSON nests deeper than {MAX_JSON_DEPTH} levels")
    return value


def _refuse_constant(name: str) -> float:
    raise ValueError(f"non-standard JSON constant {name}")


def read_data(path: str | os.PathLike) -> dict[str, Any] | None:
    """The ``data`` JSON of an SB3-style zip as plain JSON (nothing deserialized), ``None`` when the
    zip has no ``data`` member.

    :raises ModelFileError: for an unreadable or corrupt zip, an oversized ``data`` or one that is
        not a JSON object
    """
    path = Path(path)
    with _open_zip(path, None) as zf:
        if "data" not in zf.namelist():
            return None
        raw = _read_member(zf, "data", MAX_DATA_BYTES, path)
    data = _parse_json(raw, path)
    if not isinstance(data, dict):
        raise ModelFileError(f"{path}: its 'data' JSON is a {type(data).__name__}, not an object")
    return data


def zip_kind(data: Mapping[str, Any] | None) -> str:
    """``"weights"`` (format 2), ``"legacy_weights"`` (format 1: SB3-pickled spaces) or
    ``"checkpoint"`` (a full SB3 zip), from a zip's ``data`` JSON (:func:`read_data`)."""
    if data is not None and FORMAT_KEY in data:
        return "weights"
    if data is not None and METADATA_KEY in data:
        return "legacy_weights"
    return "checkpoint"


def untrusted_error(path: str | os.PathLike, kind: str) -> UntrustedCheckpointError:
    """The error for loading a zip of kind ``kind`` (not ``"weights"``) without trust."""
    what = (
        "a weights-only zip of the old format 1, whose spaces are pickled"
        if kind == "legacy_weights"
        else "a full SB3 training checkpoint (MaskablePPO / REINFORCE / Imitation model.save)"
    )
    return UntrustedCheckpointError(
        f"{path}: {what}; loading it unpickles Python objects stored in the file, which can run any code. "
        "Load it only if you trust where it came from (you trained it): trusted=True in Python, "
        f"--trust-checkpoint on the command line; or {EXPORT_HINT} (docs/security.md)"
    )


# --------------------------------------------------------------------------- spaces as JSON
def _bound_to_json(values: Any, what: str) -> float | str:
    import numpy as np

    arr = np.asarray(values, dtype=np.float64)
    first = float(arr.reshape(-1)[0]) if arr.size else 0.0
    if arr.size and not np.all(arr == first):
        raise ValueError(f"{what}: a Box with non-uniform bounds cannot be stored in a weights-only zip")
    if math.isinf(first):
        return "inf" if first > 0 else "-inf"
    return first


def space_to_json(space: Any) -> dict[str, Any]:
    """A gymnasium ``Dict`` / ``Box`` / ``MultiBinary`` / ``MultiDiscrete`` space as plain JSON.

    :raises ValueError: for another space type, a non-float32 ``Box`` or non-uniform bounds
    """
    import numpy as np
    from gymnasium import spaces

    if isinstance(space, spaces.Dict):
        return {"type": "Dict", "spaces": {str(k): space_to_json(v) for k, v in space.spaces.items()}}
    if isinstance(space, spaces.Box):
        if space.dtype != np.float32:
            raise ValueError(f"a Box of dtype {space.dtype} cannot be stored (float32 only)")
        return {
            "type": "Box",
            "shape": [int(s) for s in space.shape],
            "dtype": "float32",
            "low": _bound_to_json(space.low, "low"),
            "high": _bound_to_json(space.high, "high"),
        }
    if isinstance(space, spaces.MultiBinary):
        return {"type": "MultiBinary", "shape": [int(s) for s in np.atleast_1d(space.n)]}
    if isinstance(space, spaces.MultiDiscrete):
        if np.any(np.asarray(space.start) != 0):
            raise ValueError("a MultiDiscrete with a non-zero start cannot be stored")
        return {"type": "MultiDiscrete", "nvec": [int(v) for v in np.asarray(space.nvec).reshape(-1)]}
    raise ValueError(f"a {type(space).__name__} space cannot be stored in a weights-only zip")


def _fields(obj: Any, where: str, required: tuple[str, ...]) -> dict[str, Any]:
    if not isinstance(obj, dict):
        raise ValueError(f"{where}: expected a JSON object, got {type(obj).__name__}")
    _refuse_serialized(obj, where)
    unknown = sorted(set(obj) - set(required))
    missing = [k for k in required if k not in obj]
    if unknown or missing:
        raise ValueError(
            f"{where}: keys {sorted(obj)} expected {list(required)} (unknown {unknown}, missing {missing})"
        )
    return obj


def _refuse_serialized(obj: dict, where: str) -> None:
    if ":serialized:" in obj or ":type:" in obj:
        raise ValueError(
            f"{where}: a ':serialized:' (pickled) entry; a weights-only model file holds plain JSON only"
        )


def _int(value: Any, where: str, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ValueError(f"{where}: expected an integer in [{low}, {high}], got {value!r}")
    return value


def _shape(value: Any, where: str) -> tuple[int, ...]:
    if not isinstance(value, list) or not 1 <= len(value) <= 6:
        raise ValueError(f"{where}: expected a list of 1 to 6 sizes, got {value!r}")
    return tuple(_int(v, f"{where}[{i}]", 1, MAX_OBSERVATION_ELEMENTS) for i, v in enumerate(value))


def _bound(value: Any, where: str) -> float:
    if isinstance(value, str) and value in _BOUND_WORDS:
        return _BOUND_WORDS[value]
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float))
        or not math.isfinite(value)
        or abs(value) > _FLOAT32_MAX
    ):
        raise ValueError(f"{where}: expected a float32 number, 'inf' or '-inf', got {value!r}")
    return float(value)


def _elements(shape: tuple[int, ...]) -> int:
    return math.prod(shape)


def observation_space_from_json(obj: Any, where: str = "observation_space") -> Any:
    """The ``Dict`` observation space of :func:`space_to_json` output, every field checked.

    :raises ValueError: naming the key and the problem
    """
    import numpy as np
    from gymnasium import spaces

    obj = _fields(obj, where, ("type", "spaces"))
    if obj["type"] != "Dict":
        raise ValueError(f"{where}: type {obj['type']!r}, expected 'Dict'")
    entries = obj["spaces"]
    if not isinstance(entries, dict) or not 1 <= len(entries) <= 64:
        raise ValueError(f"{where}.spaces: expected an object of 1 to 64 spaces")
    shapes = {}
    for key, spec in entries.items():
        at = f"{where}.spaces.{key}"
        if key not in OBSERVATION_KEYS and not _HEAD_MASK_KEY.match(key):
            raise ValueError(f"{at}: unknown observation key (docs/observation.md)")
        if not isinstance(spec, dict):
            raise ValueError(f"{at}: expected a JSON object, got {type(spec).__name__}")
        _refuse_serialized(spec, at)
        kind = spec.get("type")
        if kind == "Box":
            spec = _fields(spec, at, ("type", "shape", "dtype", "low", "high"))
            if spec["dtype"] != "float32":
                raise ValueError(f"{at}.dtype: {spec['dtype']!r}, expected 'float32'")
            low, high = _bound(spec["low"], f"{at}.low"), _bound(spec["high"], f"{at}.high")
            if not low <= high or low == math.inf or high == -math.inf:
                raise ValueError(f"{at}: bounds [{low}, {high}] are empty")
            shapes[key] = ("Box", _shape(spec["shape"], f"{at}.shape"), low, high)
        elif kind == "MultiBinary":
            spec = _fields(spec, at, ("type", "shape"))
            shapes[key] = ("MultiBinary", _shape(spec["shape"], f"{at}.shape"), 0.0, 1.0)
        else:
            raise ValueError(f"{at}.type: {kind!r}, expected 'Box' or 'MultiBinary'")
    total = sum(_elements(s[1]) for s in shapes.values())
    if total > MAX_OBSERVATION_ELEMENTS:
        raise ValueError(f"{where}: {total:,} observation elements, more than {MAX_OBSERVATION_ELEMENTS:,}")
    out = {}
    for key, (kind, shape, low, high) in shapes.items():
        if kind == "Box":
            out[key] = spaces.Box(low=np.float32(low), high=np.float32(high), shape=shape, dtype=np.float32)
        else:
            out[key] = spaces.MultiBinary(list(shape))
    return spaces.Dict(out)


def action_space_from_json(obj: Any, where: str = "action_space") -> Any:
    """The ``MultiDiscrete`` action space of :func:`space_to_json` output, checked.

    :raises ValueError: naming the problem
    """
    import numpy as np
    from gymnasium import spaces

    obj = _fields(obj, where, ("type", "nvec"))
    if obj["type"] != "MultiDiscrete":
        raise ValueError(f"{where}: type {obj['type']!r}, expected 'MultiDiscrete'")
    nvec = obj["nvec"]
    if not isinstance(nvec, list) or not 1 <= len(nvec) <= 16:
        raise ValueError(f"{where}.nvec: expected a list of 1 to 16 sizes, got {nvec!r}")
    sizes = [_int(v, f"{where}.nvec[{i}]", 1, MAX_OBSERVATION_ELEMENTS) for i, v in enumerate(nvec)]
    return spaces.MultiDiscrete(np.array(sizes, dtype=np.int64))


# --------------------------------------------------------------------------- kwargs and metadata
def check_policy_kwargs(obj: Any, where: str = "policy_kwargs") -> dict[str, Any]:
    """``obj`` if it is a policy-kwargs object of :data:`POLICY_KWARGS` (known keys, known types).

    :raises ValueError: naming the key and the problem
    """
    if not isinstance(obj, dict):
        raise ValueError(f"{where}: expected a JSON object, got {type(obj).__name__}")
    _refuse_serialized(obj, where)
    for key, value in obj.items():
        if key not in POLICY_KWARGS:
            raise ValueError(f"{where}: unknown key {key!r}; known: {sorted(POLICY_KWARGS)}")
        types, bounds = POLICY_KWARGS[key]
        if (isinstance(value, bool) and bool not in types) or not isinstance(value, types):
            names = "/".join("null" if t is type(None) else t.__name__ for t in types)
            raise ValueError(f"{where}.{key}: expected {names}, got {type(value).__name__} {value!r}")
        if bounds is not None and value is not None and not isinstance(value, bool):
            if not (math.isfinite(value) and bounds[0] <= value <= bounds[1]):
                raise ValueError(f"{where}.{key}: {value!r} is outside [{bounds[0]}, {bounds[1]}]")
        if isinstance(value, str) and not 0 < len(value) <= 64:
            raise ValueError(f"{where}.{key}: expected a name of 1 to 64 characters")
        if key == "heads" and (
            not 1 <= len(value) <= 16 or not all(isinstance(h, str) and 0 < len(h) <= 64 for h in value)
        ):
            raise ValueError(f"{where}.heads: expected a list of 1 to 16 head names, got {value!r}")
    return dict(obj)


#: ModelInfo fields: name -> allowed JSON types
_INFO_TYPES: dict[str, tuple[type, ...]] = {
    "name": (str,),
    "regime": (str,),
    "n": (int,),
    "algo": (str,),
    "recipe": (str,),
    "command": (str,),
    "zoo_config": (str,),
    "cpu_hours": (int, float, type(None)),
    "missions": (int, type(None)),
    "learning_curve": (str,),
    "selection": (str,),
    "env_kwargs": (dict,),
    "train_env_kwargs": (dict,),
    "policy_kwargs": (dict,),
    "source": (dict,),
    "notes": (str,),
}
assert set(_INFO_TYPES) == {f.name for f in fields(ModelInfo)}, "ModelInfo fields changed: update _INFO_TYPES"


def check_info(obj: Any, where: str = METADATA_KEY) -> ModelInfo:
    """The :class:`ModelInfo` of a metadata object whose every key is a field of the right type.

    ``env_kwargs`` keys must be env options (``envs.OPTION_NAMES``) that the planner does not set
    per mission; ``policy_kwargs`` is checked by :func:`check_policy_kwargs`.

    :raises ValueError: naming the key and the problem
    """
    from envs.config import OPTION_NAMES

    if not isinstance(obj, dict):
        raise ValueError(f"{where}: expected a JSON object, got {type(obj).__name__}")
    _refuse_serialized(obj, where)
    for key, value in obj.items():
        if key not in _INFO_TYPES:
            raise ValueError(f"{where}: unknown key {key!r}; known: {sorted(_INFO_TYPES)}")
        types = _INFO_TYPES[key]
        if isinstance(value, bool) or not isinstance(value, types):
            names = "/".join("null" if t is type(None) else t.__name__ for t in types)
            raise ValueError(f"{where}.{key}: expected {names}, got {type(value).__name__}")
        if isinstance(value, float) and not math.isfinite(value):
            raise ValueError(f"{where}.{key}: {value!r} is not finite")
    if "name" not in obj or not obj["name"]:
        raise ValueError(f"{where}: has no 'name'")
    bad = sorted(k for k in obj.get("env_kwargs", {}) if k not in OPTION_NAMES or k in PLANNER_ENV_KWARGS)
    if bad:
        raise ValueError(
            f"{where}.env_kwargs: {bad} are not env options the model may fix (envs.OPTION_NAMES)"
        )
    for key in ("env_kwargs", "train_env_kwargs", "source"):
        _refuse_nested_serialized(obj.get(key, {}), f"{where}.{key}")
    check_policy_kwargs(obj.get("policy_kwargs", {}), f"{where}.policy_kwargs")
    return ModelInfo.from_dict(obj)


def _refuse_nested_serialized(value: Any, where: str) -> None:
    stack = [value]
    while stack:
        item = stack.pop()
        if isinstance(item, dict):
            _refuse_serialized(item, where)
            stack.extend(item.values())
        elif isinstance(item, list):
            stack.extend(item)


# --------------------------------------------------------------------------- the whole file
@dataclass(frozen=True)
class WeightsFile:
    """A checked weights-only zip: everything that rebuilds its policy.

    :param observation_space: the ``Dict`` observation space
    :param action_space: the ``MultiDiscrete`` action space
    :param policy_class: a name of :data:`POLICY_CLASSES`
    :param policy_kwargs: the policy's keyword arguments
    :param info: the metadata
    :param state: the policy's ``state_dict`` (CPU tensors)
    """

    observation_space: Any
    action_space: Any
    policy_class: str
    policy_kwargs: dict[str, Any]
    info: ModelInfo
    state: dict[str, Any]


def check_state_dict(state: Any, where: str) -> dict[str, Any]:
    """``state`` if it is a ``state_dict`` of plain tensors (float32 finite, or int64).

    :raises ValueError: naming the entry and the problem
    """
    import torch as th

    if not isinstance(state, dict) or not state:
        raise ValueError(f"{where}: expected a non-empty dict of tensors, got {type(state).__name__}")
    for key, value in state.items():
        if not isinstance(key, str) or not _WEIGHT_KEY.match(key):
            raise ValueError(f"{where}: weight name {key!r} is not a module path")
        if type(value) is not th.Tensor or value.layout != th.strided or value.is_quantized:
            raise ValueError(f"{where}: {key!r} is a {type(value).__name__}, not a dense tensor")
        if value.dtype not in (th.float32, th.int64):
            raise ValueError(f"{where}: {key!r} has dtype {value.dtype} (float32 or int64 expected)")
        if value.dtype == th.float32 and not bool(th.isfinite(value).all()):
            raise ValueError(f"{where}: {key!r} holds NaN or infinite values")
    return dict(state)


def _check_torch() -> None:
    import torch as th

    major, minor = (int(x) for x in re.findall(r"\d+", th.__version__)[:2])
    if (major, minor) < (2, 6):  # weights_only=True had a code-execution hole before 2.6
        raise ModelFileError(
            f"reading model weights safely needs torch >= 2.6 (torch.load weights_only; CVE-2025-32434), "
            f"this is torch {th.__version__}"
        )


def load_tensors(raw: bytes, where: str) -> dict[str, Any]:
    """``torch.load(..., weights_only=True)`` of a ``.pth`` member's bytes, checked.

    :raises ModelFileError: naming the problem
    """
    import torch as th

    _check_torch()
    try:
        state = th.load(io.BytesIO(raw), map_location="cpu", weights_only=True)
    except Exception as exc:  # torch's unpickler refuses anything but tensors and containers
        raise ModelFileError(f"{where}: not a tensors-only state dict ({one_line(exc)})") from exc
    try:
        return check_state_dict(state, where)
    except ValueError as exc:
        raise ModelFileError(one_line(exc)) from exc


def read_weights_zip(path: str | os.PathLike) -> WeightsFile:
    """Read and check a format-2 weights-only zip, building nothing.

    :raises ModelFileError: one line naming the file and the problem (see the module)
    """
    path = Path(path)
    with _open_zip(path, MAX_FILE_BYTES) as zf:
        names = zf.namelist()
        if sorted(names) != sorted(MEMBERS):
            raise ModelFileError(f"{path}: zip members {sorted(names)}, expected exactly {list(MEMBERS)}")
        raw_data = _read_member(zf, "data", MAX_DATA_BYTES, path)
        raw_weights = _read_member(zf, "policy.pth", MAX_WEIGHTS_BYTES, path)
    data = _parse_json(raw_data, path)
    try:
        if not isinstance(data, dict):
            raise ValueError(f"'data' is a {type(data).__name__}, not an object")
        _refuse_serialized(data, "data")
        for key, value in data.items():
            if isinstance(value, dict):
                _refuse_serialized(value, key)
        unknown = sorted(set(data) - set(DATA_KEYS))
        missing = [k for k in DATA_KEYS if k not in data]
        if unknown or missing:
            raise ValueError(
                f"'data' keys: unknown {unknown}, missing {missing} (expected {list(DATA_KEYS)})"
            )
        version = data[FORMAT_KEY]
        if isinstance(version, bool) or version != FORMAT_VERSION:
            raise ValueError(
                f"{FORMAT_KEY} {version!r}: this rf_sb3 reads weights-only format {FORMAT_VERSION}"
            )
        cls = data["policy_class"]
        if cls not in POLICY_CLASSES:
            raise ValueError(f"policy_class {cls!r}: supported {list(POLICY_CLASSES)}")
        kwargs = check_policy_kwargs(data["policy_kwargs"])
        info = check_info(data[METADATA_KEY])
        if info.policy_kwargs != kwargs:
            raise ValueError("the metadata's policy_kwargs differ from the file's policy_kwargs")
        obs = observation_space_from_json(data["observation_space"])
        act = action_space_from_json(data["action_space"])
    except ValueError as exc:
        raise ModelFileError(f"{path}: {one_line(exc)}") from exc
    state = load_tensors(raw_weights, f"{path}: policy.pth")
    return WeightsFile(obs, act, cls, kwargs, info, state)


def read_policy_tensors(path: str | os.PathLike) -> dict[str, Any]:
    """The ``policy.pth`` state dict of any SB3-style zip (a checkpoint included), read with
    ``weights_only=True`` and checked; the ``data`` member is not deserialized, so nothing is
    unpickled. A format-2 weights-only zip is checked whole (:func:`read_weights_zip`).

    :raises ModelFileError: naming the file and the problem
    """
    path = Path(path)
    if zip_kind(read_data(path)) == "weights":
        return read_weights_zip(path).state
    with _open_zip(path, None) as zf:
        raw = _read_member(zf, "policy.pth", MAX_WEIGHTS_BYTES, path)
    return load_tensors(raw, f"{path}: policy.pth")


def write_weights_zip(
    path: str | os.PathLike,
    observation_space: Any,
    action_space: Any,
    policy_class: str,
    policy_kwargs: Mapping[str, Any],
    info: ModelInfo,
    state: Mapping[str, Any],
) -> None:
    """Write a format-2 weights-only zip to ``path`` (not atomically: callers write a temporary
    path, :func:`rf_sb3.models.weights.save_weights`).

    :raises ValueError: for spaces, kwargs or metadata the format cannot hold
    """
    import torch as th

    data = {
        FORMAT_KEY: FORMAT_VERSION,
        "policy_class": policy_class,
        "observation_space": space_to_json(observation_space),
        "action_space": space_to_json(action_space),
        "policy_kwargs": check_policy_kwargs(json.loads(json.dumps(dict(policy_kwargs)))),
        METADATA_KEY: json.loads(json.dumps(info.to_dict())),
    }
    check_info(data[METADATA_KEY])
    buf = io.BytesIO()
    th.save({k: v.detach().cpu().contiguous() for k, v in state.items()}, buf)
    members = {"data": json.dumps(data, indent=1, allow_nan=False).encode(), "policy.pth": buf.getvalue()}
    with zipfile.ZipFile(path, "w") as zf:
        for name, payload in members.items():  # fixed timestamps: the same model, the same bytes
            member = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
            member.compress_type = zipfile.ZIP_DEFLATED
            zf.writestr(member, payload)


__all__ = [
    "DATA_KEYS",
    "FORMAT_KEY",
    "FORMAT_VERSION",
    "MAX_DATA_BYTES",
    "MAX_FILE_BYTES",
    "MAX_WEIGHTS_BYTES",
    "MEMBERS",
    "PLANNER_ENV_KWARGS",
    "POLICY_CLASSES",
    "POLICY_KWARGS",
    "ModelFileError",
    "UntrustedCheckpointError",
    "WeightsFile",
    "action_space_from_json",
    "check_info",
    "check_policy_kwargs",
    "check_state_dict",
    "load_tensors",
    "observation_space_from_json",
    "read_data",
    "read_policy_tensors",
    "read_weights_zip",
    "space_to_json",
    "untrusted_error",
    "write_weights_zip",
    "zip_kind",
]
