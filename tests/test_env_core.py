"""CoverageRoutingEnv: API checkers, observation contract, bad input, options, heads."""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from _env_helpers import DirectionHead, masked_action, rollout
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import envs
from envs import CoverageRoutingEnv, Mission, make_missions, make_plan, mode_geometry, plan_cost
from envs.heads import HEADS, register_head

DOC = Path(__file__).resolve().parents[1] / "docs" / "observation.md"


# ---------------------------------------------------------------- checkers
@pytest.mark.parametrize("mode", ["joint", "sequential"])
def test_gymnasium_check_env(mode: str) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if mode == "joint":  # every action is valid at the first step without padding
            gym_check_env(CoverageRoutingEnv(n_areas=6, action_mode=mode), skip_render_check=True)
        # the checker steps with unmasked random actions (padding, a corner index >= K in
        # sequential mode): penalize them
        for kwargs in ({"n_areas": 6}, {"n_areas": 3, "max_areas": 6}):
            env = CoverageRoutingEnv(action_mode=mode, invalid_action="penalize", **kwargs)
            gym_check_env(env, skip_render_check=True)


@pytest.mark.parametrize("mode", ["joint", "sequential"])
def test_sb3_check_env(mode: str) -> None:
    # SB3's checker steps with unmasked random actions: penalize mode
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sb3_check_env(
            CoverageRoutingEnv(n_areas=6, max_areas=8, action_mode=mode, invalid_action="penalize"), warn=True
        )


def test_registered_id() -> None:
    env = gym.make(envs.ENV_ID, n_areas=5, max_areas=7)
    obs, _ = env.reset(seed=0)
    assert obs["corners"].shape == (7, 4, 2)
    assert env.unwrapped.action_space == gym.spaces.MultiDiscrete([7, 4, 3])


# ---------------------------------------------------------------- observation contract
def _documented_keys() -> dict[str, tuple[str, str]]:
    """key -> (shape, dtype) from the table of docs/observation.md (float32 unless noted)."""
    rows = re.findall(r"^\| `(\w+)` \| `([^`]+)` ?(\w*) \|", DOC.read_text(), flags=re.M)
    return {key: (shape, dtype or "float32") for key, shape, dtype in rows}


def test_observation_matches_doc() -> None:
    documented = _documented_keys()
    n, k, p = 7, 4, 3
    env = CoverageRoutingEnv(n_areas=5, max_areas=n)
    obs, _ = env.reset(seed=1)
    assert set(obs) == set(documented)
    sizes = {"N": n, "K": k, "P": p, "N + K + P": n + k + p}
    for key, (shape, dtype) in documented.items():
        dims = tuple(
            sizes[d.strip()] if d.strip() in sizes else int(d)
            for d in shape.strip("()").split(",")
            if d.strip()
        )
        assert obs[key].shape == dims, key
        assert obs[key].dtype == np.dtype(dtype), key
        assert env.observation_space[key].contains(obs[key]), key
    seq, _ = CoverageRoutingEnv(n_areas=5, max_areas=n, action_mode="sequential").reset(seed=1)
    assert set(seq) == set(documented) | {"head", "pending_area", "pending_corner"}
    assert seq["action_mask"].shape == (max(n, k, p),)


def test_observation_values() -> None:
    m = make_missions("paper", 4, 1, seed=3)[0]
    env = CoverageRoutingEnv(n_areas=4, max_areas=6, cost_model="mission")
    obs, _ = env.reset(options={"mission": m})
    _, exits, lengths = mode_geometry(m)
    np.testing.assert_array_equal(obs["corners"][:4], m.corners.astype(np.float32))
    np.testing.assert_array_equal(obs["exits"][:4], exits.astype(np.float32))
    np.testing.assert_array_equal(obs["lengths"][:4], lengths.astype(np.float32))
    assert not obs["corners"][4:].any() and not obs["exits"][4:].any()
    np.testing.assert_array_equal(obs["area_mask"], [1, 1, 1, 1, 0, 0])
    np.testing.assert_array_equal(obs["action_mask"], [1, 1, 1, 1, 0, 0] + [1] * 4 + [1] * 3)
    assert obs["first_area"][0] == -1 and obs["step"][0] == 0 and not obs["current"].any()
    obs, reward, *_ = env.step([2, 1, 0])
    assert reward == pytest.approx(-lengths[2, 1, 0])  # first area: no leg, its coverage in "mission"
    np.testing.assert_array_equal(obs["visited"], [0, 0, 1, 0, 0, 0])
    np.testing.assert_allclose(obs["current"], exits[2, 1, 0], atol=1e-7)
    assert obs["first_area"][0] == 2 and obs["last_area"][0] == 2 and obs["step"][0] == 1
    obs, reward, *_ = env.step([0, 3, 2])
    leg = np.linalg.norm(m.corners[0, 3] - exits[2, 1, 0])
    assert reward == pytest.approx(-(leg + lengths[0, 3, 2]))


