"""Imitation's mixed sizes (``mission_sizes``): label batches of drawn sizes, a pure function of
the seed and position (inline or in a worker), teacher-forced by the policy's size views."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

from envs.vec_env import CoverageRoutingVecEnv
from rf_sb3.algos.imitation import Imitation
from rf_sb3.algos.labels import SolverLabels

POLICY_KWARGS = {"n_layers": 1, "embed_dim": 16, "n_attention_heads": 2, "mode_dim": 8}


def make_algo(sizes=(4, 6, 8), weights=None, **kwargs) -> Imitation:
    env = CoverageRoutingVecEnv(4, n_areas=8, max_areas=8, seed=0)
    return Imitation("RouteFormerPolicy", env, mission_sizes=None if sizes is None else list(sizes),
                     mission_size_weights=weights, n_workers=0, eval_freq=0, policy_kwargs=POLICY_KWARGS,
                     seed=3, device="cpu", **kwargs)  # fmt: skip


def test_label_batches_draw_their_size_and_repeat_from_seed_and_position():
    source = SolverLabels(
        n_areas=99, batch_size=2, seed=5, mission_sizes=[4, 7], mission_size_weights=[0.5, 0.5]
    )
    sizes = [source.batch_at(i).order.shape[1] for i in range(12)]
    assert set(sizes) == {4, 7} and source.n_areas == 7
    again = SolverLabels(
        n_areas=99, batch_size=2, seed=5, mission_sizes=[4, 7], mission_size_weights=[0.5, 0.5]
    )
    for i in (0, 3, 11):
        a, b = source.batch_at(i), again.batch_at(i)
        assert np.array_equal(a.order, b.order) and np.array_equal(a.corners, b.corners)
    with SolverLabels(batch_size=2, seed=5, n_workers=1, mission_sizes=[4, 7], position=3) as worker:
        worker.start()
        got = worker.next_batch()
    assert np.array_equal(got.order, source.batch_at(3).order)  # a worker solves the same batch
    # without mission_sizes, the batches are those of before (n_areas, default_rng([seed, i]))
    plain = SolverLabels(n_areas=6, batch_size=2, seed=5)
    one = SolverLabels(n_areas=99, batch_size=2, seed=5, mission_sizes=[6])
    assert np.array_equal(plain.batch_at(2).corners, one.batch_at(2).corners)


def test_weights_pick_the_sizes():
    source = SolverLabels(batch_size=1, seed=1, mission_sizes=[3, 5], mission_size_weights=[1.0, 0.0])
    assert {source.batch_at(i).order.shape[1] for i in range(8)} == {3}


def test_updates_learn_every_size_on_the_one_policy():
    algo = make_algo(weights=[1, 1, 1], val_missions=6)
    assert sorted(m.n_areas for m in algo.val_missions) == [4, 4, 6, 6, 8, 8]
    before = {k: v.clone() for k, v in algo.policy.state_dict().items()}
    seen = []
    original = algo.train
    algo.train = lambda labels: (seen.append(labels.order.shape[1]), original(labels))[1]
    algo.learn(4 * 8 * 6)
    assert len(set(seen)) > 1  # several sizes were drawn
    changed = [k for k, v in algo.policy.state_dict().items() if not th.equal(v, before[k])]
    assert any("encoder" in k for k in changed) and any("decoders.area" in k for k in changed)
    costs = algo.greedy_costs(algo.val_missions)
    assert costs.shape == (6,) and np.isfinite(costs).all()


def test_saved_and_loaded_model_keeps_its_sizes_and_validation_missions(tmp_path):
    import zipfile

    from rf_sb3.models.loading import load_model

    algo = make_algo(sizes=(4, 8), val_missions=5)
    algo.learn(4 * 8)
    algo.save(tmp_path / "m.zip")
    assert all(hasattr(m, "n_areas") for m in algo.val_missions)  # the live model keeps Mission objects
    with zipfile.ZipFile(tmp_path / "m.zip") as zf:
        assert b"__missions__" in zf.read("data")  # stored as plain arrays, not pickled Missions
    back = Imitation.load(tmp_path / "m.zip", env=CoverageRoutingVecEnv(4, n_areas=8, max_areas=8, seed=0))
    assert back.mission_sizes == [4, 8] and back.mission_size_weights == [0.5, 0.5]
    assert [m.n_areas for m in back.val_missions] == [m.n_areas for m in algo.val_missions]
    assert all(np.array_equal(a.corners, b.corners) for a, b in zip(back.val_missions, algo.val_missions))
    back.learn(4 * 8, reset_num_timesteps=False)
    assert load_model(tmp_path / "m.zip", trusted=True).policy is not None  # the planner's loader reads it


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"sizes": (4, 12)}, "mission_sizes: 12 areas exceed the env's max_areas=8"),
        ({"sizes": (4, 1)}, r"mission_sizes\[1\] = 1"),
        ({"sizes": (4, 6), "weights": [1.0]}, "mission_size_weights has 1 entries for 2"),
        ({"sizes": (4, 6), "label_file": "x.npz"}, "a label_file holds one size"),
    ],
)
def test_bad_mission_sizes_are_named(kwargs, message):
    sizes = kwargs.pop("sizes")
    with pytest.raises(ValueError, match=message):
        make_algo(sizes=sizes, **kwargs)


def test_the_zoo_config_builds_a_mixed_size_model():
    from rf_sb3.train_config import build_model, load_config

    config = load_config("zoo_configs/imitation_mixed_size.yml")
    tiny = {**config, "n_envs": 2, "n_workers": 0, "val_missions": 0, "policy_kwargs": POLICY_KWARGS}
    tiny["mission_sizes"], tiny["mission_size_weights"] = [6, 12], None
    model, _ = build_model("imitation", tiny, {"n_areas": 12, "max_areas": 12})
    assert isinstance(model, Imitation) and model.mission_sizes == [6, 12]
    assert model.label_source.n_areas == 12
