"""GeoJSON missions: projection, normalization, and a clear error (and no file) for every bad input."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest

from rf_sb3.io import GeoFrame, mission_to_geojson, parse_geojson, read_geojson
from rf_sb3.io.frame import radii_of_curvature
from rf_sb3.io.geojson import DEFAULT_SWEEP_WIDTH_M, GeoJSONWarning

DATA = Path(__file__).parent / "data"
FIELDS = DATA / "fields_zurich.geojson"


def test_fixture_reads_into_the_unit_square_with_the_scale_kept() -> None:
    geo = read_geojson(FIELDS)
    m = geo.mission
    assert m.n_areas == 8 and m.n_corners == 4
    assert np.all(m.corners >= 0.0) and np.all(m.corners <= 1.0)
    # the longer side of the bounding box spans 1 - 2 * margin of the square
    span = m.corners.reshape(-1, 2).max(axis=0) - m.corners.reshape(-1, 2).min(axis=0)
    assert span.max() == pytest.approx(0.96, rel=1e-12)
    assert geo.sweep_width_m == 25.0  # from the collection's properties
    assert m.sweep_width == pytest.approx(25.0 / geo.frame.metres_per_unit)
    assert geo.labels[0] == "feature 0 (id 'north-meadow')"


def test_areas_keep_their_metric_size() -> None:
    """The 'orchard' is a 180 m x 180 m square; the frame must give it back in metres."""
    geo = read_geojson(FIELDS)
    i = next(k for k, p in enumerate(geo.properties) if p["id"] == "orchard")
    side = np.linalg.norm(np.diff(geo.frame.unit_to_local(geo.mission.corners[i]), axis=0), axis=1)
    # the fixture was made on a sphere of radius 6371 km; the frame uses WGS84 radii (about 0.3 % apart)
    assert np.allclose(side, 180.0, rtol=5e-3)


def test_frame_round_trip_and_distances() -> None:
    frame = GeoFrame.fit(np.array([[8.50, 47.35], [8.60, 47.45]]))
    pts = np.array([[8.52, 47.36], [8.58, 47.44], [8.55, 47.40]])
    back = frame.unit_to_lonlat(frame.lonlat_to_unit(pts))
    assert np.abs(back - pts).max() < 1e-11
    # one degree of latitude at the center is M(lat0) * pi / 180 metres
    m0, _ = radii_of_curvature(frame.lat0)
    d = frame.lonlat_to_local(np.array([[frame.lon0, frame.lat0 + 0.01]]))[0]
    assert d[1] == pytest.approx(m0 * np.radians(0.01), rel=1e-12)
    assert 0.0 < frame.scale_error() < 2e-3
    assert GeoFrame.from_dict(frame.to_dict()) == frame


def test_frame_across_the_antimeridian() -> None:
    pts = np.array([[179.99, -16.0], [-179.99, -16.01]])
    frame = GeoFrame.fit(pts)
    uv = frame.lonlat_to_unit(pts)
    assert np.all((uv >= 0) & (uv <= 1))
    assert frame.metres_per_unit < 5_000  # 0.02 degrees of longitude, not 360
    assert np.abs(frame.unit_to_lonlat(uv) - pts).max() < 1e-9


def _square(lon: float, lat: float, name: str, d: float = 0.002) -> dict:
    ring = [[lon, lat], [lon + d, lat], [lon + d, lat + d], [lon, lat + d], [lon, lat]]
    return {
        "type": "Feature",
        "properties": {"name": name},
        "geometry": {"type": "Polygon", "coordinates": [ring]},
    }


def test_large_extent_warns_about_projection_error() -> None:
    doc = json.loads(FIELDS.read_text())
    # four fields spread along 1.5 degrees (none far from the others: each gap is under their extent)
    doc["features"] = [_square(8.0 + 0.5 * i, 47.0 + 0.5 * i, f"f{i}", d=0.01) for i in range(4)]
    with pytest.warns(UserWarning, match="distance error"):
        parse_geojson(doc)


def test_default_and_explicit_sweep_width() -> None:
    doc = json.loads(FIELDS.read_text())
    del doc["properties"]
    geo = parse_geojson(doc)
    assert geo.sweep_width_m == DEFAULT_SWEEP_WIDTH_M == 30.0 and geo.sweep_width_from == "default"
    assert geo.mission.sweep_width == pytest.approx(30.0 / geo.frame.metres_per_unit)
    geo = parse_geojson(doc, sweep_width_m=10.0)
    assert geo.sweep_width_from == "sweep_width_m"
    assert geo.mission.sweep_width == pytest.approx(10.0 / geo.frame.metres_per_unit)
    with pytest.raises(ValueError, match="sweep_width_m must be a positive number"):
        parse_geojson(doc, sweep_width_m=-1.0)
    with pytest.raises(ValueError, match=r"feature 0 \(id 'north-meadow'\): a sweep width of 0.01 m needs"):
        parse_geojson(doc, sweep_width_m=0.01)


def test_sweep_width_is_physical_not_a_fraction_of_the_extent() -> None:
    """A zone 15 km away (20 times the others' extent) must not change the footprint of every field:
    it used to be 1 % of the mission's extent."""
    near = [_square(8.54 + 0.004 * i, 47.40, f"zone-{i}") for i in range(3)]
    doc = {"type": "FeatureCollection", "features": near}
    wide = {"type": "FeatureCollection", "features": [*near, _square(8.54, 47.535, "zone-north")]}
    geo, geo_wide = parse_geojson(doc), parse_geojson(wide)
    assert geo_wide.mission.n_areas == 4 and geo_wide.frame.metres_per_unit > 10 * geo.frame.metres_per_unit
    assert geo.sweep_width_m == geo_wide.sweep_width_m == DEFAULT_SWEEP_WIDTH_M


def test_swapped_feature_is_named_and_the_rest_still_plans() -> None:
    """Longitude and latitude swapped in one small zone: the warning names it (not a valid zone) and
    the other zones are planned in a frame of their own extent; an error with strict."""
    zones = [_square(8.54 + 0.003 * i, 47.40 + 0.001 * i, f"zone-{i + 1}", d=0.0005) for i in range(5)]
    ring = zones[3]["geometry"]["coordinates"][0]
    zones[3]["geometry"]["coordinates"][0] = [[lat, lon] for lon, lat in ring]
    doc = {"type": "FeatureCollection", "features": zones}
    with pytest.warns(GeoJSONWarning) as caught:
        geo = parse_geojson(doc, sweep_width_m=5.0)
    messages = [str(w.message) for w in caught]
    assert (
        len(messages) == 1 and "feature 3 (name 'zone-4') lies" in messages[0] and "left out" in messages[0]
    )
    assert geo.mission.n_areas == 4 and geo.skipped == ("feature 3 (name 'zone-4')",)
    assert geo.names == ("zone-1", "zone-2", "zone-3", "zone-5")
    assert geo.labels[3] == "feature 4 (name 'zone-5')"  # labels keep the file's feature index
    assert geo.frame.metres_per_unit < 2_000  # the frame fits the planned zones only
    with pytest.raises(ValueError, match=r"feature 3 \(name 'zone-4'\) lies .*--strict"):
        parse_geojson(doc, sweep_width_m=5.0, strict=True)


def test_polar_mission_is_refused() -> None:
    ring = [[10.0, 85.0], [10.1, 85.0], [10.1, 85.1], [10.0, 85.1], [10.0, 85.0]]
    doc = {
        "type": "FeatureCollection",
        "features": [{"type": "Feature", "geometry": {"type": "Polygon", "coordinates": [ring]}}],
    }
    with pytest.raises(ValueError, match="too near a pole"):
        parse_geojson(doc, source="polar.geojson")


def test_nonconvex_is_an_error_unless_hull_or_box() -> None:
    path = DATA / "nonconvex_fields.geojson"
    with pytest.raises(ValueError, match=r"feature 0 \(id 'L-west'\): not convex"):
        read_geojson(path)
    hull = read_geojson(path, shape="hull")
    assert hull.mission.n_corners == 5  # an L's hull drops its inner corner
    assert hull.hulled == tuple(lab for lab in hull.labels if "L-" in lab) and len(hull.hulled) >= 1
    box = read_geojson(path, shape="box")
    assert box.mission.n_corners == 4 and box.hulled == ()
    assert read_geojson(FIELDS, shape="hull").hulled == ()  # convex fields are planned as they are
    # hull and box cover the original L (a superset): areas grow in that order
    area = lambda c: 0.5 * abs(np.sum(c[:, 0] * np.roll(c[:, 1], -1) - np.roll(c[:, 0], -1) * c[:, 1]))  # noqa: E731
    assert area(hull.mission.corners[0]) < area(box.mission.corners[0])


def test_collinear_vertices_are_dropped() -> None:
    doc = json.loads(FIELDS.read_text())
    ring = doc["features"][2]["geometry"]["coordinates"][0]
    a, b = np.array(ring[0]), np.array(ring[1])
    ring.insert(1, ((a + b) / 2).tolist())  # a midpoint on the first edge
    geo = parse_geojson(doc)
    assert geo.mission.n_corners == 4


BAD = [
    ("bad_not_json.geojson", r"not JSON \(.* line 3"),
    ("bad_not_geojson.json", r"not GeoJSON"),
    ("bad_point.geojson", r"feature 1 \(id 'tower'\): geometry type 'Point' is not supported"),
    ("bad_self_intersecting.geojson", r"feature 1 \(id 'bowtie'\): self-intersecting"),
    ("bad_empty_polygon.geojson", r"feature 1 \(id 'nothing'\): empty polygon"),
    ("bad_zero_area.geojson", r"feature 1 \(id 'line'\): empty polygon: zero area"),
    ("bad_missing_coordinates.geojson", r"feature 1 \(id 'nocoords'\): Polygon has no 'coordinates'"),
    (
        "bad_missing_coordinate_value.geojson",
        r"feature 1 \(id 'half'\): position 2 must be \[longitude, latitude\]",
    ),
    ("bad_hole.geojson", r"feature 1 \(id 'donut'\): polygon has 1 hole"),
    ("bad_overlap.geojson", r"feature 0 \(id 'good'\) overlaps feature 1 \(id 'over'\)"),
]


@pytest.mark.parametrize(("name", "message"), BAD)
def test_bad_file_gives_a_clear_error(name: str, message: str) -> None:
    with pytest.raises(ValueError, match=message) as info:
        read_geojson(DATA / name)
    assert name in str(info.value)  # the file is named too


def _collection(*geometries: object) -> dict:
    return {
        "type": "FeatureCollection",
        "features": [{"type": "Feature", "properties": {}, "geometry": g} for g in geometries],
    }


GOOD_RING = [[8.5, 47.4], [8.501, 47.4], [8.501, 47.401], [8.5, 47.401], [8.5, 47.4]]


@pytest.mark.parametrize(
    ("doc", "message"),
    [
        (
            {"type": "Feature", "geometry": None},
            r"expected a GeoJSON 'FeatureCollection', got type 'Feature'",
        ),
        ({"type": "FeatureCollection", "features": []}, r"has no features"),
        ({"type": "FeatureCollection"}, r"no 'features' list"),
        (_collection(None), r"feature 0: has no geometry"),
        (
            _collection({"type": "MultiPolygon", "coordinates": [[GOOD_RING]]}),
            r"feature 0: geometry type 'MultiPolygon'",
        ),
        (_collection({"type": "Polygon", "coordinates": [[]]}), r"feature 0: empty polygon"),
        (
            _collection({"type": "Polygon", "coordinates": [GOOD_RING[:2] + GOOD_RING[:1]]}),
            r"feature 0: empty polygon",
        ),
        (
            _collection(
                {"type": "Polygon", "coordinates": [[[47.4, 8.5], [47.4, 98.0], [47.5, 8.6], [47.4, 8.5]]]}
            ),
            r"feature 0: position 1 .* is not longitude/latitude",
        ),
        (
            _collection(
                {"type": "Polygon", "coordinates": [[[8.5, 47.4], [8.6, None], [8.6, 47.5], [8.5, 47.4]]]}
            ),
            r"feature 0: position 1 has a missing or non-numeric coordinate",
        ),
        ([1, 2, 3], r"not GeoJSON"),
    ],
)
def test_bad_documents(doc: object, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        parse_geojson(doc)


def test_missing_file() -> None:
    with pytest.raises(ValueError, match="no such file"):
        read_geojson(DATA / "does_not_exist.geojson")


def test_mission_geojson_round_trip() -> None:
    geo = read_geojson(FIELDS)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        again = parse_geojson(mission_to_geojson(geo))
    assert again.sweep_width_m == geo.sweep_width_m
    # the same polygons in lon/lat (frames are both fitted to the same points)
    a = geo.frame.unit_to_lonlat(geo.mission.corners)
    b = again.frame.unit_to_lonlat(again.mission.corners)
    assert np.abs(a - b).max() < 1e-10


# --------------------------------------------------------------------------- input limits
def _square_feature(lon: float, lat: float, d: float = 0.001, positions: int = 5) -> dict:
    ring = [[lon, lat], [lon + d, lat], [lon + d, lat + d], [lon, lat + d]]
    ring += [[lon, lat]] * (positions - len(ring))
    return {"type": "Feature", "geometry": {"type": "Polygon", "coordinates": [ring]}, "properties": {}}


def test_oversized_geojson_is_refused_before_it_is_built(tmp_path, monkeypatch) -> None:
    """Feature and vertex counts and the file size are bounded, each with a clear error."""
    from rf_sb3.io import geojson as gj

    many = {"type": "FeatureCollection", "features": [_square_feature(8.5, 47.3)] * (gj.MAX_FEATURES + 1)}
    with pytest.raises(ValueError, match=r"20,001 features, more than the 20,000 areas"):
        parse_geojson(many)
    long_ring = {"type": "FeatureCollection", "features": [_square_feature(8.5, 47.3, positions=10_001)]}
    with pytest.raises(ValueError, match=r"feature 0.*10,001 positions, more than 10,000; simplify"):
        parse_geojson(long_ring)
    monkeypatch.setattr(gj, "MAX_POSITIONS", 12)
    three = {
        "type": "FeatureCollection",
        "features": [_square_feature(8.5 + i * 0.01, 47.3) for i in range(3)],
    }
    with pytest.raises(ValueError, match=r"more than 12 positions in all \(at feature 2"):
        parse_geojson(three)
    path = tmp_path / "big.geojson"
    path.write_text(json.dumps(three))
    monkeypatch.setattr(gj, "MAX_JSON_BYTES", 100)
    with pytest.raises(ValueError, match=r"big\.geojson: 0 MiB, over the 0 MiB limit"):
        gj.load_json(path)
    from rf_sb3.io.project import read_project_json

    with pytest.raises(ValueError, match="over the 0 MiB limit"):
        read_project_json(path)
    monkeypatch.setattr(gj, "MAX_JSON_BYTES", 64 * 2**20)
    (tmp_path / "deep.json").write_text("[" * 200_000 + "]" * 200_000)
    with pytest.raises(ValueError, match=r"deep\.json: not JSON"):
        gj.load_json(tmp_path / "deep.json")
