"""GeoJSON mission -> plan -> QGroundControl file: waypoints in the areas, path length = plan cost."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pytest

from envs import plan_cost
from rf_sb3.io import plan_to_qgc, qgc_waypoints, read_geojson, write_qgc_plan
from rf_sb3.io.frame import radii_of_curvature
from rf_sb3.planner import Planner

DATA = Path(__file__).parent / "data"
FIELDS = DATA / "fields_zurich.geojson"


@pytest.fixture(scope="module")
def planned():
    geo = read_geojson(FIELDS)
    plan = Planner(method="local_search", cost_model="mission").plan(geo.mission, refine="mode_dp")
    return geo, plan


def _inside_convex(point: np.ndarray, poly: np.ndarray, tol: float) -> bool:
    """Inside or on a convex polygon of either orientation (signed distance to every edge line)."""
    e = np.roll(poly, -1, axis=0) - poly
    cross = e[:, 0] * (point[1] - poly[:, 1]) - e[:, 1] * (point[0] - poly[:, 0])
    dist = cross / np.linalg.norm(e, axis=1)
    return bool(np.all(dist >= -tol) or np.all(dist <= tol))


def _geodesic_length(latlon: np.ndarray) -> float:
    """Sum of leg lengths on the WGS84 ellipsoid, each leg flat at its own mid-latitude.

    Independent of the GeoFrame's center; for legs of at most a few km the error is far below 1e-5.
    """
    total = 0.0
    for (la1, lo1), (la2, lo2) in itertools.pairwise(latlon):
        mid = (la1 + la2) / 2
        m, n = radii_of_curvature(mid)
        dx = n * np.cos(np.radians(mid)) * np.radians(lo2 - lo1)
        dy = m * np.radians(la2 - la1)
        total += float(np.hypot(dx, dy))
    return total


def test_qgc_round_trip(planned, tmp_path: Path) -> None:
    geo, plan = planned
    out = tmp_path / "mission.plan"
    write_qgc_plan(out, geo, plan, altitude=60.0, speed=7.5)
    doc = json.loads(out.read_text())

    assert doc["fileType"] == "Plan" and doc["version"] == 1 and doc["groundStation"] == "QGroundControl"
    assert set(doc["mission"]) >= {
        "items",
        "plannedHomePosition",
        "cruiseSpeed",
        "hoverSpeed",
        "firmwareType",
        "vehicleType",
        "version",
    }
    assert "geoFence" in doc and "rallyPoints" in doc
    items = doc["mission"]["items"]
    assert items[0]["command"] == 22 and items[0]["params"][6] == 60.0  # takeoff to the altitude
    assert items[1]["command"] == 178 and items[1]["params"][1] == 7.5
    assert items[-1]["command"] == 20  # return to launch
    assert [it["doJumpId"] for it in items] == list(range(1, len(items) + 1))
    nav = [it for it in items if it["command"] == 16]
    assert all(it["type"] == "SimpleItem" and it["frame"] == 3 and it["autoContinue"] for it in nav)
    assert all(it["params"][6] == 60.0 for it in nav)

    latlonalt = qgc_waypoints(doc)
    assert len(latlonalt) == len(nav) > 2 * geo.mission.n_areas
    assert doc["mission"]["plannedHomePosition"][:2] == list(latlonalt[0, :2])  # default home

    # every waypoint lies inside or on one of the source polygons (lon/lat -> the same local plane)
    src = json.loads(FIELDS.read_text())
    polys = [
        geo.frame.lonlat_to_local(np.array(f["geometry"]["coordinates"][0][:-1])) for f in src["features"]
    ]
    local = geo.frame.lonlat_to_local(latlonalt[:, [1, 0]])
    outside = [j for j, p in enumerate(local) if not any(_inside_convex(p, poly, tol=1e-6) for poly in polys)]
    assert not outside, f"waypoints outside every area: {outside[:5]}"

    # path length = plan cost in cost model "mission" (transit + coverage), scaled to metres
    expected_m = plan_cost(geo.mission, plan, "mission") * geo.frame.metres_per_unit
    same_projection = float(np.linalg.norm(np.diff(local, axis=0), axis=1).sum())
    assert same_projection == pytest.approx(expected_m, rel=1e-9)
    assert _geodesic_length(latlonalt[:, :2]) == pytest.approx(expected_m, rel=1e-3)


def test_each_area_path_lies_in_its_own_area(planned) -> None:
    from envs import coverage_waypoints

    geo, plan = planned
    m = geo.mission
    for i, k, z in zip(plan.order, plan.corners, plan.patterns):
        pts = coverage_waypoints(m.corners[i], int(k), int(z), m.sweep_width)
        assert all(_inside_convex(p, m.corners[i], tol=1e-12) for p in pts)


def test_options_and_rtl(planned) -> None:
    geo, plan = planned
    doc = plan_to_qgc(
        geo, plan, vehicle="fixed_wing", firmware="ardupilot", return_to_launch=True, speed=20.0
    )
    assert doc["mission"]["vehicleType"] == 1 and doc["mission"]["firmwareType"] == 3
    assert doc["mission"]["cruiseSpeed"] == 20.0
    assert doc["mission"]["items"][-1]["command"] == 20
    bare = plan_to_qgc(geo, plan, takeoff=False, end="none")
    assert all(it["command"] == 16 for it in bare["mission"]["items"])


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"altitude": -5.0}, "altitude must be a positive number"),
        ({"altitude": float("nan")}, "altitude must be a positive number"),
        ({"speed": 0}, "speed must be a positive number"),
        ({"vehicle": "boat"}, "unknown vehicle"),
        ({"firmware": "x"}, "unknown firmware"),
    ],
)
def test_bad_options_write_no_file(planned, tmp_path: Path, options: dict, message: str) -> None:
    geo, plan = planned
    out = tmp_path / "bad.plan"
    with pytest.raises(ValueError, match=message):
        write_qgc_plan(out, geo, plan, **options)
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []  # no temporary file left either
