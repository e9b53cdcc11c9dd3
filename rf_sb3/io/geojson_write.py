"""GeoJSON out: plans and missions as ``FeatureCollection`` s in longitude/latitude.

A plan's collection starts with the whole flight path as a ``LineString`` (with the plan's cost
parts in metres), followed by one ``Polygon`` feature per area (visit number, entry corner and
pattern, entry and exit points, coverage length). A mission's collection holds its areas as
planned (after cleaning), readable again by :func:`rf_sb3.io.geojson.parse_geojson`.
"""

from __future__ import annotations

import json
import os

import numpy as np

from envs import PATTERN_NAMES, Plan, mode_geometry
from rf_sb3.io.atomic import write_text_atomic
from rf_sb3.io.frame import GeoFrame
from rf_sb3.io.geojson import GeoMission, feature_name
from rf_sb3.io.project import plan_path


def _ring_lonlat(frame: GeoFrame, poly: np.ndarray) -> list[list[float]]:
    ll = frame.unit_to_lonlat(np.concatenate([poly, poly[:1]]))
    return ll.tolist()


def plan_to_geojson(geo: GeoMission, plan: Plan, waypoints: np.ndarray | None = None) -> dict:
    """The plan as a GeoJSON ``FeatureCollection`` (lon/lat; lengths in metres).

    :param geo: the mission and its frame
    :param plan: a plan of ``geo.mission``
    :param waypoints: ``(W, 2)`` unit-square path; default ``plan.info["waypoints"]`` or
        ``plan.waypoints(mission)``
    """
    mission, frame = geo.mission, geo.frame
    waypoints, length = plan_path(mission, plan, waypoints)
    entries, exits, lengths = mode_geometry(mission, "mission")
    path = {
        "type": "Feature",
        "geometry": {"type": "LineString", "coordinates": frame.unit_to_lonlat(waypoints).tolist()},
        "properties": {
            "kind": "path",
            "length_m": frame.to_metres(length),
            "cost_model": plan.cost_model,
            "cost_m": frame.to_metres(plan.cost),
            "transit_m": frame.to_metres(plan.transit),
            "coverage_m": frame.to_metres(plan.coverage),
            "sweep_width_m": geo.sweep_width_m,
            "method": plan.info.get("method"),
            "order": [int(i) for i in plan.order],
        },
    }
    out = [path]
    for t, (i, k, z) in enumerate(zip(plan.order.tolist(), plan.corners.tolist(), plan.patterns.tolist())):
        src = geo.properties[i] if i < len(geo.properties) else {}
        props = {
            "kind": "area",
            "area": i,
            "visit": t + 1,
            "entry_corner": k,
            "pattern": PATTERN_NAMES[z],
            "entry": frame.unit_to_lonlat(entries[i, k, z]).tolist(),
            "exit": frame.unit_to_lonlat(exits[i, k, z]).tolist(),
            "coverage_m": frame.to_metres(float(lengths[i, k, z])),
            "name": feature_name(src),
            "source_id": src.get("id"),
            "source_properties": src.get("properties", {}),
        }
        out.append(
            {
                "type": "Feature",
                "geometry": {"type": "Polygon", "coordinates": [_ring_lonlat(frame, mission.polygon(i))]},
                "properties": props,
            }
        )
    return {"type": "FeatureCollection", "features": out}


def write_plan_geojson(
    path: str | os.PathLike, geo: GeoMission, plan: Plan, waypoints: np.ndarray | None = None
) -> None:
    """Write :func:`plan_to_geojson` to ``path`` atomically (no file on error)."""
    write_text_atomic(path, json.dumps(plan_to_geojson(geo, plan, waypoints), indent=1, allow_nan=False))


def mission_to_geojson(geo: GeoMission) -> dict:
    """The mission's areas (as planned, after cleaning) as a GeoJSON ``FeatureCollection``."""
    feats = []
    for i, poly in enumerate(geo.mission.polygons()):  # each area's real corners (no padded slots)
        src = geo.properties[i] if i < len(geo.properties) else {}
        feat = {
            "type": "Feature",
            "geometry": {"type": "Polygon", "coordinates": [_ring_lonlat(geo.frame, poly)]},
            "properties": dict(src.get("properties", {})),
        }
        if src.get("id") is not None:
            feat["id"] = src["id"]
        feats.append(feat)
    return {
        "type": "FeatureCollection",
        "properties": {"sweep_width_m": geo.sweep_width_m},
        "features": feats,
    }


def write_mission_geojson(path: str | os.PathLike, geo: GeoMission) -> None:
    """Write :func:`mission_to_geojson` to ``path`` atomically."""
    write_text_atomic(path, json.dumps(mission_to_geojson(geo), indent=1, allow_nan=False))
