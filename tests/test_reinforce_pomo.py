"""POMO's shared baseline with ×8 symmetry augmentation: the augmented batch, its baseline, the
batch arithmetic, errors, save/load/resume and real updates."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

import envs
from envs.vec_env import CoverageRoutingVecEnv
from rf_sb3 import REINFORCE
from rf_sb3.algos.baselines import SharedBaseline, make_baseline
from rf_sb3.policy import EpisodePlayer, RouteFormerPolicy
from rf_sb3.policy.observation import action_space, observation_space
from rf_sb3.symmetry import TRANSFORMS, map_decisions_back, transform_mission
from rf_sb3.train_config import build_model

th.set_num_threads(1)
TINY = dict(embed_dim=16, n_attention_heads=2, n_layers=1)


def make_algo(num_envs: int = 32, n_rollouts: int = 2, augment: int = 8, n_areas: int = 5, **kw) -> REINFORCE:
    env = CoverageRoutingVecEnv(num_envs, n_areas=n_areas, seed=0)
    return REINFORCE(
        "RouteFormerPolicy",
        env,
        baseline="shared",
        baseline_kwargs={"n_rollouts": n_rollouts, "augment": augment},
        policy_kwargs=TINY,
        epoch_size=64,
        seed=0,
        **kw,
    )


# -------------------------------------------------------------------------- the batch
def test_augmented_batch_holds_each_missions_8_symmetries() -> None:
    missions = envs.make_missions("paper", 5, 3, seed=0)
    bl = make_baseline("shared", n_rollouts=2, augment=8)
    assert bl.rows_per_mission == 16
    rows = bl.expand(missions)
    assert len(rows) == 3 * 16
    for i, mission in enumerate(missions):
        group = rows[16 * i : 16 * (i + 1)]
        for j, name in enumerate(TRANSFORMS):  # symmetry-major within a mission, then start
            want = transform_mission(mission, name).corners
            for s in range(2):
                np.testing.assert_allclose(group[2 * j + s].corners, want)
        # eight different frames of the same mission (the identity first)
        assert group[0] is mission
        frames = {group[2 * j].corners.round(9).tobytes() for j in range(8)}
        assert len(frames) == 8
    assert bl.first_areas(3, 5).tolist() == [0, 1] * 24


def test_augmented_rows_cost_what_their_plans_cost_in_the_original_mission() -> None:
    """Paper-regime areas are axis-aligned rectangles: any plan of a symmetric image, mapped back to
    the drawn mission, costs there exactly what it cost in the image."""
    n = 6
    missions = envs.make_missions("paper", n, 2, seed=4)
    bl = make_baseline("shared", n_rollouts=3, augment=8)
    rows = bl.expand(missions)
    th.manual_seed(0)
    policy = RouteFormerPolicy(observation_space(n), action_space(n), lambda _: 1e-3, **TINY)
    ep = EpisodePlayer(policy).play(rows, first_areas=bl.first_areas(2, n))
    costs = ep.costs.numpy()
    names = list(TRANSFORMS)
    for r, row in enumerate(rows):
        mission, name = missions[r // 24], names[(r % 24) // 3]
        order, corners, patterns = ep.decisions(r)
        assert order[0] == r % 3  # the forced start is the same area in every frame
        back = map_decisions_back(mission, row, name, order, corners, patterns)
        plan = envs.Plan(*back, cost=0.0, transit=0.0, coverage=0.0)
        assert envs.plan_cost(mission, plan) == pytest.approx(costs[r], rel=1e-5)


def test_baseline_is_the_mean_over_the_missions_whole_group() -> None:
    bl = make_baseline("shared", n_rollouts=2, augment=4)
    costs = th.arange(16, dtype=th.float32)  # 2 missions x 4 symmetries x 2 starts
    values = bl.values([], {}, costs)
    assert values.tolist() == [3.5] * 8 + [11.5] * 8
    logs = bl.update(costs)
    assert logs["baseline/rows_per_mission"] == 8.0
    assert logs["baseline/group_cost_std"] == pytest.approx(float(th.arange(8.0).std()))
    with pytest.raises(ValueError, match=r"12 rows are not whole groups of n_rollouts \* augment = 8"):
        bl.values([], {}, costs[:12])
    # augmentation alone (one start): the group is the mission's symmetric copies
    only = make_baseline("shared", n_rollouts=1, augment=8)
    assert only.rows_per_mission == 8 and only.first_areas(2, 5).tolist() == [0] * 16
    assert only.values([], {}, costs).tolist() == [3.5] * 8 + [11.5] * 8


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"augment": 0}, r"augment must be 1 \(none\) to 8 square symmetries, got 0"),
        ({"augment": 9}, r"augment must be 1 \(none\) to 8 square symmetries, got 9"),
        ({"augment": 2.5}, r"augment must be an integer, got 2.5"),
        ({"augment": True}, r"augment must be an integer, got True"),
        (
            {"n_rollouts": 1},
            r"n_rollouts must be >= 2 \(or >= 1 with augment > 1\), got n_rollouts=1 with augment=1",
        ),
        ({"n_rollouts": 0, "augment": 8}, r"n_rollouts must be >= 2 .* got n_rollouts=0 with augment=8"),
        ({"augmentation": 8}, r"baseline 'shared': bad baseline_kwargs \['augmentation'\]"),
    ],
)
def test_bad_options_are_clear_errors(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        make_baseline("shared", **kwargs)


def test_batch_arithmetic_rows_are_missions_x_starts_x_symmetries() -> None:
    algo = make_algo(num_envs=32, n_rollouts=2, augment=8)
    assert algo.batch_size == 2  # 32 rows = 2 missions x 2 starts x 8 symmetries
    with pytest.raises(
        ValueError, match=r"env.num_envs=24 is not a multiple of \(n_rollouts=2 starts x augment=8"
    ):
        make_algo(num_envs=24)
    with pytest.raises(
        ValueError, match=r"batch_size=4 conflicts with the env: 32 env rows / \(n_rollouts=2"
    ):
        make_algo(num_envs=32, batch_size=4)
    with pytest.raises(ValueError, match=r"n_rollouts=6 exceeds the 5 areas"):
        make_algo(num_envs=48, n_rollouts=6, augment=8).learn(5 * 48)
    # the gym id form sizes the env: batch_size missions x rows_per_mission
    by_id = REINFORCE(
        "RouteFormerPolicy",
        "RouteFormer/CoverageRouting-v0",
        batch_size=3,
        env_kwargs={"n_areas": 5},
        baseline="shared",
        baseline_kwargs={"n_rollouts": 2, "augment": 8},
        policy_kwargs=TINY,
        epoch_size=3,
    )
    assert by_id.env.num_envs == 48 and by_id.batch_size == 3


def test_train_config_n_envs_counts_rows() -> None:
    """``rf-sb3 train``'s config: ``n_envs`` is the env's rows (as in rl-zoo), not multiplied again."""
    config = {
        "n_envs": 32,
        "policy": "RouteFormerPolicy",
        "baseline": "shared",
        "baseline_kwargs": {"n_rollouts": 2, "augment": 8},
        "epoch_size": 64,
        "policy_kwargs": TINY,
    }
    model, _ = build_model("reinforce", config, env_kwargs={"n_areas": 5}, seed=0)
    assert model.env.num_envs == 32 and model.batch_size == 2
    with pytest.raises(ValueError, match=r"env.num_envs=40 is not a multiple of"):
        build_model("reinforce", {**config, "n_envs": 40}, env_kwargs={"n_areas": 5}, seed=0)


# -------------------------------------------------------------------------- training
def test_real_updates_play_every_symmetry_and_learn(monkeypatch) -> None:
    algo = make_algo(num_envs=32, n_rollouts=2, augment=8)
    played: list[list] = []
    original = algo.play

    def spy(policy, missions, *args, **kwargs):
        played.append(list(missions))
        return original(policy, missions, *args, **kwargs)

    monkeypatch.setattr(algo, "play", spy)
    before = [p.detach().clone() for p in algo.policy.parameters()]
    algo.learn(total_timesteps=5 * 32 * 3)
    assert algo._n_updates == 3 and algo.num_timesteps == 5 * 32 * 3
    assert algo._missions_done == 3 * 2  # distinct missions: 2 per update
    assert len(played) == 3 and all(len(rows) == 32 for rows in played)
    for rows in played:
        for m in range(2):
            group = rows[16 * m : 16 * (m + 1)]
            for j, name in enumerate(TRANSFORMS):
                np.testing.assert_allclose(group[2 * j].corners, transform_mission(group[0], name).corners)
    assert played[0][0] is not played[1][0]  # fresh missions every update
    assert algo._train_logs["baseline/rows_per_mission"] == 16.0
    assert algo._train_logs["baseline/group_cost_std"] > 0
    assert np.isfinite(algo._train_logs["train/loss"])
    assert any(not th.equal(a, b) for a, b in zip(before, algo.policy.parameters()))


def test_save_load_resume_gives_the_identical_next_update(tmp_path) -> None:
    algo = make_algo(num_envs=32, n_rollouts=2, augment=8)
    algo.learn(total_timesteps=5 * 32 * 2)
    path = tmp_path / "pomo8.zip"
    algo.save(path)
    algo.learn(total_timesteps=5 * 32 * 1, reset_num_timesteps=False)
    expected = [p.detach().clone() for p in algo.policy.parameters()]

    loaded = REINFORCE.load(path, env=CoverageRoutingVecEnv(32, n_areas=5, seed=0))
    assert isinstance(loaded.baseline, SharedBaseline)
    assert (loaded.baseline.n_starts, loaded.baseline.augment, loaded.batch_size) == (2, 8, 2)
    assert loaded.baseline_kwargs == {"n_rollouts": 2, "augment": 8}
    loaded.learn(total_timesteps=5 * 32 * 1, reset_num_timesteps=False)
    for a, b in zip(expected, loaded.policy.parameters()):
        th.testing.assert_close(a, b)
    # an env that does not fit the saved augmentation is refused by name
    with pytest.raises(
        ValueError, match=r"env.num_envs=8 is not a multiple of \(n_rollouts=2 starts x augment=8"
    ):
        REINFORCE.load(path, env=CoverageRoutingVecEnv(8, n_areas=5, seed=0))


def test_tuning_fits_n_rollouts_so_the_groups_divide_n_envs() -> None:
    from tuning.constraints import fit_config

    config = {"n_envs": 32, "baseline": "shared", "baseline_kwargs": {"n_rollouts": 8, "augment": 8}}
    fitted, notes = fit_config("reinforce", config, n_areas=20, chunk_steps=2000, fixed={})
    assert fitted["baseline_kwargs"] == {"n_rollouts": 4, "augment": 8}
    assert any(
        "n_rollouts 8 -> 4 (n_rollouts * augment=8 rows per mission must divide n_envs=32)" in n
        for n in notes
    )
    plain, _ = fit_config("reinforce", {**config, "baseline_kwargs": {"n_rollouts": 8}}, 5, 2000, {})
    assert plain["baseline_kwargs"] == {"n_rollouts": 4}  # at most n_areas, then a divisor of 32


def test_rows_of_one_frame_share_one_encoding_and_play_the_same_episodes(monkeypatch) -> None:
    """A mission frame's starts are encoded once; the episodes, their costs, log-probabilities and
    gradients are those of encoding every row (rows that are copies)."""
    import copy

    algo = make_algo(num_envs=32, n_rollouts=2, augment=8)
    algo.policy.set_training_mode(True)
    rows = algo.baseline.expand(algo.draw_missions(2))
    first = algo.baseline.first_areas(2, 5)
    batches: list[int] = []
    encode = algo.policy.encode
    monkeypatch.setattr(algo.policy, "encode", lambda obs: batches.append(len(obs["corners"])) or encode(obs))
    results = []
    for played in (rows, [copy.copy(m) for m in rows]):
        th.manual_seed(3)
        costs, log_prob, _, obs = algo.play(algo.policy, played, deterministic=False, first_areas=first)
        algo.policy.zero_grad()
        log_prob.mean().backward()
        grads = [p.grad.clone() for p in algo.policy.parameters() if p.grad is not None]
        results.append((costs.detach(), log_prob.detach(), obs["corners"], grads))
    assert batches == [16, 32]  # 2 missions x 8 frames, then all 32 rows
    (c1, l1, o1, g1), (c2, l2, o2, g2) = results
    th.testing.assert_close(c1, c2)
    th.testing.assert_close(l1, l2)
    th.testing.assert_close(o1, o2)  # the returned observation has every row
    assert len(g1) == len(g2) > 0
    for a, b in zip(g1, g2):
        th.testing.assert_close(a, b, rtol=1e-3, atol=1e-5)  # summation order differs
