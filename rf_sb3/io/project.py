"""The project's own plan file: ``plan.to_dict()``, the mission, the path and the geo frame, in JSON.

Layout (``format: "rf-sb3-plan"``, ``version: 1``)::

    {"format", "version",
     "plan": Plan.to_dict() + {"info": JSON-safe scalar entries of plan.info},
     "mission": {"corners": n polygons of K_i corners each (unit square), "sweep_width": units},
     "waypoints": (W, 2) unit square, "length": path length in units,
     "frame": GeoFrame.to_dict() or null,
     "area_names": one name (or null) per area, optional,
     "sweep_width_m", "length_m", "waypoints_lonlat": only with a frame}

:func:`read_project_json` rebuilds and re-validates the mission and the plan (the cost comes
from the geometry again and must match the stored one); :func:`read_project` also returns the
stored path and names, which ``rf-sb3 export`` writes out unchanged.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from envs import Mission, Plan, make_plan
from envs.geometry import pad_polygons
from rf_sb3.io.atomic import write_text_atomic
from rf_sb3.io.frame import GeoFrame

FORMAT = "rf-sb3-plan"
VERSION = 1


def _json_info(info: dict) -> dict:
    out = {}
    for key, value in info.items():
        if isinstance(value, (str, bool, int)) or value is None:
            out[str(key)] = value
        elif isinstance(value, float) and math.isfinite(value):
            out[str(key)] = value
        elif isinstance(value, np.generic) and np.isscalar(value):
            out[str(key)] = value.item()
    return out


def plan_path(mission: Mission, plan: Plan, waypoints: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """A plan's flown path and its length (unit square).

    :param mission: the mission
    :param plan: a plan of ``mission``
    :param waypoints: ``(W, 2)`` path; default ``plan.info["waypoints"]`` or ``plan.waypoints(mission)``
    :return: the ``(W, 2)`` float64 path and the sum of its segment lengths
    """
    if waypoints is None:
        waypoints = plan.info.get("waypoints")
        if waypoints is None:
            waypoints = plan.waypoints(mission)
    waypoints = np.asarray(waypoints, dtype=np.float64)
    return waypoints, float(np.linalg.norm(np.diff(waypoints, axis=0), axis=1).sum())


def plan_to_project(
    mission: Mission,
    plan: Plan,
    frame: GeoFrame | None = None,
    waypoints: np.ndarray | None = None,
    sweep_width_m: float | None = None,
    names: list[str | None] | tuple[str | None, ...] | None = None,
) -> dict:
    """The project JSON document of a plan.

    :param mission: the unit-square mission
    :param plan: a plan of ``mission``
    :param frame: geographic frame, if the mission came from geographic data
    :param waypoints: ``(W, 2)`` path (default ``plan.info["waypoints"]`` or ``plan.waypoints``)
    :param sweep_width_m: sweep width in metres (with a frame)
    :param names: one name (or ``None``) per area, e.g. ``GeoMission.names``
    """
    if names is not None and len(names) != mission.n_areas:
        raise ValueError(f"names: {len(names)} names for {mission.n_areas} areas")
    waypoints, length = plan_path(mission, plan, waypoints)
    doc = {
        "format": FORMAT,
        "version": VERSION,
        "plan": {**plan.to_dict(), "info": _json_info(plan.info)},
        "mission": {"corners": [p.tolist() for p in mission.polygons()], "sweep_width": mission.sweep_width},
        "waypoints": waypoints.tolist(),
        "length": length,
        "frame": None if frame is None else frame.to_dict(),
    }
    if names is not None:
        doc["area_names"] = [None if n is None else str(n) for n in names]
    if frame is not None:
        doc["sweep_width_m"] = (
            frame.to_metres(mission.sweep_width) if sweep_width_m is None else sweep_width_m
        )
        doc["length_m"] = frame.to_metres(length)
        doc["waypoints_lonlat"] = frame.unit_to_lonlat(waypoints).tolist()
    return doc


def write_project_json(
    path: str | os.PathLike,
    mission: Mission,
    plan: Plan,
    frame: GeoFrame | None = None,
    waypoints: np.ndarray | None = None,
    sweep_width_m: float | None = None,
    names: list[str | None] | tuple[str | None, ...] | None = None,
) -> None:
    """Write :func:`plan_to_project` to ``path`` atomically (no file on error)."""
    doc = plan_to_project(mission, plan, frame, waypoints, sweep_width_m, names)
    write_text_atomic(path, json.dumps(doc, indent=1, allow_nan=False))


@dataclass(frozen=True)
class SavedPlan:
    """A project plan file as saved.

    :param mission: the unit-square mission
    :param plan: the plan (validated against the mission again)
    :param frame: the geographic frame (``None`` for a unit-square mission)
    :param waypoints: ``(W, 2)`` the stored flight path (unit square)
    :param names: one name (or ``None``) per area; ``None`` when the file has none
    :param sweep_width_m: the sweep width in metres (with a frame)
    """

    mission: Mission
    plan: Plan
    frame: GeoFrame | None
    waypoints: np.ndarray
    names: tuple[str | None, ...] | None
    sweep_width_m: float | None


def _mission(corners: object, sweep_width: float) -> Mission:
    """The stored mission: ``n`` polygons (lists of ``[x, y]``), padded when their corner counts differ.

    :raises ValueError: naming the area whose corners are not a list of ``[x, y]`` pairs
    :raises TypeError: for values that are not numbers
    """
    if not isinstance(corners, list) or not corners:
        raise ValueError("mission 'corners' must be a non-empty list of polygons")
    polys = [np.asarray(c, dtype=np.float64) for c in corners]
    for i, p in enumerate(polys):
        if p.ndim != 2 or p.shape[1] != 2:
            raise ValueError(f"mission 'corners'[{i}] must be a list of [x, y] corners, got shape {p.shape}")
    if len({p.shape[0] for p in polys}) == 1:
        return Mission(np.stack(polys), sweep_width=sweep_width)
    padded, counts = pad_polygons(polys)
    return Mission(padded, sweep_width=sweep_width, corner_counts=counts)


def read_project(path: str | os.PathLike) -> SavedPlan:
    """Read a file written by :func:`write_project_json`, with its stored path and names.

    :raises ValueError: naming the file and the missing or inconsistent field
    """
    path = Path(path)
    mission, plan, frame = read_project_json(path)
    doc = json.loads(path.read_text(encoding="utf-8"))
    try:
        waypoints = np.asarray(doc["waypoints"], dtype=np.float64)
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{path}: missing or malformed field 'waypoints' ({exc})") from None
    if (
        waypoints.ndim != 2
        or waypoints.shape[1] != 2
        or len(waypoints) < 1
        or not np.isfinite(waypoints).all()
    ):
        raise ValueError(f"{path}: 'waypoints' must be a (W, 2) list of finite points")
    names = doc.get("area_names")
    if names is not None and (not isinstance(names, list) or len(names) != mission.n_areas):
        raise ValueError(f"{path}: 'area_names' must hold one name per area ({mission.n_areas})")
    width = doc.get("sweep_width_m")
    return SavedPlan(
        mission,
        plan,
        frame,
        waypoints,
        None if names is None else tuple(None if n is None else str(n) for n in names),
        float(width) if isinstance(width, (int, float)) else None,
    )


def read_project_json(path: str | os.PathLike) -> tuple[Mission, Plan, GeoFrame | None]:
    """Read a file written by :func:`write_project_json`; mission and plan are validated again.

    :raises ValueError: naming the file and the missing or inconsistent field
    """
    from rf_sb3.io.geojson import check_json_size

    path = Path(path)
    check_json_size(path)  # at most MAX_JSON_BYTES, refused unread
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ValueError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise ValueError(f"{path}: not a JSON file ({type(exc).__name__}: {exc})") from exc
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise ValueError(f"{path}: not an rf-sb3 plan file (format != {FORMAT!r})")
    for key in ("plan", "mission"):
        if not isinstance(doc.get(key), dict):
            raise ValueError(f"{path}: missing object {key!r}")
    m, p = doc["mission"], doc["plan"]
    try:
        mission = _mission(m["corners"], float(m["sweep_width"]))
        plan = make_plan(
            mission,
            p["order"],
            p["corners"],
            p["patterns"],
            p.get("cost_model", "transit"),
            info=p.get("info"),
        )
        frame = None if doc.get("frame") is None else GeoFrame.from_dict(doc["frame"])
    except (KeyError, TypeError) as exc:
        raise ValueError(f"{path}: missing or malformed field {exc}") from exc
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from exc
    stored = p.get("cost")
    if isinstance(stored, (int, float)) and abs(stored - plan.cost) > 1e-9 * max(1.0, abs(plan.cost)):
        raise ValueError(f"{path}: stored cost {stored} disagrees with the geometry's {plan.cost}")
    return mission, plan, frame
