"""Areas of different shapes in one mission (issue 26): triangles, hexagons and rectangles together.

Corners are padded to ``K = max K_i`` (slots past ``K_i`` repeat the last corner) and the padded
slots are never modes: every cost here is recomputed independently from the real polygons alone.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import envs
from envs import CoverageRoutingEnv, Mission, coverage_waypoints, make_plan, plan_cost
from envs.geometry import mode_points
from rf_sb3.solvers import solve, solver_names


def _regular(cx: float, cy: float, r: float, k: int, phase: float = 0.1) -> np.ndarray:
    a = phase + 2 * np.pi * np.arange(k) / k
    return np.stack([cx + r * np.cos(a), cy + r * np.sin(a)], axis=1)


TRIANGLE = np.array([[0.05, 0.05], [0.3, 0.08], [0.15, 0.3]])
HEXAGON = _regular(0.7, 0.7, 0.12, 6)
RECTANGLE = np.array([[0.1, 0.6], [0.35, 0.6], [0.35, 0.9], [0.1, 0.9]])
TRIANGLE_2 = np.array([[0.9, 0.1], [0.85, 0.35], [0.6, 0.2]])  # clockwise, not canonical
OCTAGON = _regular(0.45, 0.4, 0.09, 8, phase=0.3)


@pytest.fixture(scope="module")
def mixed() -> Mission:
    return Mission.from_polygons([TRIANGLE, HEXAGON, RECTANGLE, TRIANGLE_2, OCTAGON], sweep_width=0.05)


def path_length(points: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())


def reference_cost(mission: Mission, order, corners, patterns, cost_model: str) -> float:
    """The closed tour's cost from the real polygons and :func:`coverage_waypoints` alone."""
    paths = [
        coverage_waypoints(mission.polygon(int(i)), int(k), int(z), mission.sweep_width)
        for i, k, z in zip(order, corners, patterns)
    ]
    legs = sum(
        float(np.linalg.norm(paths[(t + 1) % len(paths)][0] - paths[t][-1])) for t in range(len(paths))
    )
    return legs + (sum(path_length(p) for p in paths) if cost_model == "mission" else 0.0)


# ---------------------------------------------------------------------------------------- mission
def test_mission_pads_and_masks(mixed: Mission) -> None:
    assert mixed.n_corners == 8 and mixed.padded
    assert mixed.corner_counts.tolist() == [3, 6, 4, 3, 8]
    assert mixed.corner_mask.sum(axis=1).tolist() == [3, 6, 4, 3, 8]
    for i, poly in enumerate(mixed.polygons()):
        assert np.all(mixed.corners[i, len(poly) :] == poly[-1])  # padding repeats the last corner
        np.testing.assert_allclose(mixed.centers[i], poly.mean(axis=0), rtol=0, atol=1e-15)
        first = np.lexsort((poly[:, 0], poly[:, 1]))[0]
        assert first == 0 and envs.geometry.signed_areas(poly) > 0
    # clockwise input put into the convention, same corner set
    assert {tuple(p) for p in mixed.polygon(3)} == {tuple(p) for p in TRIANGLE_2}


def test_mission_padding_checked() -> None:
    good = Mission.from_polygons([TRIANGLE, RECTANGLE])
    corners = np.array(good.corners)
    corners[0, 3] = [0.2, 0.2]
    with pytest.raises(ValueError, match=r"area 0: padded corner slots 3\.\.3 must repeat its last corner"):
        Mission(corners, corner_counts=[3, 4])
    with pytest.raises(ValueError, match=r"area 1: corner count 5 out of range \[3, K=4\]"):
        Mission(good.corners, corner_counts=[3, 5])
    with pytest.raises(ValueError, match="polygon 1: needs shape"):
        Mission.from_polygons([TRIANGLE, RECTANGLE[:2]])
    # a padded zero-length edge must not hide an overlap from the separating-axis test
    with pytest.raises(ValueError, match="area 0 overlaps area 1"):
        Mission.from_polygons([TRIANGLE, TRIANGLE + 0.02, RECTANGLE])


def test_mission_file_round_trip(tmp_path, mixed: Mission) -> None:
    quads = envs.make_missions("paper", 4, 1, seed=0)[0]
    envs.save_missions(tmp_path / "m.npz", [mixed, quads])
    back = envs.load_missions(tmp_path / "m.npz")
    assert back[0] == mixed
    assert back[1].n_corners == 8 and back[1].corner_counts.tolist() == [4] * 4
    np.testing.assert_array_equal(back[1].polygons(), quads.polygons())
    assert back[1].with_corners(8) == back[1]


