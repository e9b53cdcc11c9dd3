"""Warm start of a deeper encoder (``n_layers`` + k) from a saved shallower model: the copied
weights are the source's, the new layers start near identity (the same greedy plans), they train,
and every other difference is still refused with nothing copied."""

from __future__ import annotations

import pytest
import torch as th

from envs import make_missions
from envs.vec_env import CoverageRoutingVecEnv
from rf_sb3 import Imitation
from rf_sb3.algos import init_policy_from
from rf_sb3.algos.warm_start import DEEPEN_SCALE, deepen_encoder_state, encoder_depth
from rf_sb3.policy import EpisodePlayer

th.set_num_threads(1)
N = 6
TINY = dict(embed_dim=16, n_attention_heads=2)


def make_algo(n_layers: int, seed: int = 0, **kwargs: object) -> Imitation:
    return Imitation(
        "RouteFormerPolicy",
        CoverageRoutingVecEnv(8, n_areas=N, seed=0),
        policy_kwargs={**TINY, "n_layers": n_layers, **kwargs},
        n_workers=0,
        val_missions=None,
        seed=seed,
    )


@pytest.fixture(scope="module")
def source(tmp_path_factory: pytest.TempPathFactory) -> tuple[Imitation, object]:
    algo = make_algo(2)
    algo.learn(16 * N)  # trained weights and running statistics, away from their initialization
    path = tmp_path_factory.mktemp("deeper") / "shallow.zip"
    algo.save(path)
    return algo, path


@pytest.mark.parametrize("n_layers", [3, 4])
def test_a_deeper_encoder_starts_from_a_shallower_model_and_plans_as_it_does(source, n_layers) -> None:
    shallow, path = source
    deep = make_algo(n_layers, seed=1)
    init_policy_from(deep, path)
    src, own = shallow.policy.state_dict(), deep.policy.state_dict()
    assert encoder_depth(src) == 2 and encoder_depth(own) == n_layers
    for key, value in src.items():
        assert th.equal(own[key], value), key  # every source weight where it was
    new_norms = ["encoder.layers.1.norm_e.layer"] + [
        f"encoder.layers.{i}.norm_h.layer" for i in range(2, n_layers)
    ]
    new_norms += [f"encoder.layers.{i}.norm_e.layer" for i in range(2, n_layers - 1)]
    for norm in new_norms:
        assert th.all(own[f"{norm}.weight"] == DEEPEN_SCALE), norm
        assert not own[f"{norm}.bias"].any(), norm
    # the new layers' linear maps keep the deeper model's own (random) initialization
    assert own["encoder.layers.1.A.weight"].abs().sum() > 0
    assert own[f"encoder.layers.{n_layers - 1}.U.weight"].abs().sum() > 0

    missions = make_missions("paper", N, 32, seed=5)
    shallow_plans = EpisodePlayer(shallow.policy).greedy(missions)
    deep_plans = EpisodePlayer(deep.policy).greedy(missions)
    for a, b in zip(shallow_plans, deep_plans, strict=True):
        assert th.equal(a.actions, b.actions)
        assert th.allclose(a.costs, b.costs)
        assert th.allclose(a.step_log_probs, b.step_log_probs, atol=0.02)

    before = own[f"encoder.layers.{n_layers - 1}.norm_h.layer.weight"].clone()
    deep.learn(8 * N)
    after = deep.policy.state_dict()[f"encoder.layers.{n_layers - 1}.norm_h.layer.weight"]
    assert not th.equal(before, after)  # the new layer is not stuck at its small start


def test_a_deeper_start_refuses_other_differences_and_the_reverse(source) -> None:
    shallow, path = source
    wider = make_algo(3, embed_dim=32)
    before = {k: v.clone() for k, v in wider.policy.state_dict().items()}
    with pytest.raises(ValueError, match="2-layer encoder and this model's has 3"):
        init_policy_from(wider, path)
    assert all(th.equal(before[k], v) for k, v in wider.policy.state_dict().items())  # nothing copied

    shallower = make_algo(1)
    before = {k: v.clone() for k, v in shallower.policy.state_dict().items()}
    with pytest.raises(ValueError, match="does not fit"):
        init_policy_from(shallower, path)
    assert all(th.equal(before[k], v) for k, v in shallower.policy.state_dict().items())

    no_norm = make_algo(3, norm="none")
    assert deepen_encoder_state(no_norm.policy.state_dict(), shallow.policy.state_dict()) is None
