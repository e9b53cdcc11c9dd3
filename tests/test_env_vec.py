"""CoverageRoutingVecEnv: step-by-step equality with the single env, and the SB3 VecEnv contract."""

from __future__ import annotations

import numpy as np
import pytest
from _env_helpers import batch_masked_actions
from sb3_contrib.common.maskable.utils import get_action_masks, is_masking_supported
from stable_baselines3.common.vec_env import VecMonitor

from envs import CoverageRoutingEnv, CoverageRoutingVecEnv, Mission, make_missions, plan_cost


def _assert_obs_equal(single: dict, vec: dict, row: int, where: str) -> None:
    assert set(single) == set(vec), where
    for key in single:
        np.testing.assert_array_equal(single[key], vec[key][row], err_msg=f"{where}: key {key}")


def _assert_plans_equal(a, b, where: str) -> None:
    for field in ("order", "corners", "patterns"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=f"{where}: {field}")
    assert (a.cost, a.transit, a.coverage, a.cost_model) == (b.cost, b.transit, b.coverage, b.cost_model), (
        where
    )


@pytest.mark.parametrize(
    ("kwargs", "sizes"),
    [
        ({"n_areas": 5, "max_areas": 8}, [5, 3, 8, 1, 6]),
        ({"n_areas": 4, "max_areas": 6, "action_mode": "sequential", "cost_model": "mission"}, [4, 6, 2]),
        ({"n_areas": 6, "max_areas": 6, "cost_model": "tsp"}, [6, 6, 3]),
        ({"n_areas": 3, "max_areas": 7, "regime": "polygons", "fixed_heads": {"pattern": 1}}, [3, 7, 5, 2]),
    ],
)
def test_vec_equals_single_step_by_step(kwargs: dict, sizes: list[int]) -> None:
    """Every env of the batch against its own single env replaying the same missions: observations,
    rewards, dones, masks and plans equal, across automatic resets (queued then generated missions)."""
    num = 4
    regime = kwargs.get("regime", "paper")
    queue = [make_missions(regime, n, 1, seed=100 + i)[0] for i, n in enumerate(sizes)]
    vec = CoverageRoutingVecEnv(num, seed=3, **kwargs)
    vec.set_options({"missions": queue})
    obs = vec.reset()
    singles = [CoverageRoutingEnv(**kwargs) for _ in range(num)]
    single_obs = [
        env.reset(options={"mission": vec.get_attr("mission", i)[0]})[0] for i, env in enumerate(singles)
    ]
    played = [vec.get_attr("mission", i)[0] for i in range(num)]
    rng = np.random.default_rng(0)
    finished = 0
    for t in range(60):
        for i in range(num):
            _assert_obs_equal(single_obs[i], obs, i, f"step {t} env {i}")
        masks = vec.action_masks()
        np.testing.assert_array_equal(masks, np.stack(vec.env_method("action_masks")))
        actions = batch_masked_actions(obs, vec.config.action_mode, rng)
        obs, rewards, dones, infos = vec.step(actions)
        assert rewards.dtype == np.float64
        for i, env in enumerate(singles):
            np.testing.assert_array_equal(masks[i], env.action_masks())
            s_obs, s_rew, s_term, s_trunc, s_info = env.step(actions[i])
            assert s_rew == rewards[i] and (s_term or s_trunc) == dones[i], f"step {t} env {i}"
            if dones[i]:
                finished += 1
                _assert_obs_equal(
                    s_obs, infos[i]["terminal_observation"], slice(None), f"terminal {t} env {i}"
                )
                _assert_plans_equal(s_info["plan"], infos[i]["plan"], f"plan {t} env {i}")
                assert infos[i]["mission"] == played[i] and infos[i]["TimeLimit.truncated"] is False
                played[i] = vec.get_attr("mission", i)[0]
                s_obs, _ = env.reset(options={"mission": played[i]})
            else:
                assert "terminal_observation" not in infos[i]
            single_obs[i] = s_obs
    assert vec.queued_missions == 0 and finished > len(sizes)  # the queue was played, then generated ones


def test_terminal_observation_and_plan_costs() -> None:
    vec = VecMonitor(CoverageRoutingVecEnv(3, n_areas=4, cost_model="mission", seed=1))
    obs = vec.reset()
    rng = np.random.default_rng(1)
    for _ in range(4):
        obs, _, dones, infos = vec.step(batch_masked_actions(obs, "joint", rng))
    assert dones.all()
    for info in infos:
        plan, mission = info["plan"], info["mission"]
        assert isinstance(mission, Mission)
        assert info["episode"]["r"] == pytest.approx(-plan_cost(mission, plan, "mission"), rel=1e-6)
        assert info["terminal_observation"]["visited"].sum() == 4
    assert (obs["step"] == 0).all() and not obs["visited"].any()  # reset automatically


