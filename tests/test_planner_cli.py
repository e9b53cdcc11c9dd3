"""``rf-sb3 plan``: files written on success, a clear error and no file on bad input."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from envs import make_missions
from rf_sb3.cli import main
from rf_sb3.io import qgc_waypoints, read_geojson, read_project_json

DATA = Path(__file__).parent / "data"
FIELDS = str(DATA / "fields_zurich.geojson")


def test_plan_writes_every_output(tmp_path: Path, capsys) -> None:
    out, png, js, gj = (tmp_path / n for n in ("m.plan", "m.png", "m.json", "m.geojson"))
    rc = main(
        [
            *["plan", FIELDS, "--out", str(out), "--png", str(png), "--json", str(js), "--geojson", str(gj)],
            *["--method", "two_stage", "--altitude", "40", "--speed", "6", "--refine", "mode_dp"],
        ]
    )
    assert rc == 0
    said = capsys.readouterr().out
    assert "planned 8 areas with two_stage" in said and f"wrote {out}" in said
    doc = json.loads(out.read_text())
    assert [it["command"] for it in doc["mission"]["items"][:2]] == [22, 178]  # takeoff, speed
    assert set(qgc_waypoints(doc)[:, 2]) == {40.0}
    mission, plan, frame = read_project_json(js)
    assert mission.n_areas == 8 and frame is not None and plan.cost_model == "mission"
    assert json.loads(gj.read_text())["features"][0]["geometry"]["type"] == "LineString"
    assert png.stat().st_size > 20_000


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("bad_not_json.geojson", "not JSON"),
        ("bad_not_geojson.json", "not GeoJSON"),
        ("bad_point.geojson", "feature 1 (id 'tower'): geometry type 'Point'"),
        ("bad_self_intersecting.geojson", "feature 1 (id 'bowtie'): self-intersecting"),
        ("bad_empty_polygon.geojson", "feature 1 (id 'nothing'): empty polygon"),
        ("bad_zero_area.geojson", "feature 1 (id 'line'): empty polygon: zero area"),
        ("bad_missing_coordinates.geojson", "feature 1 (id 'nocoords'): Polygon has no 'coordinates'"),
        ("bad_missing_coordinate_value.geojson", "feature 1 (id 'half'): position 2"),
        ("bad_hole.geojson", "feature 1 (id 'donut'): polygon has 1 hole"),
        ("bad_overlap.geojson", "overlaps feature 1 (id 'over')"),
        ("nonconvex_fields.geojson", "feature 0 (id 'L-west'): not convex"),
    ],
)
def test_bad_input_gives_its_error_and_writes_nothing(
    tmp_path: Path, capsys, name: str, message: str
) -> None:
    outs = tmp_path / "out"
    outs.mkdir()
    args = ["plan", str(DATA / name), "--out", str(outs / "m.plan"), "--png", str(outs / "m.png")]
    assert main([*args, "--method", "nearest"]) == 2
    err = capsys.readouterr().err
    assert "rf-sb3 plan: error:" in err and message in err
    assert list(outs.iterdir()) == []


def test_nonconvex_with_hull(tmp_path: Path, capsys) -> None:
    out = tmp_path / "m.plan"
    source = DATA / "nonconvex_fields.geojson"
    assert main(["plan", str(source), "--out", str(out), "--shape", "hull"]) == 0
    assert out.exists()
    captured = capsys.readouterr()
    hulled = [
        line for line in captured.out.splitlines() if line.startswith("planned through their convex hull")
    ]
    assert len(hulled) == 1 and "feature 0 (id 'L-west')" in hulled[0]
    concave = [
        line for line in captured.err.splitlines() if "is not convex: planned as its convex hull" in line
    ]
    with pytest.warns(UserWarning, match="is not convex"):
        labels = read_geojson(source, shape="hull").hulled
    assert len(labels) == len(concave) >= 1  # the line names each field warned about
    for label in labels:
        assert label in hulled[0] and any(f": {label} is not convex" in line for line in concave)
    assert main(["plan", str(DATA / "fields_zurich.geojson"), "--out", str(out), "--shape", "hull"]) == 0
    assert "convex hull" not in capsys.readouterr().out  # convex fields: no such line


def test_unit_square_mission_needs_a_place_for_geographic_output(tmp_path: Path, capsys) -> None:
    npz = tmp_path / "m.npz"
    make_missions("paper", 6, 1, seed=0)[0].save(npz)
    out = tmp_path / "m.plan"
    assert main(["plan", str(npz), "--out", str(out), "--method", "nearest"]) == 2
    assert "needs geographic coordinates" in capsys.readouterr().err
    assert not out.exists()
    js = tmp_path / "m.json"
    assert main(["plan", str(npz), "--out", str(js), "--png", str(tmp_path / "m.svg")]) == 0
    rc = main(["plan", str(npz), "--out", str(out), "--origin", "8.5,47.4", "--metres-per-unit", "2000"])
    assert rc == 0
    lat = qgc_waypoints(json.loads(out.read_text()))[:, 0]
    assert 47.39 < lat.min() and lat.max() < 47.41
    # a project plan file is also a mission input (its frame is kept)
    again = tmp_path / "again.plan"
    assert main(["plan", str(js), "--out", str(tmp_path / "again.json")]) == 0
    assert main(["plan", str(js), "--out", str(again)]) == 2  # no frame in that file


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--out", "x.txt"], "unknown suffix"),
        (["--png", "x.bmp"], "picture format"),
        ([], "nothing to write"),
        (["--out", "no/such/dir/x.plan"], "does not exist"),
        (["--out", "x.plan", "--method", "policy"], "no shipped model exists yet"),
        (["--out", "x.plan", "--model", "missing.zip"], "no such model file"),
        (["--out", "x.plan", "--altitude", "-1"], "altitude must be a positive number"),
        (["--out", "x.plan", "--method", "magic"], "unknown method 'magic'"),
    ],
)
def test_bad_options(tmp_path: Path, capsys, monkeypatch, extra: list[str], message: str) -> None:
    monkeypatch.chdir(tmp_path)
    from rf_sb3.models.loading import SHIPPED_MODEL

    if SHIPPED_MODEL.exists() and "policy" in extra:
        pytest.skip("a shipped model exists")
    assert main(["plan", FIELDS, *extra]) == 2
    assert message in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []
