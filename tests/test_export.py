"""Exports a pilot can fly: takeoff/return items, home, names, suspicious input, ``rf-sb3 export``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from envs import mode_geometry
from rf_sb3.cli import main
from rf_sb3.io import read_geojson, read_project
from rf_sb3.viz import plan_figure

DATA = Path(__file__).parent / "data"
FIELDS = DATA / "fields_zurich.geojson"
NAMES = {f["properties"]["name"] for f in json.loads(FIELDS.read_text())["features"]}
PLAN = ["--method", "two_stage"]
# QGroundControl plan file, version 1 (docs: "Plan File Format"): MAV_CMD numbers used here
MAV_CMD = {
    16: "NAV_WAYPOINT",
    20: "NAV_RETURN_TO_LAUNCH",
    21: "NAV_LAND",
    22: "NAV_TAKEOFF",
    178: "DO_CHANGE_SPEED",
}
NAV_WITH_POSITION = {16, 21, 22}


def check_qgc_plan_format(doc: dict) -> None:
    """The documented QGroundControl plan file layout (version 1, mission version 2, SimpleItems)."""
    assert doc["fileType"] == "Plan" and doc["version"] == 1 and doc["groundStation"] == "QGroundControl"
    assert doc["geoFence"]["version"] == 2 and doc["rallyPoints"]["version"] == 2
    mission = doc["mission"]
    assert mission["version"] == 2
    assert mission["firmwareType"] in (0, 3, 12) and mission["vehicleType"] in (1, 2)
    assert all(isinstance(mission[k], (int, float)) for k in ("cruiseSpeed", "hoverSpeed"))
    home = mission["plannedHomePosition"]
    assert len(home) == 3 and -90 <= home[0] <= 90 and -180 <= home[1] <= 180
    items = mission["items"]
    assert [it["doJumpId"] for it in items] == list(range(1, len(items) + 1))
    for it in items:
        assert it["type"] == "SimpleItem" and it["autoContinue"] is True
        assert it["command"] in MAV_CMD, it["command"]
        assert isinstance(it["frame"], int) and len(it["params"]) == 7
        assert all(p is None or isinstance(p, (int, float)) for p in it["params"])
        if it["command"] in NAV_WITH_POSITION:
            assert it["frame"] == 3 and it["AltitudeMode"] == 1 and it["Altitude"] == it["params"][6]
            assert -90 <= it["params"][4] <= 90 and -180 <= it["params"][5] <= 180


@pytest.mark.parametrize(("firmware", "code"), [("px4", 12), ("ardupilot", 3)])
def test_plan_has_takeoff_home_and_return_for_both_firmwares(tmp_path, capsys, firmware, code):
    out = tmp_path / "m.plan"
    home = "47.4005,8.5370"
    argv = ["plan", str(FIELDS), "--out", str(out), *PLAN, "--firmware", firmware, "--altitude", "35"]
    assert main([*argv, "--home", home]) == 0
    doc = json.loads(out.read_text())
    check_qgc_plan_format(doc)
    m = doc["mission"]
    assert m["firmwareType"] == code and m["plannedHomePosition"] == [47.4005, 8.537, 0]
    items = m["items"]
    assert items[0]["command"] == 22 and items[0]["params"][4:7] == [47.4005, 8.537, 35.0]
    assert items[-1]["command"] == 20
    assert {it["params"][6] for it in items if it["command"] == 16} == {35.0}
    assert main([*argv, "--end", "land"]) == 0  # default home: the path's first point, said on stderr
    assert "note: home" in capsys.readouterr().err
    items = json.loads(out.read_text())["mission"]["items"]
    first_wp = next(it for it in items if it["command"] == 16)
    assert items[-1]["command"] == 21 and items[-1]["params"][4:6] == first_wp["params"][4:6]


def test_field_names_travel_into_every_output(tmp_path):
    plan_file, js, gj = tmp_path / "m.plan", tmp_path / "m.json", tmp_path / "m.geojson"
    assert (
        main(["plan", str(FIELDS), "--out", str(plan_file), "--json", str(js), "--geojson", str(gj), *PLAN])
        == 0
    )
    doc = json.loads(plan_file.read_text())
    areas = doc["rfSb3"]["areas"]
    assert {a["name"] for a in areas} == NAMES and [a["visit"] for a in areas] == list(range(1, 9))
    geo = read_geojson(FIELDS)
    saved = read_project(js)
    assert saved.names == geo.names and set(saved.names) == NAMES
    entries = mode_geometry(saved.mission, "mission")[0][
        saved.plan.order, saved.plan.corners, saved.plan.patterns
    ]
    items = {it["doJumpId"]: it for it in doc["mission"]["items"]}
    for a, entry in zip(areas, entries):  # doJumpId points at the area's entry waypoint
        item = items[a["doJumpId"]]
        lon, lat = geo.frame.unit_to_lonlat(entry)
        assert item["command"] == 16 and item["params"][4:6] == pytest.approx([lat, lon], abs=1e-9)
    gj_names = {f["properties"].get("name") for f in json.loads(gj.read_text())["features"][1:]}
    assert gj_names == NAMES
    fig = plan_figure(saved.mission, saved.plan, saved.frame, names=saved.names)
    drawn = {t.get_text() for t in fig.axes[0].texts}
    assert drawn >= NAMES  # the PNG shows the names


def test_export_writes_a_saved_plan_unchanged(tmp_path, capsys):
    js, direct, exported = tmp_path / "p.json", tmp_path / "direct.plan", tmp_path / "exported.plan"
    flight = ["--firmware", "ardupilot", "--altitude", "42", "--speed", "7", "--home", "47.4,8.53"]
    assert main(["plan", str(FIELDS), "--json", str(js), "--out", str(direct), *PLAN, *flight]) == 0
    png = tmp_path / "p.png"
    assert main(["export", str(js), "--out", str(exported), "--png", str(png), *flight]) == 0
    assert json.loads(exported.read_text()) == json.loads(direct.read_text())
    assert png.stat().st_size > 20_000
    saved = read_project(js)
    waypoints = np.array(
        [
            it["params"][4:6]
            for it in json.loads(exported.read_text())["mission"]["items"]
            if it["command"] == 16
        ]
    )
    stored = saved.frame.unit_to_lonlat(saved.waypoints)[:, ::-1]
    assert len(waypoints) <= len(stored)  # repeated points are written once
    assert np.allclose(waypoints[0], stored[0]) and np.allclose(waypoints[-1], stored[-1])
    gj = tmp_path / "e.geojson"
    assert main(["export", str(js), "--out", str(gj)]) == 0
    line = json.loads(gj.read_text())["features"][0]["geometry"]["coordinates"]
    assert np.allclose(np.array(line), saved.frame.unit_to_lonlat(saved.waypoints))
    capsys.readouterr()
    bad = tmp_path / "bad.plan"
    assert main(["export", str(js), "--out", str(bad), "--home", "95,8"]) == 2
    assert "--home 95,8: a latitude in [-90, 90]" in capsys.readouterr().err and not bad.exists()
    assert main(["export", str(tmp_path / "missing.json"), "--out", str(bad)]) == 2
    assert "no such file" in capsys.readouterr().err and not bad.exists()


def _variant(tmp_path: Path, change) -> Path:
    doc = json.loads(FIELDS.read_text())
    change(doc["features"])
    path = tmp_path / "variant.geojson"
    path.write_text(json.dumps(doc))
    return path


def _swap_lonlat(features):
    ring = features[3]["geometry"]["coordinates"][0]
    features[3]["geometry"]["coordinates"][0] = [[lat, lon] for lon, lat in ring]


def _open_ring(features):
    features[2]["geometry"]["coordinates"][0].pop()


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (_swap_lonlat, "feature 3 (id 'east-field') lies"),
        (_open_ring, "the exterior ring is not closed"),
    ],
    ids=["swapped-lon-lat", "unclosed-ring"],
)
def test_suspicious_features_warn_or_fail_with_strict(tmp_path, capsys, change, message):
    src = _variant(tmp_path, change)
    out = tmp_path / "m.plan"
    assert main(["plan", str(src), "--out", str(out), *PLAN]) == 0
    err = capsys.readouterr().err
    assert f"warning: {src}: " in err and message in err
    assert err.count("warning: ") == 1  # only the suspicious feature is named
    names = {a["name"] for a in json.loads(out.read_text())["rfSb3"]["areas"]}
    # a far feature is left out; the rest of the mission is planned
    assert names == (NAMES - {"east-field"} if change is _swap_lonlat else NAMES)
    out.unlink()
    assert main(["plan", str(src), "--out", str(out), *PLAN, "--strict"]) == 2
    err = capsys.readouterr().err
    assert message in err and "--strict" in err and not out.exists()


def test_plan_summary_states_width_length_and_time(tmp_path, capsys):
    """The summary says the sweep width and where it came from, the flown km and the time at --speed."""
    out = tmp_path / "m.plan"
    assert main(["plan", str(FIELDS), "--out", str(out), *PLAN, "--speed", "6"]) == 0
    stdout = capsys.readouterr().out
    length_m = float(stdout.split("path ")[1].split(" m,")[0])
    assert "sweep width 25 m (the file's properties.sweep_width_m)" in stdout
    assert f"flown length {length_m / 1000:.2f} km, about {length_m / 6 / 60:.0f} min at 6 m/s" in stdout
    assert main(["plan", str(FIELDS), "--out", str(out), *PLAN, "--sweep-width", "12"]) == 0
    stdout = capsys.readouterr().out
    assert "sweep width 12 m (--sweep-width)" in stdout and "at 5 m/s (multirotor default" in stdout


@pytest.mark.parametrize("option", [["--speed", "0"], ["--sweep-width", "-3"]])
def test_bad_speed_or_width_is_one_error_line_and_no_file(tmp_path, capsys, option):
    out = tmp_path / "m.plan"
    assert main(["plan", str(FIELDS), "--out", str(out), *PLAN, *option]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("rf-sb3 plan: error: ") and not out.exists()


def test_picture_home_is_the_plans_home():
    """The picture marks the home the .plan uses: --home, else the path's first point."""
    import argparse

    from rf_sb3.cli.export import picture_home
    from rf_sb3.planner import Planner

    geo = read_geojson(FIELDS)
    plan = Planner(method="nearest", cost_model="mission").plan(geo.mission)
    lon, lat = geo.frame.unit_to_lonlat(plan.info["waypoints"][:1])[0]
    assert picture_home(argparse.Namespace(home=None), geo.frame, plan.info["waypoints"]) == (lat, lon)
    given = argparse.Namespace(home="47.3990,8.5350")
    assert picture_home(given, geo.frame, plan.info["waypoints"]) == (47.399, 8.535)
    assert picture_home(given, None, plan.info["waypoints"]) is None


def test_plan_exact_honours_omp_num_threads(monkeypatch):
    import argparse

    from rf_sb3.cli.plan import _make_planner

    args = argparse.Namespace(model=None, method="exact", cost_model="mission", seed=0)
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    assert _make_planner(args).solver_options == {"workers": 1}
    assert _make_planner(argparse.Namespace(**{**vars(args), "method": "local_search"})).solver_options == {}
    monkeypatch.delenv("OMP_NUM_THREADS")
    assert _make_planner(args).solver_options == {}
