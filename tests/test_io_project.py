"""Project plan JSON and GeoJSON plan output; atomic writes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from envs import make_missions, make_plan
from rf_sb3.io import (
    atomic_path,
    plan_to_geojson,
    read_geojson,
    read_project_json,
    write_plan_geojson,
    write_project_json,
)
from rf_sb3.planner import Planner

DATA = Path(__file__).parent / "data"


def test_project_json_round_trip(tmp_path: Path) -> None:
    geo = read_geojson(DATA / "fields_zurich.geojson")
    plan = Planner(method="two_stage", cost_model="mission").plan(geo.mission)
    out = tmp_path / "plan.json"
    write_project_json(out, geo.mission, plan, geo.frame)
    mission, again, frame = read_project_json(out)
    assert mission == geo.mission and frame == geo.frame
    assert np.array_equal(again.order, plan.order) and again.cost == pytest.approx(plan.cost, rel=1e-12)
    doc = json.loads(out.read_text())
    assert doc["plan"]["info"]["method"] == "two_stage"
    assert doc["length_m"] == pytest.approx(plan.cost * frame.metres_per_unit, rel=1e-9)
    assert len(doc["waypoints_lonlat"]) == len(doc["waypoints"])


def test_project_json_without_frame(tmp_path: Path) -> None:
    m = make_missions("paper", 6, 1, seed=3)[0]
    plan = make_plan(m, np.arange(6), np.zeros(6, int), np.zeros(6, int))
    out = tmp_path / "p.json"
    write_project_json(out, m, plan)
    mission, again, frame = read_project_json(out)
    assert frame is None and mission == m and again.cost == plan.cost


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d.update(format="other"), "not an rf-sb3 plan file"),
        (lambda d: d["plan"].update(order=[0, 0, 1, 2, 3, 4]), "visits area 0 2 times"),
        (lambda d: d["plan"].update(cost=123.0), "disagrees with the geometry"),
        (lambda d: d["mission"].pop("corners"), "missing or malformed field"),
    ],
)
def test_corrupt_project_json(tmp_path: Path, edit, message: str) -> None:
    m = make_missions("paper", 6, 1, seed=3)[0]
    out = tmp_path / "p.json"
    write_project_json(out, m, make_plan(m, np.arange(6), np.zeros(6, int), np.zeros(6, int)))
    doc = json.loads(out.read_text())
    edit(doc)
    out.write_text(json.dumps(doc))
    with pytest.raises(ValueError, match=message):
        read_project_json(out)


def test_plan_geojson(tmp_path: Path) -> None:
    geo = read_geojson(DATA / "fields_zurich.geojson")
    plan = Planner(method="nearest", cost_model="mission").plan(geo.mission)
    doc = plan_to_geojson(geo, plan)
    path, *areas = doc["features"]
    assert path["geometry"]["type"] == "LineString"
    assert path["properties"]["length_m"] == pytest.approx(path["properties"]["cost_m"], rel=1e-9)
    assert len(areas) == geo.mission.n_areas
    assert sorted(a["properties"]["visit"] for a in areas) == list(range(1, 9))
    first = areas[0]["properties"]
    assert first["source_id"] == geo.properties[plan.order[0]]["id"]
    assert path["geometry"]["coordinates"][0] == pytest.approx(first["entry"], abs=1e-12)
    out = tmp_path / "plan.geojson"
    write_plan_geojson(out, geo, plan)
    assert json.loads(out.read_text()) == json.loads(json.dumps(doc))


def test_atomic_path_leaves_nothing_on_error(tmp_path: Path) -> None:
    target = tmp_path / "out.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("boom")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]
    with pytest.raises(ValueError, match="does not exist"), atomic_path(tmp_path / "nope" / "x.txt"):
        pass