def test_masks_api_for_sb3_contrib() -> None:
    vec = CoverageRoutingVecEnv(5, n_areas=3, max_areas=4, seed=0)
    vec.reset()
    assert is_masking_supported(vec)
    masks = get_action_masks(vec)
    assert masks.shape == (5, 4 + 4 + 3) and masks.dtype == bool
    np.testing.assert_array_equal(masks, vec.action_masks())
    np.testing.assert_array_equal(vec.env_method("action_masks", indices=[1, 3])[1], masks[3])
    seq = CoverageRoutingVecEnv(2, n_areas=3, action_mode="sequential", seed=0)
    seq.reset()
    assert seq.action_masks().shape == (2, 4)


def test_attributes() -> None:
    vec = CoverageRoutingVecEnv(3, n_areas=4, seed=0)
    vec.reset()
    assert vec.has_attr("action_masks") and not vec.has_attr("nope")
    assert vec.get_attr("render_mode") == [None] * 3
    assert vec.get_attr("regime", indices=2) == ["paper"]
    missions = vec.get_attr("mission")
    assert all(isinstance(m, Mission) and m.n_areas == 4 for m in missions)
    assert vec.env_is_wrapped(object) == [False] * 3
    vec.set_attr("regime", "large")
    vec.set_attr("n_areas", 3)
    vec.reset()
    corners = vec.batch.state.corners
    assert (vec.batch.state.n == 3).all()
    half = np.ptp(corners[:, :3, :, 0], axis=-1) / 2
    assert half.min() >= 0.04 - 1e-12  # large areas now
    with pytest.raises(AttributeError, match="cannot be set"):
        vec.set_attr("action_mode", "sequential")
    with pytest.raises(ValueError, match="every env at once"):
        vec.set_attr("regime", "paper", indices=[0])
    with pytest.raises(ValueError, match="unknown regime"):
        vec.set_attr("regime", "nope")
    with pytest.raises(AttributeError, match="env_method supports"):
        vec.env_method("render")
    with pytest.raises(IndexError):
        vec.get_attr("mission", indices=[3])


def test_seeding_reproduces() -> None:
    def first_obs(seed: int) -> dict:
        return CoverageRoutingVecEnv(4, n_areas=5, seed=seed).reset()

    a, b, c = first_obs(7), first_obs(7), first_obs(8)
    np.testing.assert_array_equal(a["corners"], b["corners"])
    assert not np.array_equal(a["corners"], c["corners"])
    vec = CoverageRoutingVecEnv(4, n_areas=5)
    vec.seed(11)
    x = vec.reset()
    vec.seed(11)
    np.testing.assert_array_equal(vec.reset()["corners"], x["corners"])

    def episode(seed: int) -> list:
        vec = CoverageRoutingVecEnv(2, n_areas=3, seed=seed)
        obs, rng, out = vec.reset(), np.random.default_rng(0), []
        for _ in range(7):  # across an automatic reset
            obs, rewards, _, _ = vec.step(batch_masked_actions(obs, "joint", rng))
            out.append(rewards)
        return out

    np.testing.assert_array_equal(episode(5), episode(5))


def test_invalid_action_names_env_and_changes_nothing() -> None:
    vec = CoverageRoutingVecEnv(3, n_areas=4, max_areas=5, seed=0)
    obs = vec.reset()
    actions = np.array([[0, 0, 0], [1, 1, 1], [4, 0, 0]])
    with pytest.raises(ValueError, match=r"env 2: head 'area': index 4 is a padded area"):
        vec.step(actions)
    again = vec.batch.observe()
    for key in obs:
        np.testing.assert_array_equal(obs[key], again[key])
    with pytest.raises(ValueError, match=r"action must have shape \(3, 3\)"):
        vec.step(np.zeros((3, 2), dtype=int))
    actions[2] = [3, 0, 0]
    obs, *_ = vec.step(actions)
    assert (obs["step"] == 1).all()
    with pytest.raises(ValueError, match="env 1: head 'area': index 1 is already visited"):
        vec.step(np.array([[2, 0, 0], [1, 0, 0], [0, 0, 0]]))


