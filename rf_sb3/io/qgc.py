"""QGroundControl ``.plan`` mission files (QGC's JSON plan format, version 1).

The whole flight path becomes a list of ``SimpleItem`` waypoints (``MAV_CMD_NAV_WAYPOINT`` = 16)
in frame 3 (``MAV_FRAME_GLOBAL_RELATIVE_ALT``: altitude above home) with
``params = [hold, acceptance radius, pass radius, yaw, latitude, longitude, altitude]``. A
cruise speed adds one ``MAV_CMD_DO_CHANGE_SPEED`` (178) item before the first waypoint, and
``return_to_launch`` appends ``MAV_CMD_NAV_RETURN_TO_LAUNCH`` (20). Consecutive repeated points
are written once (the path length is unchanged).
"""

from __future__ import annotations

import json
import math
import os

import numpy as np

from envs import Plan
from rf_sb3.io.atomic import write_text_atomic
from rf_sb3.io.geojson import GeoMission

MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_RETURN_TO_LAUNCH = 20
MAV_CMD_DO_CHANGE_SPEED = 178
MAV_FRAME_MISSION = 2
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
FIRMWARE_TYPES = {"generic": 0, "ardupilot": 3, "px4": 12}
VEHICLE_TYPES = {"fixed_wing": 1, "multirotor": 2}


def _positive(name: str, value: object) -> float:
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float))
        or not math.isfinite(value)
        or value <= 0
    ):
        raise ValueError(f"{name} must be a positive number, got {value!r}")
    return float(value)


def _item(seq: int, command: int, frame: int, params: list, altitude: float | None = None) -> dict:
    item = {
        "autoContinue": True,
        "command": command,
        "doJumpId": seq,
        "frame": frame,
        "params": params,
        "type": "SimpleItem",
    }
    if altitude is not None:
        item.update({"AMSLAltAboveTerrain": None, "Altitude": altitude, "AltitudeMode": 1})
    return item


def dedupe_path(points: np.ndarray, tol: float = 1e-12) -> np.ndarray:
    """Drop points equal (within ``tol``) to the previous one."""
    points = np.asarray(points, dtype=np.float64)
    if points.shape[0] == 0:
        return points
    step = np.linalg.norm(np.diff(points, axis=0), axis=1)
    return np.concatenate([points[:1], points[1:][step > tol]])


def plan_to_qgc(
    geo: GeoMission,
    plan: Plan,
    waypoints: np.ndarray | None = None,
    altitude: float = 50.0,
    speed: float | None = None,
    hover_speed: float = 5.0,
    cruise_speed: float = 15.0,
    firmware: str = "px4",
    vehicle: str = "multirotor",
    home: tuple[float, float] | None = None,
    return_to_launch: bool = False,
) -> dict:
    """The plan as a QGroundControl plan document.

    :param geo: the mission and its geographic frame
    :param plan: a plan of ``geo.mission``
    :param waypoints: ``(W, 2)`` unit-square path (default ``plan.info["waypoints"]`` or
        ``plan.waypoints(mission)``)
    :param altitude: flight altitude above home, metres
    :param speed: cruise speed in m/s written as a ``DO_CHANGE_SPEED`` item (``None``: none)
    :param hover_speed: the mission's default multirotor speed (m/s) shown by QGC
    :param cruise_speed: the mission's default fixed-wing speed (m/s) shown by QGC
    :param firmware: ``"px4"``, ``"ardupilot"`` or ``"generic"``
    :param vehicle: ``"multirotor"`` or ``"fixed_wing"``
    :param home: ``(longitude, latitude)`` of the planned home; default the first waypoint
    :param return_to_launch: append a return-to-launch item
    :raises ValueError: naming a bad option
    """
    altitude = _positive("altitude", altitude)
    hover_speed = _positive("hover_speed", hover_speed)
    cruise_speed = _positive("cruise_speed", cruise_speed)
    if speed is not None:
        speed = _positive("speed", speed)
    if firmware not in FIRMWARE_TYPES:
        raise ValueError(f"unknown firmware {firmware!r}; choose one of {list(FIRMWARE_TYPES)}")
    if vehicle not in VEHICLE_TYPES:
        raise ValueError(f"unknown vehicle {vehicle!r}; choose one of {list(VEHICLE_TYPES)}")
    if waypoints is None:
        waypoints = plan.info.get("waypoints")
        if waypoints is None:
            waypoints = plan.waypoints(geo.mission)
    lonlat = geo.frame.unit_to_lonlat(dedupe_path(waypoints))
    items: list[dict] = []
    if speed is not None:
        # param1 speed type 1 = ground speed; param3 throttle -1 = no change
        items.append(
            _item(len(items) + 1, MAV_CMD_DO_CHANGE_SPEED, MAV_FRAME_MISSION, [1, speed, -1, 0, 0, 0, 0])
        )
    for lon, lat in lonlat.tolist():
        params = [0, 0, 0, None, lat, lon, altitude]
        items.append(
            _item(len(items) + 1, MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL_RELATIVE_ALT, params, altitude)
        )
    if return_to_launch:
        items.append(_item(len(items) + 1, MAV_CMD_NAV_RETURN_TO_LAUNCH, MAV_FRAME_MISSION, [0] * 7))
    if home is None:
        home = (float(lonlat[0, 0]), float(lonlat[0, 1]))
    return {
        "fileType": "Plan",
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "groundStation": "QGroundControl",
        "mission": {
            "cruiseSpeed": speed if (speed is not None and vehicle == "fixed_wing") else cruise_speed,
            "firmwareType": FIRMWARE_TYPES[firmware],
            "globalPlanAltitudeMode": 1,
            "hoverSpeed": speed if (speed is not None and vehicle == "multirotor") else hover_speed,
            "items": items,
            "plannedHomePosition": [float(home[1]), float(home[0]), 0],
            "vehicleType": VEHICLE_TYPES[vehicle],
            "version": 2,
        },
        "rallyPoints": {"points": [], "version": 2},
        "version": 1,
    }


def write_qgc_plan(path: str | os.PathLike, geo: GeoMission, plan: Plan, **options: object) -> None:
    """Write :func:`plan_to_qgc` to ``path`` atomically (no file on error).

    :param options: keyword arguments of :func:`plan_to_qgc`
    """
    doc = plan_to_qgc(geo, plan, **options)  # type: ignore[arg-type]
    write_text_atomic(path, json.dumps(doc, indent=4, allow_nan=False))


def qgc_waypoints(doc: dict) -> np.ndarray:
    """The navigation waypoints of a QGC plan document as ``(W, 3)`` ``[lat, lon, alt]``.

    :raises ValueError: if ``doc`` is not a QGC plan
    """
    if not isinstance(doc, dict) or doc.get("fileType") != "Plan":
        raise ValueError("not a QGroundControl plan (fileType != 'Plan')")
    items = doc.get("mission", {}).get("items")
    if not isinstance(items, list):
        raise ValueError("QGroundControl plan has no mission.items list")
    rows = [it["params"][4:7] for it in items if it.get("command") == MAV_CMD_NAV_WAYPOINT]
    return np.asarray(rows, dtype=np.float64).reshape(-1, 3)
