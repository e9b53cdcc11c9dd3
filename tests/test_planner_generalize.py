"""A model trained at one size plans missions of any size: ``Planner.load(path)`` plays a batch larger
than the policy's ``N`` with a copy rebuilt for it (same weights); ``max_areas=M`` is only a cap
(tiny REINFORCE model trained here at N = 6, seconds)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch as th

import envs
from rf_sb3.planner import Planner
from rf_sb3.planner_memory import PlannerMemoryError
from rf_sb3.policy import RouteFormerPolicy
from rf_sb3.policy.observation import action_space, observation_space

TRAIN_N = 6
TINY = dict(embed_dim=16, n_attention_heads=2, n_layers=2, mode_dim=8)


@pytest.fixture(autouse=True)
def _one_thread():
    n = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(n)


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    from rf_sb3 import REINFORCE

    th.set_num_threads(1)
    env = envs.CoverageRoutingVecEnv(16, n_areas=TRAIN_N, max_areas=TRAIN_N, seed=0)
    model = REINFORCE(
        "RouteFormerPolicy",
        env,
        baseline="exponential",
        epoch_size=64,
        policy_kwargs={**TINY, "norm": "batch"},
        seed=0,
        device="cpu",
    )
    model.learn(16 * TRAIN_N * 3)  # a few updates: BatchNorm running stats move off their init
    path = tmp_path_factory.mktemp("ckpt") / "reinforce_n6.zip"
    model.save(path)
    return path


@pytest.fixture(scope="module")
def weights(checkpoint: Path, tmp_path_factory) -> Path:
    from rf_sb3.models.registry import ModelInfo
    from rf_sb3.models.weights import export_checkpoint

    info = ModelInfo(
        name="tiny", n=TRAIN_N, recipe="REINFORCE, 3 updates", cpu_hours=0.001, learning_curve="x.png"
    )
    return export_checkpoint(checkpoint, tmp_path_factory.mktemp("w") / "tiny.zip", info, trusted=True)


def _same(a: envs.Plan, b: envs.Plan) -> bool:
    return (
        np.array_equal(a.order, b.order)
        and np.array_equal(a.corners, b.corners)
        and np.array_equal(a.patterns, b.patterns)
        and a.cost == b.cost
    )


@pytest.mark.parametrize("kwargs", [{"norm": "batch"}, {"norm": "layer"}, {"knn": 3}])
def test_no_parameter_or_buffer_depends_on_max_areas(kwargs) -> None:
    """State dicts of policies built for N = 6 and N = 23: same keys, same shapes (BatchNorm's
    running statistics are per feature, not per node), so one set of weights serves any N."""
    small = RouteFormerPolicy(observation_space(6), action_space(6), lambda _: 1e-3, **TINY, **kwargs)
    large = RouteFormerPolicy(observation_space(23), action_space(23), lambda _: 1e-3, **TINY, **kwargs)
    a, b = small.state_dict(), large.state_dict()
    assert list(a) == list(b)
    assert any("running_mean" in k for k in a) == (kwargs.get("norm", "batch") == "batch")
    assert {k: tuple(v.shape) for k, v in a.items()} == {k: tuple(v.shape) for k, v in b.items()}
    large.load_state_dict(a, strict=True)


@pytest.mark.parametrize("which", ["checkpoint", "weights"])
def test_any_size_plans_small_missions_as_before_and_larger_ones_validly(which, checkpoint, weights) -> None:
    path = checkpoint if which == "checkpoint" else weights
    planner = Planner.load(path, trusted=True)
    assert planner.max_areas is None and planner.backend.trained_areas == TRAIN_N
    before = {k: v.clone() for k, v in planner.backend.model.policy.state_dict().items()}
    small = envs.make_missions("paper", TRAIN_N, 3, seed=5) + envs.make_missions("paper", 4, 2, seed=6)
    large = envs.make_missions("paper", 3 * TRAIN_N, 2, seed=7)
    for decode, refine, starts in (("greedy", None, 1), ("symmetry", "mode_dp", 1), ("greedy", None, 3)):
        alone = planner.plan(small, decode=decode, refine=refine, starts=starts)
        # the small missions planned beside a large one are padded to its size: same plans
        mixed = planner.plan([*small, large[0]], decode=decode, refine=refine, starts=starts)
        for a, b in zip(alone, mixed):
            assert _same(a, b), (decode, refine, starts)
        for m, p in zip(large, planner.plan(large, decode=decode, refine=refine, starts=starts)):
            assert sorted(p.order.tolist()) == list(range(m.n_areas))
            assert p.cost == pytest.approx(envs.plan_cost(m, p, "transit"), rel=1e-12)
    after = planner.backend.model.policy.state_dict()
    assert all(th.equal(before[k], after[k]) for k in before)  # the model's own policy untouched
    assert planner.backend.model.observation_space["area_mask"].shape == (TRAIN_N,)


def test_rebuilt_policies_are_cached_per_size_and_bounded(checkpoint) -> None:
    backend = Planner.load(checkpoint, trusted=True).backend
    sizes = [7, 8, 9, 10, 11, 8]
    for n in sizes:
        player = backend.player_for(envs.make_missions("paper", n, 1, seed=n))
        assert player.max_areas == n
        assert player.policy.training is False
    assert backend.player_for(envs.make_missions("paper", 8, 1, seed=0)) is player  # cached
    assert len(backend._players) == backend.CACHED_SIZES
    assert backend.player_for(envs.make_missions("paper", 5, 1, seed=0)) is backend.player


def test_load_model_override_keeps_the_model_kind(checkpoint) -> None:
    from rf_sb3 import REINFORCE
    from rf_sb3.models.loading import load_model

    model = load_model(checkpoint, max_areas=40, trusted=True)
    assert isinstance(model, REINFORCE)
    assert model.observation_space["area_mask"].shape == (40,) and model.action_space.nvec[0] == 40
    assert model.policy.observation_space == model.observation_space


def test_max_areas_is_a_cap(checkpoint) -> None:
    capped = Planner.load(checkpoint, max_areas=4, trusted=True)
    assert capped.max_areas == 4
    assert capped.plan(envs.make_missions("paper", 4, 1, seed=0)[0]).order.shape == (4,)
    with pytest.raises(ValueError, match="mission 0 has 5 areas; this planner is capped at 4"):
        capped.plan(envs.make_missions("paper", 5, 1, seed=0)[0])


def test_memory_bound_applies_to_the_padded_size(checkpoint, monkeypatch) -> None:
    """Missions are padded to the largest of the call, so the estimate is of that size."""
    monkeypatch.setenv("RF_SB3_PLANNER_MEMORY_MB", "20")
    planner = Planner.load(checkpoint, trusted=True)
    assert planner.plan(envs.make_missions("paper", 5, 1, seed=1)[0]).order.shape == (5,)  # N = 6 fits
    monkeypatch.setenv("RF_SB3_PLANNER_MEMORY_MB", "17")  # 60 areas: about 19 MiB
    with pytest.raises(PlannerMemoryError, match=r"of 60 areas.*limit of 17 MiB"):
        planner.plan(envs.make_missions("paper", 60, 1, seed=1)[0])


@pytest.mark.parametrize("bad", [0, -3, 2.5, True, "20"])
def test_bad_max_areas_is_named(checkpoint, bad) -> None:
    with pytest.raises(ValueError, match="max_areas must be a positive integer"):
        Planner.load(checkpoint, max_areas=bad, trusted=True)


def test_small_batches_of_a_large_model_are_not_padded_to_its_size(checkpoint: Path) -> None:
    """A model built for N plays a batch whose largest mission has at most N / 2 areas at that
    size (a 100-area model's 20-area windows are not padded to 100), larger batches as before."""
    planner = Planner.load(checkpoint, trusted=True)
    backend = planner.backend
    small = envs.make_missions("paper", TRAIN_N // 2, 3, seed=21)
    assert backend.padded_areas(small) == TRAIN_N // 2
    assert backend.padded_areas(envs.make_missions("paper", TRAIN_N // 2 + 1, 1, seed=22)) == TRAIN_N
    assert backend.padded_areas(envs.make_missions("paper", TRAIN_N + 3, 1, seed=23)) == TRAIN_N + 3
    assert backend.player_for(small).max_areas == TRAIN_N // 2
    for m, p in zip(small, planner.plan(small, decode="symmetry", refine="mode_dp")):
        assert sorted(p.order.tolist()) == list(range(m.n_areas))
        assert p.cost == pytest.approx(envs.plan_cost(m, p), rel=1e-9)