def test_penalize_only_the_invalid_env() -> None:
    vec = CoverageRoutingVecEnv(2, n_areas=3, invalid_action="penalize", invalid_penalty=3.0, seed=0)
    vec.reset()
    obs, rewards, dones, _ = vec.step(np.array([[0, 0, 0], [7, 0, 0]]))
    assert rewards[1] == -3.0 and rewards[0] == 0.0  # first area: no leg, no coverage (transit)
    np.testing.assert_array_equal(obs["step"][:, 0], [1, 0])
    for _ in range(vec.config.max_steps - 1):
        obs, rewards, dones, infos = vec.step(np.array([[9, 0, 0], [9, 0, 0]]))
    assert dones.all() and infos[0]["TimeLimit.truncated"] and "plan" not in infos[0]


def test_options() -> None:
    ms = make_missions("paper", 3, 2, seed=0)
    vec = CoverageRoutingVecEnv(2, n_areas=3, seed=0)
    vec.set_options({"mission": ms[0]})
    vec.reset()
    assert vec.get_attr("mission") == [ms[0], ms[0]]
    vec.set_options([{"mission": ms[1]}, {}])
    vec.reset()
    assert vec.get_attr("mission", 0)[0] is ms[1] and vec.get_attr("mission", 1)[0] is not ms[1]
    vec.reset()  # options are used once
    assert vec.get_attr("mission", 0)[0] is not ms[1]
    with pytest.raises(ValueError, match="unknown option 'misson'"):
        vec.set_options({"misson": ms[0]})
    with pytest.raises(ValueError, match="got 1 option dicts for 2 envs"):
        vec.set_options([{}])
    with pytest.raises(ValueError, match=r"must be an envs\.Mission"):
        vec.set_options({"mission": "x"})
    too_big = make_missions("paper", 5, 1, seed=0)[0]
    vec.set_options({"mission": too_big})
    with pytest.raises(ValueError, match="env 0: has 5 areas, more than max_areas=3"):
        vec.reset()
    vec.set_options({"missions": [ms[0], too_big]})
    with pytest.raises(ValueError, match="'missions': mission 1: has 5 areas"):
        vec.reset()
    assert vec.queued_missions == 0  # nothing queued by the failed reset


def test_queue_plays_a_dataset() -> None:
    dataset = make_missions("paper", 4, 5, seed=2) + make_missions("paper", 2, 2, seed=3)
    vec = CoverageRoutingVecEnv(3, n_areas=4, seed=0)
    vec.set_options({"missions": dataset})
    obs, rng, played = vec.reset(), np.random.default_rng(0), []
    while len(played) < len(dataset):
        obs, _, _, infos = vec.step(batch_masked_actions(obs, "joint", rng))
        played += [info["mission"] for info in infos if "plan" in info]
    assert sorted(map(id, played[: len(dataset)])) == sorted(map(id, dataset))


def test_bad_construction() -> None:
    with pytest.raises(ValueError, match="num_envs"):
        CoverageRoutingVecEnv(0)
    with pytest.raises(ValueError, match="unknown action_mode"):
        CoverageRoutingVecEnv(2, action_mode="x")
    vec = CoverageRoutingVecEnv(2, n_areas=3)
    with pytest.raises(RuntimeError, match="reset"):
        vec.step(np.zeros((2, 3), dtype=int))
    with pytest.raises(RuntimeError, match="reset"):
        vec.get_attr("mission")


def test_episode_missions_are_real_missions(tmp_path) -> None:
    """The VecEnv assembles the Mission objects of generated episodes directly (no re-validation):
    they must be indistinguishable from ``Mission(corners)``."""
    vec = CoverageRoutingVecEnv(3, n_areas=5, max_areas=6, regime="polygons", seed=4)
    obs = vec.reset()
    rng = np.random.default_rng(0)
    for _ in range(5):
        obs, _, dones, infos = vec.step(batch_masked_actions(obs, "joint", rng))
    assert dones.all()
    for info in infos:
        fast = info["mission"]
        slow = Mission(fast.corners, sweep_width=fast.sweep_width)  # full validation passes
        assert type(fast) is Mission and fast == slow and repr(fast) == repr(slow)
        assert sorted(vars(fast)) == sorted(vars(Mission(fast.corners, validate=False)))
        np.testing.assert_array_equal(fast.centers, slow.centers)
        assert fast.corners.shape == (5, 4, 2) and fast.centers.shape == (5, 2)
        assert not fast.corners.flags.writeable and not fast.centers.flags.writeable
        assert plan_cost(fast, info["plan"]) == plan_cost(slow, info["plan"])
        fast.save(tmp_path / "m.npz")
        assert Mission.load(tmp_path / "m.npz") == slow