# --------------------------------------------------------------------------------------- geometry
def test_mode_geometry_equals_each_polygon_alone(mixed: Mission) -> None:
    _, exits, lengths = envs.mode_geometry(mixed, "mission")
    for i, poly in enumerate(mixed.polygons()):
        k = len(poly)
        _, alone_exits, alone_lengths = mode_points(poly, mixed.sweep_width)
        np.testing.assert_array_equal(exits[i, :k], alone_exits)  # padding changes nothing, bit for bit
        np.testing.assert_array_equal(lengths[i, :k], alone_lengths)
        for c in range(k):
            for z in range(envs.N_PATTERNS):
                path = coverage_waypoints(poly, c, z, mixed.sweep_width)
                np.testing.assert_allclose(exits[i, c, z], path[-1], atol=1e-12)
                np.testing.assert_allclose(lengths[i, c, z], path_length(path), rtol=1e-12)


def test_cost_tensor_prices_padded_modes_inf(mixed: Mission) -> None:
    D = envs.mode_cost_tensor(mixed, "mission")
    valid = envs.valid_modes(mixed).reshape(mixed.n_areas, -1)
    _, exits, lengths = envs.mode_geometry(mixed, "mission")
    p = envs.N_PATTERNS
    for i in range(mixed.n_areas):
        for a in range(D.shape[1]):
            for j in range(mixed.n_areas):
                for b in range(D.shape[3]):
                    if not (valid[i, a] and valid[j, b]):
                        assert D[i, a, j, b] == np.inf
                        continue
                    leg = np.linalg.norm(mixed.corners[j, b // p] - exits[i, a // p, a % p])
                    assert D[i, a, j, b] == pytest.approx(leg + lengths[j, b // p, b % p], rel=1e-12)


def test_plan_rejects_a_padded_corner(mixed: Mission) -> None:
    n = mixed.n_areas
    with pytest.raises(ValueError, match=r"'corners'\[0\] = 3 is a padded slot: area 0 has 3 corners"):
        make_plan(mixed, np.arange(n), np.array([3, 0, 0, 0, 0]), np.zeros(n, dtype=int))


def test_plan_waypoints_follow_the_real_polygons(mixed: Mission) -> None:
    order, corners, patterns = np.array([4, 0, 3, 1, 2]), np.array([7, 2, 1, 5, 3]), np.array([2, 0, 1, 2, 1])
    plan = make_plan(mixed, order, corners, patterns, "mission")
    parts = [
        coverage_waypoints(mixed.polygon(i), k, z, mixed.sweep_width)
        for i, k, z in zip(order, corners, patterns)
    ]
    expected = np.concatenate([*parts, parts[0][:1]])
    np.testing.assert_allclose(plan.waypoints(mixed), expected, atol=1e-12)
    np.testing.assert_allclose(envs.plans_waypoints([mixed], [plan])[0], expected, atol=1e-12)
    assert plan.cost == pytest.approx(reference_cost(mixed, order, corners, patterns, "mission"), rel=1e-12)


# ---------------------------------------------------------------------------------------- solvers
@pytest.mark.parametrize("cost_model", ["transit", "mission"])
@pytest.mark.parametrize("method", solver_names())
def test_every_solver_plans_real_modes(mixed: Mission, method: str, cost_model: str) -> None:
    plan = solve(mixed, method, cost_model=cost_model, seed=0)
    counts = mixed.corner_counts[plan.order]
    assert sorted(plan.order.tolist()) == list(range(mixed.n_areas))
    assert np.all(plan.corners < counts), (plan.corners, counts)
    ref = reference_cost(mixed, plan.order, plan.corners, plan.patterns, cost_model)
    assert plan.cost == pytest.approx(ref, rel=1e-9)
    assert plan_cost(mixed, plan) == pytest.approx(ref, rel=1e-9)


def test_exact_is_optimal_over_real_modes_only() -> None:
    m = Mission.from_polygons([TRIANGLE, HEXAGON, RECTANGLE], sweep_width=0.05)
    plan = solve(m, "exact", cost_model="mission")
    # brute force over both orders (area 0 first) and every real mode
    best = np.inf
    for order in ([0, 1, 2], [0, 2, 1]):
        counts = m.corner_counts[order]
        for k0 in range(counts[0]):
            for k1 in range(counts[1]):
                for k2 in range(counts[2]):
                    for zs in np.ndindex(3, 3, 3):
                        best = min(best, reference_cost(m, order, [k0, k1, k2], zs, "mission"))
    assert plan.cost == pytest.approx(best, rel=1e-9)


def test_fixed_modes_refuse_a_padded_slot(mixed: Mission) -> None:
    with pytest.raises(
        ValueError, match=r"fixed_modes\[0\] = 9 is a padded corner slot: area 0 has 3 corners"
    ):
        solve(mixed, "mode_dp", fixed_modes=np.array([9, 0, 0, 0, 0]))
    with pytest.raises(ValueError, match=r"option 'corner' must be an integer in \[0, 3\)"):
        solve(mixed, "fixed_entry", corner=3)


# -------------------------------------------------------------------------------------------- env
def test_env_masks_padded_corners(mixed: Mission) -> None:
    env = CoverageRoutingEnv(n_areas=5, n_corners=8, cost_model="mission")
    obs, _ = env.reset(options={"mission": mixed})
    np.testing.assert_array_equal(obs["corner_mask"], mixed.corner_mask.astype(np.int8))
    assert not obs["pattern_mask"][0, 3:].any() and obs["pattern_mask"][0, :3].all()
    with pytest.raises(ValueError, match="padded corner slot"):
        env.step(np.array([0, 3, 0]))
    # an episode of valid actions: the env's cost is the independent one
    order, corners, patterns = [4, 1, 0, 2, 3], [6, 5, 2, 3, 1], [0, 2, 1, 1, 2]
    for i, k, z in zip(order, corners, patterns):
        obs, _, done, _, info = env.step(np.array([i, k, z]))
    assert done
    ref = reference_cost(mixed, order, corners, patterns, "mission")
    assert info["plan"].cost == pytest.approx(ref, rel=1e-12)


def test_env_pads_missions_and_generated_areas() -> None:
    m = Mission.from_polygons([TRIANGLE, RECTANGLE])  # K = 4 in an env of K = 6
    obs, _ = CoverageRoutingEnv(n_areas=2, n_corners=6).reset(options={"mission": m})
    assert obs["corner_mask"].sum(axis=1).tolist() == [3, 4]
    np.testing.assert_array_equal(obs["centers"], m.centers.astype(np.float32))
    # solved heads: the mode DP at episode end picks among the real modes only
    env = CoverageRoutingEnv(n_areas=2, n_corners=6, solved_heads=("start", "pattern"))
    env.reset(options={"mission": m})
    for i in (1, 0):
        *_, done, _, info = env.step(np.array([i, 0, 0]))
    assert done and info["plan"].cost == pytest.approx(
        solve(m, "mode_dp", order=np.array([1, 0])).cost, rel=1e-12
    )
    # generated quadrilaterals in 6 corner slots: the same costs as in 4
    e4, e6 = CoverageRoutingEnv(n_areas=3), CoverageRoutingEnv(n_areas=3, n_corners=6)
    o4, _ = e4.reset(seed=3)
    o6, _ = e6.reset(seed=3)
    np.testing.assert_array_equal(o6["corners"][:, :4], o4["corners"])
    np.testing.assert_array_equal(o6["exits"][:, :4], o4["exits"])
    assert o6["corner_mask"][:, 4:].sum() == 0
    with pytest.raises(ValueError, match="K=6 corners per area"):
        e4.reset(options={"mission": Mission.from_polygons([TRIANGLE, HEXAGON])})


# ---------------------------------------------------------------------------------- learned planner
def test_shipped_model_plans_triangles_beside_rectangles() -> None:
    from rf_sb3.planner import Planner

    m = Mission.from_polygons(
        [TRIANGLE, RECTANGLE, TRIANGLE_2, np.array([[0.6, 0.6], [0.8, 0.6], [0.8, 0.8], [0.6, 0.8]])]
    )
    planner = Planner.load()
    for options in ({}, {"decode": "symmetry"}):
        plan = planner.plan(m, **options)
        assert np.all(plan.corners < m.corner_counts[plan.order])
        ref = reference_cost(m, plan.order, plan.corners, plan.patterns, "transit")
        assert plan.cost == pytest.approx(ref, rel=1e-9) and plan_cost(m, plan) == pytest.approx(
            ref, rel=1e-9
        )


# ------------------------------------------------------------------------------ GeoJSON, QGC, pictures
def _feature(name: str, lonlat: list[tuple[float, float]]) -> dict:
    ring = [[float(x), float(y)] for x, y in lonlat]
    return {
        "type": "Feature",
        "id": name,
        "properties": {},
        "geometry": {"type": "Polygon", "coordinates": [[*ring, ring[0]]]},
    }


def _fields() -> dict:
    """A triangle, a hexagon, a rectangle and an L (concave) near Zurich."""
    lon, lat, d = 8.5, 47.4, 0.002
    hexagon = [(lon + 0.006 + 0.001 * np.cos(a), lat + 0.001 * np.sin(a)) for a in np.arange(6) * np.pi / 3]
    ell = [(5, 4), (8, 4), (8, 5), (6, 5), (6, 7), (5, 7)]
    return {
        "type": "FeatureCollection",
        "features": [
            _feature("tri", [(lon, lat), (lon + d, lat), (lon + d / 2, lat + d)]),
            _feature("hex", hexagon),
            _feature(
                "rect",
                [
                    (lon, lat + 0.004),
                    (lon + 0.003, lat + 0.004),
                    (lon + 0.003, lat + 0.006),
                    (lon, lat + 0.006),
                ],
            ),
            _feature("ell", [(lon + 0.001 * x, lat + 0.001 * y) for x, y in ell]),
        ],
    }


def test_geojson_areas_of_any_shape() -> None:
    from rf_sb3.io import parse_geojson

    doc = _fields()
    with pytest.raises(ValueError, match=r"feature 3 \(id 'ell'\): not convex"):
        parse_geojson(doc)
    with pytest.warns(
        UserWarning, match=r"feature 3 \(id 'ell'\) is not convex: planned as its convex hull \(5 corners"
    ):
        geo = parse_geojson(doc, shape="hull")
    assert geo.mission.corner_counts.tolist() == [3, 6, 4, 5]
    doc["features"] = doc["features"][:3]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # convex fields: no hull warning
        assert parse_geojson(doc).mission.corner_counts.tolist() == [3, 6, 4]


def test_cli_plans_mixed_shapes_into_qgc_json_geojson_and_a_picture(tmp_path, capsys) -> None:
    import json

    from rf_sb3.cli import main
    from rf_sb3.io import qgc_waypoints, read_project_json

    src = tmp_path / "fields.geojson"
    src.write_text(json.dumps(_fields()))
    out, js, gj, png = (tmp_path / n for n in ("m.plan", "m.json", "m.geojson", "m.png"))
    args = ["plan", str(src), "--out", str(out), "--json", str(js), "--geojson", str(gj), "--png", str(png)]
    assert main([*args, "--shape", "hull", "--method", "exact"]) == 0
    assert "feature 3 (id 'ell') is not convex: planned as its convex hull" in capsys.readouterr().err
    mission, plan, frame = read_project_json(js)  # re-validated, cost recomputed from the geometry
    assert mission.corner_counts.tolist() == [3, 6, 4, 5]
    assert np.all(plan.corners < mission.corner_counts[plan.order])
    ref = reference_cost(mission, plan.order, plan.corners, plan.patterns, plan.cost_model)
    assert plan.cost == pytest.approx(ref, rel=1e-9)
    qgc = qgc_waypoints(json.loads(out.read_text()))[:, :2]  # [lat, lon]
    path = frame.unit_to_lonlat(plan.waypoints(mission))[:, ::-1]
    assert all(np.abs(path - q).sum(axis=1).min() < 1e-9 for q in qgc)  # every QGC waypoint is on the path
    areas = [f for f in json.loads(gj.read_text())["features"] if f["properties"].get("kind") == "area"]
    assert sorted(len(f["geometry"]["coordinates"][0]) for f in areas) == [
        4,
        5,
        6,
        7,
    ]  # closed rings, no padding
    assert png.stat().st_size > 20_000
    # bad input among the shapes: one error line naming the feature, exit 2, no file
    doc = _fields()
    ring = doc["features"][1]["geometry"]["coordinates"][0]
    ring[1], ring[3] = ring[3], ring[1]  # the hexagon crosses itself
    bad = tmp_path / "bad.geojson"
    bad.write_text(json.dumps(doc))
    outs = tmp_path / "outs"
    outs.mkdir()
    assert (
        main(["plan", str(bad), "--out", str(outs / "m.plan"), "--shape", "hull", "--method", "nearest"]) == 2
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "feature 1 (id 'hex'): self-intersecting" in err[0] and str(bad) in err[0]
    assert list(outs.iterdir()) == []


def test_shipped_policy_plays_areas_with_fewer_corners_than_it_was_trained_on() -> None:
    """Triangles only (K = 3) through the K = 4 policy's player: padded to 4 corners and masked."""
    from rf_sb3.planner import Planner

    m = Mission.from_polygons([TRIANGLE, TRIANGLE_2, TRIANGLE + np.array([0.0, 0.6])])
    assert m.n_corners == 3
    player = Planner.load().backend.player
    (episode,) = player.greedy([m])
    actions = episode.plan_actions[0].cpu().numpy()  # (T, heads): area, start, pattern
    order, corners, patterns = actions[:, 0], actions[:, 1], actions[:, 2]
    assert sorted(order.tolist()) == [0, 1, 2] and np.all(corners < 3)
    ref = reference_cost(m, order, corners, patterns, "transit")
    assert float(episode.costs[0]) == pytest.approx(ref, rel=1e-5)  # the policy prices in float32
