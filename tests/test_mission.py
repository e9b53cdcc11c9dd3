"""Mission validation, file formats and generators."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from envs import REGIMES, Mission, load_missions, make_corners, make_missions, save_missions
from envs.mission import overlapping_pairs


def square(x0: float, y0: float, side: float) -> np.ndarray:
    return np.array([[x0, y0], [x0 + side, y0], [x0 + side, y0 + side], [x0, y0 + side]])


def two_squares() -> np.ndarray:
    return np.stack([square(0.1, 0.1, 0.05), square(0.5, 0.5, 0.05)])


# ---------------------------------------------------------------- validation
def test_valid_mission() -> None:
    m = Mission(two_squares())
    assert m.n_areas == 2 and m.n_corners == 4 and len(m) == 2
    np.testing.assert_allclose(m.centers, [[0.125, 0.125], [0.525, 0.525]])
    with pytest.raises(ValueError):
        m.corners[0, 0, 0] = 0.3  # read-only


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda c: c.__setitem__((1, 2, 0), np.nan), "area 1: corner coordinates must be finite"),
        (lambda c: c.__setitem__((1, 2, 1), np.inf), "area 1: corner coordinates must be finite"),
        (lambda c: c.__setitem__((0, 0, 0), -0.01), "area 0: corners must lie inside the unit square"),
        (lambda c: c.__setitem__((1, 2), [1.2, 0.55]), "area 1: corners must lie inside the unit square"),
    ],
)
def test_bad_coordinates(mutate, message: str) -> None:
    c = two_squares()
    mutate(c)
    with pytest.raises(ValueError, match=message):
        Mission(c)


def test_clockwise() -> None:
    c = two_squares()
    c[1] = c[1][[0, 3, 2, 1]]  # same corners, clockwise, corner 0 still bottom-left
    with pytest.raises(ValueError, match="area 1: corners must be counter-clockwise"):
        Mission(c)


def test_non_convex() -> None:
    c = two_squares()
    c[0] = [[0.1, 0.1], [0.2, 0.1], [0.12, 0.12], [0.1, 0.2]]  # a dart: reflex corner 2
    with pytest.raises(ValueError, match="area 0: polygon is not strictly convex"):
        Mission(c)


def test_zero_area() -> None:
    c = two_squares()
    c[1] = [[0.5, 0.5], [0.6, 0.5], [0.7, 0.5], [0.8, 0.5]]
    with pytest.raises(ValueError, match="area 1: polygon has zero area"):
        Mission(c)


def test_wrong_corner_zero() -> None:
    c = two_squares()
    c[0] = np.roll(c[0], -1, axis=0)  # still CCW, corner 0 now bottom-right
    with pytest.raises(ValueError, match="area 0: corner 0 must be the bottom-left-most"):
        Mission(c)
    fixed = Mission.from_polygons(list(c))  # from_polygons reorders
    np.testing.assert_array_equal(fixed.corners, two_squares())
    fixed = Mission.from_polygons([p[::-1] for p in two_squares()])  # and reorients
    np.testing.assert_array_equal(fixed.corners, two_squares())


def test_overlap() -> None:
    c = np.stack([square(0.1, 0.1, 0.05), square(0.12, 0.12, 0.05), square(0.5, 0.5, 0.05)])
    with pytest.raises(ValueError, match="area 0 overlaps area 1"):
        Mission(c)
    touching = np.stack([square(0.1, 0.1, 0.05), square(0.15, 0.1, 0.05)])
    assert overlapping_pairs(touching) == []
    Mission(touching)  # sharing an edge is allowed


@pytest.mark.parametrize(
    ("corners", "message"),
    [
        (np.zeros((2, 4)), r"shape \(n, K, 2\)"),
        (np.zeros((0, 4, 2)), "at least one area"),
        (np.zeros((1, 2, 2)), "at least 3 corners"),
    ],
)
def test_bad_shapes(corners: np.ndarray, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        Mission(corners)


@pytest.mark.parametrize("width", [0.0, -1.0, np.nan])
def test_bad_sweep_width(width: float) -> None:
    with pytest.raises(ValueError, match="sweep_width"):
        Mission(two_squares(), sweep_width=width)


# ---------------------------------------------------------------- files
def test_save_load_one(tmp_path: Path) -> None:
    m = Mission(two_squares(), sweep_width=0.02)
    m.save(tmp_path / "m.npz")
    back = Mission.load(tmp_path / "m.npz")
    assert back == m and back.sweep_width == 0.02
    np.testing.assert_array_equal(back.corners, m.corners)


def test_save_load_dataset_of_mixed_sizes(tmp_path: Path) -> None:
    ms = make_missions("paper", 5, 2, seed=1) + make_missions("dense", 9, 2, seed=2)
    save_missions(tmp_path / "d.npz", ms)
    back = load_missions(tmp_path / "d.npz")
    assert [b.n_areas for b in back] == [5, 5, 9, 9]
    assert all(a == b for a, b in zip(ms, back))
    with pytest.raises(ValueError, match="holds 4 missions"):
        Mission.load(tmp_path / "d.npz")


def _write(path: Path, **fields) -> Path:
    np.savez(path, **fields)
    return path


def test_load_wrong_files(tmp_path: Path) -> None:
    good = two_squares()[None]
    with pytest.raises(ValueError, match="missing field 'n_areas'"):
        load_missions(_write(tmp_path / "a.npz", corners=good, sweep_width=np.array([0.01])))
    with pytest.raises(ValueError, match="field 'corners' must have shape"):
        load_missions(
            _write(tmp_path / "b.npz", corners=good[0], n_areas=np.array([2]), sweep_width=np.array([0.01]))
        )
    with pytest.raises(ValueError, match="must have shape \\(1,\\)"):
        load_missions(
            _write(tmp_path / "c.npz", corners=good, n_areas=np.array([2, 2]), sweep_width=np.array([0.01]))
        )
    with pytest.raises(ValueError, match="'n_areas' out of range"):
        load_missions(
            _write(tmp_path / "d.npz", corners=good, n_areas=np.array([3]), sweep_width=np.array([0.01]))
        )
    bad = good.copy()
    bad[0, 1] = bad[0, 0]  # two overlapping areas in the file
    with pytest.raises(ValueError, match="mission 0: area 0 overlaps area 1"):
        load_missions(
            _write(tmp_path / "e.npz", corners=bad, n_areas=np.array([2]), sweep_width=np.array([0.01]))
        )
    (tmp_path / "f.npz").write_bytes(b"not a zip file")
    with pytest.raises(ValueError, match="not a mission file"):
        load_missions(tmp_path / "f.npz")


def test_save_rejects_bad_input(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="non-empty sequence of Mission"):
        save_missions(tmp_path / "x.npz", [])
    assert not list(tmp_path.iterdir())  # no partial file


# ---------------------------------------------------------------- generators
@pytest.mark.parametrize("regime", REGIMES)
def test_generators_valid_and_reproducible(regime: str) -> None:
    a = make_missions(regime, 12, 3, seed=7)
    b = make_missions(regime, 12, 3, seed=7)
    c = make_missions(regime, 12, 3, seed=8)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.corners, y.corners)  # bit for bit
    assert not all(np.array_equal(x.corners, y.corners) for x, y in zip(a, c))
    for m in a:
        Mission(m.corners)  # passes the full validation
        assert m.n_areas == 12 and m.n_corners == 4


def test_generator_sizes() -> None:
    rng = np.random.default_rng(0)
    half = np.ptp(make_corners("paper", 10, 20, rng)[..., 0], axis=-1) / 2
    assert half.min() >= 0.01 - 1e-12 and half.max() <= 0.03 + 1e-12
    half = np.ptp(make_corners("large", 10, 20, rng)[..., 0], axis=-1) / 2
    assert half.min() >= 0.04 - 1e-12 and half.max() <= 0.09 + 1e-12


@pytest.mark.parametrize(
    ("args", "message"),
    [(("nope", 5, 1), "unknown regime"), (("paper", 0, 1), "positive integer"), (("paper", 5, -1), "count")],
)
def test_generator_bad_arguments(args: tuple, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        make_corners(*args, np.random.default_rng(0))
