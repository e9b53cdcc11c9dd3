"""The 8 symmetries of the unit square: transformed missions are valid, decisions map back by geometry."""

from __future__ import annotations

import numpy as np
import pytest

from envs import Mission, make_missions, make_plan, plan_cost
from rf_sb3.symmetry import TRANSFORMS, apply, invert, map_decisions_back, swaps_axes, transform_mission


@pytest.mark.parametrize("name", list(TRANSFORMS))
def test_transform_is_a_symmetry_of_the_square(name: str) -> None:
    corners = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.3, 0.7]])
    img = apply(name, corners)
    assert {tuple(p) for p in img[:4]} == {tuple(p) for p in corners[:4]}
    assert np.allclose(invert(name, img), corners)


def test_exactly_four_transforms_swap_the_axes() -> None:
    assert sorted(n for n in TRANSFORMS if swaps_axes(n)) == [
        "anti_transpose",
        "rot270",
        "rot90",
        "transpose",
    ]


@pytest.mark.parametrize("regime", ["paper", "large", "dense"])
def test_rectangles_keep_the_cost_of_every_plan(regime: str) -> None:
    """For axis-aligned squares a mapped-back plan flies the mirrored path: the same cost, any plan."""
    rng = np.random.default_rng(0)
    for m in make_missions(regime, 9, 2, seed=4):
        for name in TRANSFORMS:
            t = transform_mission(m, name)
            assert t.n_areas == m.n_areas
            for _ in range(4):
                o, c, z = rng.permutation(9), rng.integers(0, 4, 9), rng.integers(0, 3, 9)
                there = plan_cost(t, make_plan(t, o, c, z, "mission"), "mission")
                back = map_decisions_back(m, t, name, o, c, z)
                here = plan_cost(m, make_plan(m, *back, "mission"), "mission")
                assert here == pytest.approx(there, rel=1e-12), name


def test_general_quadrilaterals_map_to_valid_plans() -> None:
    """Reflections turn spirals clockwise, so costs may differ, but entries map to the same points."""
    rng = np.random.default_rng(1)
    m = make_missions("polygons", 8, 1, seed=2)[0]
    for name in TRANSFORMS:
        t = transform_mission(m, name)
        o, c, z = rng.permutation(8), rng.integers(0, 4, 8), rng.integers(0, 3, 8)
        order, corners, patterns = map_decisions_back(m, t, name, o, c, z)
        assert np.array_equal(order, o)
        assert np.allclose(m.corners[order, corners], invert(name, t.corners[o, c]), atol=1e-12)
        spiral = z == 2
        assert np.array_equal(patterns[spiral], z[spiral])
        if swaps_axes(name):
            assert np.array_equal(patterns[~spiral], 1 - z[~spiral])
        else:
            assert np.array_equal(patterns, z)


@pytest.mark.parametrize("regime", ["paper", "large", "dense", "polygons"])
def test_fast_transform_equals_rebuilding_from_polygons(regime: str) -> None:
    """The vectorized convention (no re-validation) gives exactly ``Mission.from_polygons``'s corners."""
    for m in make_missions(regime, 12, 3, seed=5):
        for name in TRANSFORMS:
            fast = transform_mission(m, name)
            ref = Mission.from_polygons(list(apply(name, m.corners)), sweep_width=m.sweep_width)
            assert np.array_equal(fast.corners, ref.corners), name
            assert fast.sweep_width == m.sweep_width