def test_transit_and_tsp_geometry_in_observation() -> None:
    m = make_missions("paper", 3, 1, seed=4)[0]
    obs, _ = CoverageRoutingEnv(n_areas=3).reset(options={"mission": m})
    np.testing.assert_array_equal(obs["lengths"], mode_geometry(m, "transit")[2].astype(np.float32))
    env = CoverageRoutingEnv(n_areas=3, cost_model="tsp")
    obs, _ = env.reset(options={"mission": m})
    assert env.cost_model == "tsp"
    np.testing.assert_array_equal(
        obs["exits"], np.broadcast_to(m.centers[:, None, None], (3, 4, 3, 2)).astype(np.float32)
    )
    assert not obs["lengths"].any()
    np.testing.assert_array_equal(obs["corner_mask"], np.tile([1, 0, 0, 0], (3, 1)))
    np.testing.assert_array_equal(obs["action_mask"][3:], [1, 0, 0, 0, 1, 0, 0])
    _, ret, info = rollout(env, np.random.default_rng(0), options={"mission": m})
    plan = info["plan"]
    tour = m.centers[plan.order]
    assert ret == pytest.approx(-np.linalg.norm(np.roll(tour, -1, axis=0) - tour, axis=1).sum(), rel=1e-12)
    assert not plan.corners.any() and not plan.patterns.any()


# ---------------------------------------------------------------- episodes
@pytest.mark.parametrize("mode", ["joint", "sequential"])
@pytest.mark.parametrize("cost_model", ["transit", "mission", "tsp"])
def test_episode_plan_and_return(mode: str, cost_model: str) -> None:
    env = CoverageRoutingEnv(n_areas=6, max_areas=9, action_mode=mode, cost_model=cost_model)
    observations, ret, info = rollout(env, np.random.default_rng(5), seed=5)
    plan, mission = info["plan"], info["mission"]
    assert sorted(plan.order.tolist()) == list(range(6))
    assert plan.cost_model == cost_model
    again = make_plan(mission, plan.order, plan.corners, plan.patterns, cost_model)
    assert plan.cost == pytest.approx(again.cost, rel=1e-12)
    assert plan.transit == pytest.approx(again.transit, rel=1e-12)
    assert plan.coverage == pytest.approx(again.coverage, rel=1e-12)
    assert ret == pytest.approx(-plan_cost(mission, plan, cost_model), rel=1e-12)
    per_area = 1 if mode == "joint" or cost_model == "tsp" else 3
    assert len(observations) == 6 * per_area + 1
    assert observations[-1]["step"][0] == 6 and observations[-1]["visited"].sum() == 6


def test_fixed_pattern_head() -> None:
    env = CoverageRoutingEnv(n_areas=5, fixed_heads={"pattern": 2})
    obs, _ = env.reset(seed=0)
    assert env.action_space == gym.spaces.MultiDiscrete([5, 4, 3])  # the dimension stays
    np.testing.assert_array_equal(obs["action_mask"][-3:], [0, 0, 1])
    assert (obs["pattern_mask"][:, :, 2] == 1).all() and not obs["pattern_mask"][:, :, :2].any()
    with pytest.raises(
        ValueError, match="head 'pattern': index 0 is masked \\(head 'pattern' is fixed to 2\\)"
    ):
        env.step([0, 0, 0])
    _, _, info = rollout(env, np.random.default_rng(1), seed=0)
    assert (info["plan"].patterns == 2).all()
    seq = CoverageRoutingEnv(n_areas=5, action_mode="sequential", fixed_heads={"pattern": 2})
    obs, _ = seq.reset(seed=0)
    obs, *_ = seq.step(1)
    np.testing.assert_array_equal(obs["head"], [0, 1, 0])
    obs, *_ = seq.step(3)  # the pattern is applied by itself: back to the area head
    np.testing.assert_array_equal(obs["head"], [1, 0, 0])
    assert obs["step"][0] == 1


