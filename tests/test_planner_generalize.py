"""A model trained at one size plans larger missions: ``Planner.load(..., max_areas=M)`` rebuilds the
policy for ``N = M`` with the same weights (tiny REINFORCE model trained here at N = 6, seconds)."""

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
TINY = dict(embed_dim=16, n_heads=2, n_layers=2, mode_dim=8)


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
    return export_checkpoint(checkpoint, tmp_path_factory.mktemp("w") / "tiny.zip", info)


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
def test_override_plans_small_missions_the_same_and_larger_ones_validly(which, checkpoint, weights) -> None:
    path = checkpoint if which == "checkpoint" else weights
    trained = Planner.load(path)
    bigger = Planner.load(path, max_areas=3 * TRAIN_N)
    assert trained.max_areas == TRAIN_N and bigger.max_areas == 3 * TRAIN_N
    before = {k: v.clone() for k, v in trained.backend.model.policy.state_dict().items()}
    after = bigger.backend.model.policy.state_dict()
    assert all(th.equal(before[k], after[k]) for k in before)  # same weights and running stats
    small = envs.make_missions("paper", TRAIN_N, 3, seed=5) + envs.make_missions("paper", 4, 2, seed=6)
    for decode, refine in (("greedy", None), ("symmetry", "mode_dp")):
        for a, b in zip(
            trained.plan(small, decode=decode, refine=refine),
            bigger.plan(small, decode=decode, refine=refine),
        ):
            assert _same(a, b), (decode, refine)
    large = envs.make_missions("paper", 3 * TRAIN_N, 2, seed=7)
    with pytest.raises(ValueError, match=r"has 18 areas.*max_areas=M"):
        trained.plan(large[0])
    for decode, refine in (("greedy", None), ("symmetry", "mode_dp")):
        for m, p in zip(large, bigger.plan(large, decode=decode, refine=refine)):
            assert sorted(p.order.tolist()) == list(range(m.n_areas))
            assert p.cost == pytest.approx(envs.plan_cost(m, p, "transit"), rel=1e-12)


def test_override_keeps_the_model_kind_and_a_shrunk_model_refuses_large_missions(checkpoint) -> None:
    from rf_sb3 import REINFORCE
    from rf_sb3.policy_backend import load_model

    model = load_model(checkpoint, max_areas=40)
    assert isinstance(model, REINFORCE)
    assert model.observation_space["area_mask"].shape == (40,) and model.action_space.nvec[0] == 40
    assert model.policy.observation_space == model.observation_space
    shrunk = Planner.load(checkpoint, max_areas=4)
    with pytest.raises(ValueError, match="has 5 areas; this model supports at most 4"):
        shrunk.plan(envs.make_missions("paper", 5, 1, seed=0)[0])


def test_memory_bound_applies_to_the_overridden_size(checkpoint, monkeypatch) -> None:
    """Missions are padded to the overridden N, so the estimate is of N = max_areas."""
    mission = envs.make_missions("paper", 5, 1, seed=1)[0]
    monkeypatch.setenv("RF_SB3_PLANNER_MEMORY_MB", "20")
    assert Planner.load(checkpoint).plan(mission).order.shape == (5,)  # N = 6 fits 20 MiB
    huge = Planner.load(checkpoint, max_areas=2000)
    with pytest.raises(PlannerMemoryError, match=r"of 2000 areas.*limit of 20 MiB"):
        huge.plan(mission)


@pytest.mark.parametrize("bad", [0, -3, 2.5, True, "20"])
def test_bad_max_areas_is_named(checkpoint, bad) -> None:
    with pytest.raises(ValueError, match="max_areas must be a positive integer"):
        Planner.load(checkpoint, max_areas=bad)
