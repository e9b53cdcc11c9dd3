"""Mission and plan files: GeoJSON in and out, QGroundControl ``.plan``, the project's JSON.

Every writer is atomic: on any error no output file is left (an existing one is untouched).
"""

from __future__ import annotations

from rf_sb3.io.atomic import atomic_path, write_bytes_atomic, write_text_atomic
from rf_sb3.io.frame import GeoFrame
from rf_sb3.io.geojson import GeoJSONWarning, GeoMission, parse_geojson, read_geojson
from rf_sb3.io.geojson_write import (
    mission_to_geojson,
    plan_to_geojson,
    write_mission_geojson,
    write_plan_geojson,
)
from rf_sb3.io.polygons import SHAPES
from rf_sb3.io.project import SavedPlan, plan_to_project, read_project, read_project_json, write_project_json
from rf_sb3.io.qgc import plan_to_qgc, qgc_waypoints, write_qgc_plan

__all__ = [
    "SHAPES",
    "GeoFrame",
    "GeoJSONWarning",
    "GeoMission",
    "SavedPlan",
    "atomic_path",
    "mission_to_geojson",
    "parse_geojson",
    "plan_to_geojson",
    "plan_to_project",
    "plan_to_qgc",
    "qgc_waypoints",
    "read_geojson",
    "read_project",
    "read_project_json",
    "write_bytes_atomic",
    "write_mission_geojson",
    "write_plan_geojson",
    "write_project_json",
    "write_qgc_plan",
    "write_text_atomic",
]