def test_reset_with_mission_and_seeds() -> None:
    m = make_missions("large", 7, 1, seed=9)[0]
    env = CoverageRoutingEnv(n_areas=5, max_areas=8)
    obs, _ = env.reset(options={"mission": m})
    assert env.mission is m and obs["area_mask"].sum() == 7
    a, _ = env.reset(seed=42)
    b, _ = env.reset(seed=42)
    c, _ = env.reset(seed=43)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])
    assert not np.array_equal(a["corners"], c["corners"])


@pytest.mark.parametrize(
    ("mission", "message"),
    [
        (make_missions("paper", 9, 1, seed=0)[0], "mission 0: has 9 areas, more than max_areas=8"),
        (Mission(np.array([[[0.1, 0.1], [0.2, 0.1], [0.25, 0.15], [0.2, 0.2], [0.1, 0.2]]])), "K=5"),
        ("not a mission", "expected an envs.Mission"),
    ],
)
def test_reset_bad_mission(mission: object, message: str) -> None:
    env = CoverageRoutingEnv(n_areas=3, max_areas=8)
    first, _ = env.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        env.reset(options={"mission": mission})
    obs, _ = env.reset(seed=0)  # still usable
    np.testing.assert_array_equal(obs["corners"], first["corners"])


# ---------------------------------------------------------------- bad actions
def _same(a: dict, b: dict) -> bool:
    return all(np.array_equal(a[k], b[k]) for k in a)


def test_invalid_actions_joint_raise() -> None:
    env = CoverageRoutingEnv(n_areas=4, max_areas=6)
    obs, _ = env.reset(seed=0)
    obs, *_ = env.step([1, 0, 0])
    cases = [
        ([1, 2, 2], "head 'area': index 1 is already visited"),
        ([5, 0, 0], r"head 'area': index 5 is a padded area \(the mission has 4 areas\)"),
        ([6, 0, 0], r"head 'area': index 6 is out of range \[0, 6\)"),
        ([-1, 0, 0], r"head 'area': index -1 is out of range"),
        ([0, 4, 0], r"head 'start': index 4 is out of range \[0, 4\)"),
        ([0, 0, 3], r"head 'pattern': index 3 is out of range \[0, 3\)"),
        ([0, 0], r"action must have shape \(3,\) \['area', 'start', 'pattern'\], got \(2,\)"),
        ([0.5, 0, 0], "actions must be integers"),
        ([np.nan, 0, 0], "actions must be integers"),
    ]
    for action, message in cases:
        with pytest.raises(ValueError, match=message):
            env.step(action)
        assert _same(env._observation(), obs)  # nothing changed
    obs, reward, term, _, _ = env.step(np.array([0.0, 1.0, 2.0]))  # integral floats are fine
    assert obs["step"][0] == 2 and reward < 0 and not term


def test_invalid_actions_sequential_raise() -> None:
    env = CoverageRoutingEnv(n_areas=4, max_areas=6, action_mode="sequential")
    obs, _ = env.reset(seed=0)
    with pytest.raises(ValueError, match="action must be one integer"):
        env.step([1, 2])
    with pytest.raises(ValueError, match="head 'area': index 4 is a padded area"):
        env.step(4)
    obs, *_ = env.step(2)
    assert obs["pending_area"][0] == 2 and obs["pending_corner"][0] == -1
    with pytest.raises(ValueError, match=r"head 'start': index 5 is out of range \[0, 4\)"):
        env.step(5)
    obs, *_ = env.step(3)
    with pytest.raises(ValueError, match=r"head 'pattern': index 3 is out of range \[0, 3\)"):
        env.step(3)
    assert _same(env._observation(), obs)
    obs, *_ = env.step(1)
    assert obs["visited"][2] == 1 and obs["step"][0] == 1 and obs["pending_area"][0] == -1
    with pytest.raises(ValueError, match="head 'area': index 2 is already visited"):
        env.step(2)


@pytest.mark.parametrize("mode", ["joint", "sequential"])
def test_penalize_mode(mode: str) -> None:
    env = CoverageRoutingEnv(
        n_areas=3, max_areas=5, action_mode=mode, invalid_action="penalize", invalid_penalty=2.5
    )
    obs, _ = env.reset(seed=1)
    bad = [4, 0, 0] if mode == "joint" else 4
    new, reward, term, trunc, info = env.step(bad)
    assert reward == -2.5 and not term and not trunc
    assert "head 'area': index 4 is a padded area" in info["invalid_action"]
    assert _same(new, obs)
    steps = 1
    while not trunc:
        _, _, term, trunc, _ = env.step(bad)
        steps += 1
    assert steps == env.config.max_steps == 4 * 5 * (1 if mode == "joint" else 3)
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(bad)


