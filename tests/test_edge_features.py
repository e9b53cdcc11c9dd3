"""The encoder's edge features (``edge_features="center"`` | ``"corners"``): values, the fast
inference kernel and decode against the general paths, saving, and the exact warm start of a
``"corners"`` model from a ``"center"`` one."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from _env_helpers import small_policy

import rf_sb3.policy.encoder as encoder_module
import rf_sb3.policy.player as player_module
from envs import make_missions
from envs.vec_env import CoverageRoutingVecEnv
from rf_sb3 import Imitation
from rf_sb3.algos import init_policy_from
from rf_sb3.models.registry import ModelInfo
from rf_sb3.models.weights import export_checkpoint, load_weights
from rf_sb3.policy import DecodeState, EpisodePlayer, reset_observation, to_tensors
from rf_sb3.policy.encoder import corner_distances, n_edge_features
from rf_sb3.policy.fast_decode import fast_decode_applies
from rf_sb3.policy.player import rollout

th.set_num_threads(1)
TINY = dict(embed_dim=16, n_attention_heads=2, n_layers=2)
N = 5


def obs_of(missions, n: int) -> dict[str, th.Tensor]:
    return to_tensors(reset_observation(missions, max_areas=n))


def trained_stats(policy, n: int) -> None:
    """Move the BatchNorm running statistics away from their initial values, then eval mode."""
    policy.set_training_mode(True)
    with th.no_grad():
        for seed in range(3):
            policy.encode(obs_of(make_missions("dense", n, 4, seed=seed), n))
    policy.set_training_mode(False)


def make_algo(edge_features: str = "center", seed: int = 0) -> Imitation:
    env = CoverageRoutingVecEnv(8, n_areas=N, seed=0, regime="dense")
    kwargs = {**TINY, "edge_features": edge_features}
    return Imitation(
        "RouteFormerPolicy", env, policy_kwargs=kwargs, n_workers=0, val_missions=None, seed=seed
    )


def test_corner_distances_are_every_corner_pair() -> None:
    corners = th.as_tensor(np.stack([m.corners for m in make_missions("dense", 4, 2, seed=1)]))
    got = corner_distances(corners)
    assert got.shape == (2, 4, 4, 16)
    b, i, j, a, c = 1, 2, 0, 3, 1
    assert th.isclose(
        got[b, i, j, a * 4 + c], th.linalg.norm(corners[b, i, a] - corners[b, j, c]), rtol=1e-12
    )
    back = got[:, 0, 2].view(2, 4, 4).transpose(1, 2)  # the edge j -> i: the same pairs, transposed
    assert th.equal(got[:, 2, 0].view(2, 4, 4), back)
    assert n_edge_features("center", 4) == 1 and n_edge_features("corners", 4) == 17
    with pytest.raises(ValueError, match="unknown edge_features 'exits'"):
        small_policy(4, edge_features="exits")


def test_default_is_the_center_distance_only() -> None:
    policy = small_policy(4)
    assert policy.encoder.edge_features == "center"
    assert policy.encoder.edge_embed.weight.shape == (32, 1)  # the shipped models' shape
    assert policy._get_constructor_parameters()["edge_features"] == "center"
    assert small_policy(4, edge_features="corners").encoder.edge_embed.weight.shape == (32, 17)


def test_corners_kernel_and_eager_layers_agree(monkeypatch: pytest.MonkeyPatch) -> None:
    """The TorchScript kernel (no gradients) equals the eager layers bit for bit, and the
    autograd path to float rounding, alone and in a padded batch; k-NN over every area equals dense."""
    policy = small_policy(6, edge_features="corners")
    trained_stats(policy, 6)
    batches = [
        make_missions("dense", 6, 1, seed=7),
        make_missions("dense", 4, 2, seed=8) + make_missions("dense", 6, 1, seed=9),
    ]
    with th.inference_mode():
        kernel = [policy.encode(obs_of(ms, 6)).nodes for ms in batches]
    grad = [policy.encode(obs_of(ms, 6)).nodes.detach() for ms in batches]
    monkeypatch.setattr(encoder_module.GatedGCNLayer, "inference_params", lambda self: None)
    with th.inference_mode():
        eager = [policy.encode(obs_of(ms, 6)).nodes for ms in batches]
    knn = small_policy(6, edge_features="corners", knn=5)
    knn.load_state_dict(policy.state_dict())
    knn.set_training_mode(False)
    with th.inference_mode():
        via_knn = [knn.encode(obs_of(ms, 6)).nodes for ms in batches]
    for k, e, g, v in zip(kernel, eager, grad, via_knn):
        assert th.equal(k, e)
        assert th.allclose(k, g, atol=1e-6) and th.allclose(k, v, atol=1e-6)
        assert k.abs().sum() > 0


def test_corner_features_are_permutation_equivariant() -> None:
    policy = small_policy(6, edge_features="corners")
    trained_stats(policy, 6)
    missions = make_missions("dense", 6, 3, seed=4)
    perm = np.random.default_rng(0).permutation(6)
    from envs import Mission

    permuted = [Mission(m.corners[perm], sweep_width=m.sweep_width) for m in missions]
    with th.no_grad():
        h, h_p = policy.encode(obs_of(missions, 6)).nodes, policy.encode(obs_of(permuted, 6)).nodes
    assert th.allclose(h[:, perm], h_p, atol=1e-5)


@pytest.mark.parametrize("solved", [False, True])
def test_fast_decode_with_corner_features_equals_the_general_loop(
    monkeypatch: pytest.MonkeyPatch, solved: bool
) -> None:
    policy = small_policy(8, seed=2, edge_features="corners")
    trained_stats(policy, 8)
    player = EpisodePlayer(policy, solved_heads=("start", "pattern") if solved else ())
    obs = player.observe(make_missions("dense", 8, 5, seed=3))
    with th.inference_mode():
        assert fast_decode_applies(policy, policy.encode(obs), DecodeState.from_obs(obs)) == 8
        fast = player.play(obs, deterministic=True)
        monkeypatch.setattr(player_module, "fast_decode_applies", lambda *args: None)
        slow = player.play(obs, deterministic=True)
    assert th.equal(fast.actions, slow.actions)
    assert th.equal(fast.step_log_probs, slow.step_log_probs)
    assert th.equal(fast.costs, slow.costs)


def test_warm_start_of_corner_features_from_a_center_model_is_exact(tmp_path) -> None:
    source = make_algo("center")
    source.learn(8 * N)  # trained weights and running statistics
    source.save(tmp_path / "center.zip")
    for init in (source, tmp_path / "center.zip"):
        target = make_algo("corners", seed=1)
        init_policy_from(target, init)
        own, src = target.policy.state_dict(), source.policy.state_dict()
        assert set(own) == set(src)
        for k, v in src.items():
            if k == "encoder.edge_embed.weight":
                assert th.equal(own[k][:, :1], v) and not own[k][:, 1:].any()
            else:
                assert th.equal(own[k], v), k
    source.policy.set_training_mode(False)
    target.policy.set_training_mode(False)
    obs = obs_of(make_missions("dense", N, 6, seed=11), N)
    with th.inference_mode():
        a, b = source.policy.encode(obs).nodes, target.policy.encode(obs).nodes
        ra = rollout(source.policy, obs, deterministic=True)
        rb = rollout(target.policy, obs, deterministic=True)
    assert th.allclose(a, b, atol=1e-6)
    assert th.equal(ra.actions, rb.actions)
    assert th.allclose(ra.step_log_probs, rb.step_log_probs, atol=1e-6)
    target.learn(8 * N)  # the new columns train
    assert target.policy.encoder.edge_embed.weight[:, 1:].any()
    target.save(tmp_path / "corners.zip")
    loaded = Imitation.load(tmp_path / "corners.zip", env=CoverageRoutingVecEnv(8, n_areas=N, seed=0))
    assert loaded.policy.encoder.edge_features == "corners"
    for k, v in target.policy.state_dict().items():
        assert th.equal(v, loaded.policy.state_dict()[k]), k
    shipped = load_weights(
        export_checkpoint(tmp_path / "corners.zip", tmp_path / "w.zip", ModelInfo(name="w"), trusted=True)
    )
    assert shipped.policy.encoder.edge_features == "corners"  # the option travels in policy_kwargs
    assert th.equal(shipped.policy.encoder.edge_embed.weight, target.policy.encoder.edge_embed.weight)


def test_warm_start_rejects_the_reverse_and_other_widths() -> None:
    corners = make_algo("corners")
    center = make_algo("center", seed=1)
    before = {k: v.clone() for k, v in center.policy.state_dict().items()}
    with pytest.raises(ValueError, match=r"encoder\.edge_embed\.weight \(16, 17\) -> \(16, 1\)"):
        init_policy_from(center, corners)
    assert all(th.equal(before[k], v) for k, v in center.policy.state_dict().items())  # nothing copied
    wider = Imitation(
        "RouteFormerPolicy",
        CoverageRoutingVecEnv(8, n_areas=N, seed=0),
        policy_kwargs={**TINY, "embed_dim": 32, "edge_features": "corners"},
        n_workers=0,
        val_missions=None,
    )
    with pytest.raises(ValueError, match="does not fit"):
        init_policy_from(wider, center)
