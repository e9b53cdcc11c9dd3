"""Pictures: PNG and SVG are written, non-trivial, atomically."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

from envs import make_missions, make_plan
from rf_sb3.io import read_geojson
from rf_sb3.planner import Planner
from rf_sb3.viz import PATTERN_COLORS, plan_figure, save_plan_figure

DATA = Path(__file__).parent / "data"


def _plan(mission):
    n = mission.n_areas
    return make_plan(mission, np.arange(n), np.arange(n) % mission.n_corners, np.arange(n) % 3, "mission")


def test_png_is_written_and_not_blank(tmp_path: Path) -> None:
    geo = read_geojson(DATA / "fields_zurich.geojson")
    plan = Planner(method="nearest", cost_model="mission").plan(geo.mission)
    out = tmp_path / "plan.png"
    save_plan_figure(out, geo.mission, plan, geo.frame)
    assert out.stat().st_size > 20_000
    img = imread(out)[..., :3]
    assert img.shape[0] > 500 and img.shape[1] > 500
    colours = np.unique((img * 255).astype(np.uint8).reshape(-1, 3), axis=0)
    assert len(colours) > 50  # lines, fills, text and markers, not a blank canvas
    non_white = np.mean(np.any(img < 0.95, axis=-1))
    assert 0.05 < non_white < 0.9


def test_patterns_are_drawn_in_their_colours(tmp_path: Path) -> None:
    """A plan using all three patterns shows all three pattern colours."""
    from matplotlib.colors import to_rgb

    m = make_missions("large", 6, 1, seed=0)[0]
    fig = plan_figure(m, _plan(m))
    fig.canvas.draw()
    img = np.asarray(fig.canvas.buffer_rgba())[..., :3].astype(float) / 255
    for c in PATTERN_COLORS:
        hit = np.all(np.abs(img - np.array(to_rgb(c))) < 0.03, axis=-1)
        assert hit.sum() > 100, c


def test_svg_and_mission_only(tmp_path: Path) -> None:
    m = make_missions("polygons", 10, 1, seed=1)[0]
    out = tmp_path / "plan.svg"
    save_plan_figure(out, m, _plan(m))
    text = out.read_text()
    assert text.lstrip().startswith("<?xml") and "<svg" in text and text.count("<path") > 50
    only = tmp_path / "mission.png"
    save_plan_figure(only, m)
    assert only.stat().st_size > 5_000


def test_bad_format_writes_nothing(tmp_path: Path) -> None:
    m = make_missions("paper", 4, 1, seed=0)[0]
    with pytest.raises(ValueError, match=r"picture format '\.jpg' not supported"):
        save_plan_figure(tmp_path / "plan.jpg", m, _plan(m))
    assert list(tmp_path.iterdir()) == []


def test_geographic_picture_has_home_scale_bar_and_coordinates() -> None:
    """A pilot's picture: the home marked (where it is), a scale bar of a round length, and the
    latitude/longitude of the metric axes' origin."""
    from matplotlib.colors import to_rgb

    from rf_sb3.viz import scale_length

    geo = read_geojson(DATA / "fields_zurich.geojson")
    plan = Planner(method="nearest", cost_model="mission").plan(geo.mission)
    home = (47.3990, 8.5350)
    fig = plan_figure(geo.mission, plan, geo.frame, home=home)
    ax = fig.axes[0]
    assert f"{geo.frame.lat0:.6f}° N, {geo.frame.lon0:.6f}° E" in ax.get_xlabel()
    bars = [a for a in ax.artists if a.get_gid() == "scale-bar"]
    assert len(bars) == 1 and bars[0].txt_label.get_text() in ("200 m", "500 m")
    (marker,) = [ln for ln in ax.lines if ln.get_marker() == "^"]
    expected = geo.frame.lonlat_to_local(np.array([[home[1], home[0]]]))[0]
    np.testing.assert_allclose(np.ravel(marker.get_xydata()), expected)
    assert "home" in [t.get_text() for t in ax.get_legend().get_texts()]
    fig.canvas.draw()
    img = np.asarray(fig.canvas.buffer_rgba())[..., :3].astype(float) / 255
    assert np.all(np.abs(img - np.array(to_rgb("gold"))) < 0.03, axis=-1).sum() > 20  # drawn
    assert [scale_length(s) for s in (1.0, 1600.0, 4999.0, 12_000.0)] == [0.2, 200.0, 500.0, 2000.0]
    with pytest.raises(ValueError, match="needs a geographic frame"):
        plan_figure(geo.mission, plan, None, home=home)