def test_step_before_reset_and_after_end() -> None:
    env = CoverageRoutingEnv(n_areas=2)
    with pytest.raises(RuntimeError, match="reset"):
        env.step([0, 0, 0])
    rollout(env, np.random.default_rng(0), seed=0)
    with pytest.raises(RuntimeError, match="episode has ended"):
        env.step([0, 0, 0])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"regime": "nope"}, "unknown regime"),
        ({"action_mode": "parallel"}, "unknown action_mode"),
        ({"cost_model": "time"}, "unknown cost_model"),
        ({"invalid_action": "ignore"}, "invalid_action"),
        ({"max_areas": 3}, "max_areas"),
        ({"n_areas": 0}, "n_areas"),
        ({"sweep_width": 0}, "sweep_width"),
        ({"fixed_heads": {"colour": 1}}, "unknown head 'colour'"),
        ({"fixed_heads": {"pattern": 3}}, r"fixed_heads\['pattern'\] must be an index in \[0, 3\)"),
        ({"fixed_heads": {"area": 0}}, "cannot be fixed"),
        ({"cost_model": "tsp", "fixed_heads": {"start": 2}}, "areas as points\\) fixes head 'start'"),
        ({"heads": ("area", "pattern", "start")}, "in that order"),
        ({"heads": ("area", "start")}, "missing"),
        ({"max_steps": 0}, "max_steps"),
        ({"render_mode": "ansi"}, "render_mode"),
    ],
)
def test_bad_configuration(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        CoverageRoutingEnv(**{"n_areas": 5, **kwargs})


# ---------------------------------------------------------------- a new head
@pytest.fixture
def direction_head():
    register_head(DirectionHead)
    yield DirectionHead
    HEADS.pop("direction")


def test_new_head(direction_head) -> None:
    with pytest.raises(ValueError, match="already registered"):
        register_head(type("Other", (DirectionHead,), {}))
    env = CoverageRoutingEnv(n_areas=3, heads=("area", "start", "pattern", "direction"))
    assert env.action_space == gym.spaces.MultiDiscrete([3, 4, 3, 2])
    obs, _ = env.reset(seed=0)
    assert obs["direction_mask"].shape == (3, 4, 3, 2) and obs["action_mask"].shape == (12,)
    with pytest.raises(
        ValueError, match="head 'direction': index 1 is masked \\(given area=0, start=0, pattern=0\\)"
    ):
        env.step([0, 0, 0, 1])
    env.step([0, 0, 2, 1])
    seq = CoverageRoutingEnv(
        n_areas=3, action_mode="sequential", heads=("area", "start", "pattern", "direction")
    )
    obs, _ = seq.reset(seed=0)
    for a in (0, 0, 1):
        obs, *_ = seq.step(a)
    np.testing.assert_array_equal(obs["head"], [0, 0, 0, 1])
    np.testing.assert_array_equal(obs["action_mask"][:2], [1, 0])
    assert obs["pending_pattern"][0] == 1


def test_heads_cycle_without_fixed_pattern() -> None:
    env = CoverageRoutingEnv(n_areas=2, action_mode="sequential", cost_model="tsp")
    obs, _ = env.reset(seed=0)
    assert env.batch.free == [0]
    obs, *_ = env.step(int(np.flatnonzero(obs["action_mask"])[0]))
    np.testing.assert_array_equal(obs["head"], [1, 0, 0])
    assert obs["step"][0] == 1


def test_masked_action_helper_valid() -> None:
    env = CoverageRoutingEnv(n_areas=4)
    obs, _ = env.reset(seed=0)
    a = masked_action(obs, "joint", np.random.default_rng(0))
    assert env.action_masks()[a[0]]


def test_sweep_width_reaches_generated_and_given_missions() -> None:
    env = CoverageRoutingEnv(n_areas=3, sweep_width=0.02, cost_model="mission")
    observations, ret, info = rollout(env, np.random.default_rng(0), seed=0)
    mission = info["mission"]
    assert mission.sweep_width == 0.02
    np.testing.assert_array_equal(observations[0]["lengths"], mode_geometry(mission)[2].astype(np.float32))
    assert ret == pytest.approx(-plan_cost(mission, info["plan"], "mission"), rel=1e-12)
    fine = Mission(mission.corners, sweep_width=0.005)  # a given mission keeps its own width
    obs, _ = env.reset(options={"mission": fine})
    np.testing.assert_array_equal(obs["lengths"], mode_geometry(fine)[2].astype(np.float32))
