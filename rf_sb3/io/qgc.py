"""QGroundControl ``.plan`` mission files (QGC's JSON plan format, version 1), for PX4 and ArduPilot.

The mission items, in order (``SimpleItem`` s, ``doJumpId`` = 1, 2, ...):

1. ``MAV_CMD_NAV_TAKEOFF`` (22) at the home position to the flight altitude (``takeoff=True``);
2. ``MAV_CMD_DO_CHANGE_SPEED`` (178) when a cruise speed is given;
3. the whole flight path as ``MAV_CMD_NAV_WAYPOINT`` (16) items in frame 3
   (``MAV_FRAME_GLOBAL_RELATIVE_ALT``: altitude above home) with
   ``params = [hold, acceptance radius, pass radius, yaw, latitude, longitude, altitude]``;
   consecutive repeated points are written once (the path length is unchanged);
4. the end (``end``): ``MAV_CMD_NAV_RETURN_TO_LAUNCH`` (20, default), ``MAV_CMD_NAV_LAND`` (21)
   at the home position, or nothing.

``plannedHomePosition`` is ``[latitude, longitude, 0]`` of ``home``; by default the path's first
point (the entry corner of the first area visited). The areas' names travel in the plan's
``rfSb3.areas`` entry (QGroundControl ignores keys it does not know): per visit, the area index,
its name and the ``doJumpId`` of its first waypoint.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence

import numpy as np

from envs import Plan, mode_geometry
from rf_sb3.io.atomic import write_text_atomic
from rf_sb3.io.geojson import GeoMission

MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_RETURN_TO_LAUNCH = 20
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_CHANGE_SPEED = 178
MAV_FRAME_MISSION = 2
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
FIRMWARE_TYPES = {"generic": 0, "ardupilot": 3, "px4": 12}
VEHICLE_TYPES = {"fixed_wing": 1, "multirotor": 2}
ENDS: tuple[str, ...] = ("rtl", "land", "none")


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


def check_home(home: object) -> tuple[float, float]:
    """``(latitude, longitude)`` in degrees, checked.

    :raises ValueError: naming the bad value
    """
    try:
        lat, lon = (float(v) for v in home)  # type: ignore[union-attr]
    except (TypeError, ValueError):
        raise ValueError(f"home must be (latitude, longitude), got {home!r}") from None
    if not (math.isfinite(lat) and math.isfinite(lon) and -90 <= lat <= 90 and -180 <= lon <= 180):
        raise ValueError(f"home must be a latitude in [-90, 90] and a longitude in [-180, 180], got {home!r}")
    return lat, lon


def _area_starts(path: np.ndarray, entries: np.ndarray, tol: float = 1e-9) -> list[int]:
    """Index in ``path`` of each visit's entry point, searched in visiting order."""
    starts, j = [], 0
    scale = max(1.0, float(np.abs(path).max()) if path.size else 1.0)
    for e in entries:
        d = np.linalg.norm(path[j:] - e, axis=1)
        hit = np.flatnonzero(d <= tol * scale)
        j = j + int(hit[0]) if hit.size else j
        starts.append(j)
    return starts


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
    takeoff: bool = True,
    end: str = "rtl",
    names: Sequence[str | None] | None = None,
    return_to_launch: bool | None = None,
) -> dict:
    """The plan as a QGroundControl plan document.

    :param geo: the mission and its geographic frame
    :param plan: a plan of ``geo.mission``
    :param waypoints: ``(W, 2)`` unit-square path (default ``plan.info["waypoints"]`` or
        ``plan.waypoints(mission)``)
    :param altitude: flight altitude above home, metres (takeoff climbs to it)
    :param speed: cruise speed in m/s written as a ``DO_CHANGE_SPEED`` item (``None``: none)
    :param hover_speed: the mission's default multirotor speed (m/s) shown by QGC
    :param cruise_speed: the mission's default fixed-wing speed (m/s) shown by QGC
    :param firmware: ``"px4"``, ``"ardupilot"`` or ``"generic"``
    :param vehicle: ``"multirotor"`` or ``"fixed_wing"``
    :param home: ``(latitude, longitude)`` of the planned home (launch point); default the path's
        first point
    :param takeoff: start with a takeoff item at home
    :param end: ``"rtl"`` (return to launch), ``"land"`` (land at home) or ``"none"``
    :param names: one name per area (default ``geo.names``), kept in the plan's ``rfSb3.areas``
    :param return_to_launch: older spelling: ``True`` is ``end="rtl"``, ``False`` is ``end="none"``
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
    if return_to_launch is not None:
        end = "rtl" if return_to_launch else "none"
    if end not in ENDS:
        raise ValueError(f"unknown mission end {end!r}; choose one of {list(ENDS)}")
    mission = geo.mission
    names = list(geo.names if names is None else names)
    if names and len(names) != mission.n_areas:
        raise ValueError(f"names: {len(names)} names for {mission.n_areas} areas")
    if waypoints is None:
        waypoints = plan.info.get("waypoints")
        if waypoints is None:
            waypoints = plan.waypoints(mission)
    path = dedupe_path(waypoints)
    lonlat = geo.frame.unit_to_lonlat(path)
    lat0, lon0 = (float(lonlat[0, 1]), float(lonlat[0, 0])) if home is None else check_home(home)
    items: list[dict] = []

    def add(command: int, frame: int, params: list, alt: float | None = None) -> None:
        items.append(_item(len(items) + 1, command, frame, params, alt))

    if takeoff:
        # PX4: param1 = minimum pitch, param4 = yaw (NaN: keep); ArduPilot ignores them for copters
        add(
            MAV_CMD_NAV_TAKEOFF,
            MAV_FRAME_GLOBAL_RELATIVE_ALT,
            [0, 0, 0, None, lat0, lon0, altitude],
            altitude,
        )
    if speed is not None:
        # param1 speed type 1 = ground speed; param3 throttle -1 = no change
        add(MAV_CMD_DO_CHANGE_SPEED, MAV_FRAME_MISSION, [1, speed, -1, 0, 0, 0, 0])
    first_waypoint = len(items) + 1
    for lon, lat in lonlat.tolist():
        add(
            MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL_RELATIVE_ALT, [0, 0, 0, None, lat, lon, altitude], altitude
        )
    if end == "rtl":
        add(MAV_CMD_NAV_RETURN_TO_LAUNCH, MAV_FRAME_MISSION, [0] * 7)
    elif end == "land":
        # param1 abort altitude 0 (default), param2 precision-land mode 0 (off), param4 yaw NaN
        add(MAV_CMD_NAV_LAND, MAV_FRAME_GLOBAL_RELATIVE_ALT, [0, 0, 0, None, lat0, lon0, 0], 0.0)
    entries = mode_geometry(mission, "mission")[0][plan.order, plan.corners, plan.patterns]
    starts = _area_starts(path, entries)
    areas = [
        {
            "visit": t + 1,
            "area": int(i),
            "name": names[int(i)] if names else None,
            "doJumpId": first_waypoint + start,
        }
        for t, (i, start) in enumerate(zip(plan.order.tolist(), starts))
    ]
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
            "plannedHomePosition": [lat0, lon0, 0],
            "vehicleType": VEHICLE_TYPES[vehicle],
            "version": 2,
        },
        "rallyPoints": {"points": [], "version": 2},
        "rfSb3": {"areas": areas},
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
