"""Gated-GCN encoder: permutation equivariance, padding invariance (masked statistics), k-NN, options."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import torch as th

from envs import Mission, make_missions
from rf_sb3.policy import GatedGCNEncoder, RouteFormerPolicy, reset_observation, to_tensors
from rf_sb3.policy.observation import action_space, observation_space
from rf_sb3.policy.state import MissionTensors

th.set_num_threads(1)
SMALL = {"embed_dim": 32, "n_layers": 3, "n_attention_heads": 4, "mode_dim": 16}


def make_policy(n: int, norm: str, seed: int = 0, **kwargs) -> RouteFormerPolicy:
    th.manual_seed(seed)
    return RouteFormerPolicy(
        observation_space(n), action_space(n), lambda _: 1e-3, norm=norm, **{**SMALL, **kwargs}
    )


def obs_of(missions: list[Mission], n: int) -> dict[str, th.Tensor]:
    return to_tensors(reset_observation(missions, max_areas=n))


def permuted(m: Mission, perm: np.ndarray) -> Mission:
    return Mission(m.corners[perm], sweep_width=m.sweep_width)


def area_probs(policy: RouteFormerPolicy, obs: dict) -> th.Tensor:
    with th.no_grad():
        return policy.get_distribution(obs).head_log_probs(0, ()).exp()


@pytest.mark.parametrize("norm", ["layer", "none", "batch", "batch_stats"])
@pytest.mark.parametrize("training", [False, True])
def test_permutation_equivariance(norm: str, training: bool) -> None:
    missions = make_missions("paper", 8, 4, seed=3)
    perm = np.random.default_rng(0).permutation(8)
    policy = make_policy(8, norm)
    policy.set_training_mode(training)
    obs, obs_p = obs_of(missions, 8), obs_of([permuted(m, perm) for m in missions], 8)
    with th.no_grad():
        h = policy.encode(obs).nodes
        h_p = policy.encode(obs_p).nodes
    assert th.allclose(h[:, perm], h_p, atol=1e-5)
    assert th.allclose(area_probs(policy, obs)[:, perm], area_probs(policy, obs_p), atol=1e-6)


@pytest.mark.parametrize("norm", ["layer", "none", "batch", "batch_stats"])
@pytest.mark.parametrize("knn", [None, 3])
def test_padding_leaves_the_distribution_unchanged(norm: str, knn: int | None) -> None:
    """Padded areas never influence real ones, normalization statistics included.

    For ``batch``/``batch_stats`` this holds for the same batch (statistics over real nodes/edges
    only); the output of one mission still depends on the other missions of a batch in training
    mode (``batch``) and always (``batch_stats``): see ``test_batch_dependence``.
    """
    missions = make_missions("paper", 6, 3, seed=4)
    small, big = make_policy(6, norm, knn=knn), make_policy(11, norm, knn=knn)
    big.load_state_dict(small.state_dict())
    for training in (True, False):
        small.set_training_mode(training)
        big.set_training_mode(training)
        with th.no_grad():
            o6, o11 = obs_of(missions, 6), obs_of(missions, 11)
            d6, d11 = small.get_distribution(o6), big.get_distribution(o11)
            assert th.allclose(d6.encoding.nodes, d11.encoding.nodes[:, :6], atol=1e-5)
            assert float(d11.encoding.nodes[:, 6:].abs().max()) == 0.0
            p6, p11 = d6.head_log_probs(0, ()).exp(), d11.head_log_probs(0, ()).exp()
            assert th.allclose(p6, p11[:, :6], atol=1e-6) and float(p11[:, 6:].sum()) == 0.0
            a = d6.sample()
            assert th.allclose(d6.log_prob(a), d11.log_prob(a), atol=1e-5)
            assert th.allclose(d6.entropy(), d11.entropy(), atol=1e-5)
            assert th.allclose(small.predict_values(o6), big.predict_values(o11), atol=1e-5)


def test_padding_content_is_ignored() -> None:
    """Garbage in padded slots (not zeros) changes nothing for the real areas."""
    missions = make_missions("paper", 5, 2, seed=5)
    policy = make_policy(8, "batch")
    policy.set_training_mode(True)
    obs = obs_of(missions, 8)
    noisy = dict(obs)
    noisy["corners"] = obs["corners"].clone()
    noisy["corners"][:, 5:] = th.rand_like(noisy["corners"][:, 5:])
    noisy["centers"] = noisy["corners"].mean(-2) * (obs["area_mask"][..., None] == 0) + obs["centers"]
    with th.no_grad():
        assert th.allclose(policy.encode(obs).nodes, policy.encode(noisy).nodes, atol=1e-6)


def test_batch_dependence() -> None:
    """What holds for batch 1: layer/none/eval-mode ``batch`` give the same output alone or in a batch;
    ``batch_stats`` (batch statistics in eval too) does not."""
    missions = make_missions("paper", 7, 6, seed=6)
    obs = obs_of(missions, 7)
    one = {k: v[:1] for k, v in obs.items()}
    for norm, same in (("layer", True), ("none", True), ("batch", True), ("batch_stats", False)):
        policy = make_policy(7, norm)
        with th.no_grad():  # give the running statistics of "batch" something non-trivial
            policy.set_training_mode(True)
            for _ in range(3):
                policy.encode(obs)
            policy.set_training_mode(False)
            h_all, h_one = policy.encode(obs).nodes[:1], policy.encode(one).nodes
        assert th.allclose(h_all, h_one, atol=1e-5) == same, norm


def test_knn_covering_every_area_equals_dense() -> None:
    missions = make_missions("paper", 6, 3, seed=7)
    obs = obs_of(missions, 9)
    dense, knn = make_policy(9, "layer"), make_policy(9, "layer", knn=8)
    knn.load_state_dict(dense.state_dict())
    dense.set_training_mode(False)
    knn.set_training_mode(False)
    with th.no_grad():
        assert th.allclose(dense.encode(obs).nodes, knn.encode(obs).nodes, atol=1e-5)
        sparse = make_policy(9, "layer", knn=2)
        sparse.load_state_dict(dense.state_dict())
        assert not th.allclose(dense.encode(obs).nodes, sparse.encode(obs).nodes, atol=1e-3)


@pytest.mark.parametrize("aggregation", ["mean", "max", "sum"])
def test_aggregations_run_and_differ(aggregation: str) -> None:
    missions = make_missions("paper", 6, 2, seed=8)
    obs = obs_of(missions, 8)
    th.manual_seed(0)
    enc = GatedGCNEncoder(4, embed_dim=16, n_layers=2, aggregation=aggregation)
    ref = GatedGCNEncoder(4, embed_dim=16, n_layers=2, aggregation="mean")
    ref.load_state_dict(enc.state_dict())
    mask = obs["area_mask"] > 0.5
    with th.no_grad():
        h = enc(obs["corners"], obs["centers"], mask)
        assert th.isfinite(h).all() and h.shape == (2, 8, 16)
        assert float(h[:, 6:].abs().max()) == 0.0
        h_ref = ref(obs["corners"], obs["centers"], mask)
    assert th.allclose(h, h_ref) == (aggregation == "mean")


def test_chunked_inference_equals_one_pass() -> None:
    missions = make_missions("paper", 6, 9, seed=9)
    obs = obs_of(missions, 6)
    th.manual_seed(0)
    enc = GatedGCNEncoder(4, embed_dim=16, n_layers=3, chunk_elems=6 * 6 * 16 * 2).eval()
    mask = obs["area_mask"] > 0.5
    with th.no_grad():
        chunked = enc(obs["corners"], obs["centers"], mask)
    with th.enable_grad():
        whole = enc(obs["corners"], obs["centers"], mask).detach()
    assert th.allclose(chunked, whole, atol=1e-6)


def test_bad_options_raise() -> None:
    with pytest.raises(ValueError, match="unknown norm"):
        GatedGCNEncoder(4, norm="group")
    with pytest.raises(ValueError, match="unknown aggregation"):
        GatedGCNEncoder(4, aggregation="median")
    with pytest.raises(ValueError, match="knn"):
        GatedGCNEncoder(4, knn=0)
    with pytest.raises(ValueError, match="divisible by n_attention_heads"):
        make_policy(6, "layer", embed_dim=30, n_attention_heads=4)


@pytest.mark.parametrize("chunk", [1, 2, 5])
def test_gated_sum_equals_autograd_values_and_gradients(chunk: int) -> None:
    """The hand-written backward of the gated message sum against autograd's, chunk sizes that do
    and do not divide the batch; inputs that do not need a gradient get none."""
    from rf_sb3.policy.gated_sum import GatedSum

    th.manual_seed(0)
    e = th.randn(5, 4, 4, 8, dtype=th.float64, requires_grad=True)
    v = th.randn(5, 1, 4, 8, dtype=th.float64, requires_grad=True)
    w = th.randn(5, 4, 8, dtype=th.float64)
    out = GatedSum.apply(e, v, chunk)
    ref = (th.sigmoid(e) * v).sum(dim=2)
    assert th.allclose(out, ref, rtol=1e-12, atol=1e-12)
    got = th.autograd.grad((out * w).sum(), (e, v))
    want = th.autograd.grad((ref * w).sum(), (e, v))
    for g, r in zip(got, want):
        assert th.allclose(g, r, rtol=1e-10, atol=1e-12)
    assert th.autograd.gradcheck(lambda a, b: GatedSum.apply(a, b, chunk), (e, v))
    (g_e,) = th.autograd.grad(GatedSum.apply(e, v.detach(), chunk).sum(), (e,))
    assert th.allclose(g_e, th.autograd.grad((th.sigmoid(e) * v.detach()).sum(), (e,))[0])


def test_encoder_gradients_with_the_gated_sum_equal_plain_autograd(monkeypatch: pytest.MonkeyPatch) -> None:
    """The whole encoder, padded batch, training mode: forward identical, gradients to rounding
    (LayerNorm: with BatchNorm the biases before it have a true gradient of 0, rounding noise)."""
    import rf_sb3.policy.encoder as encoder_module

    def plain(e: th.Tensor, v: th.Tensor) -> th.Tensor:
        return (th.sigmoid(e) * v).sum(dim=2)

    policy = make_policy(6, "layer")
    policy.set_training_mode(True)
    ms = make_missions("paper", 4, 2, seed=1) + make_missions("paper", 6, 2, seed=1)
    obs = to_tensors(reset_observation(ms, 6))
    m = MissionTensors.from_obs(obs)
    results = []
    for fn in (None, plain):
        if fn is not None:
            monkeypatch.setattr(encoder_module, "gated_sum", fn)
        policy.zero_grad()
        out = policy.encoder(m.corners, m.centers, m.area_mask)
        (out * th.linspace(-1, 1, out.numel()).view(out.shape)).sum().backward()
        results.append((out.detach(), {n: p.grad.clone() for n, p in policy.encoder.named_parameters()}))
    (out, g), (ref, g_ref) = results
    assert th.equal(out, ref)
    for name, grad in g_ref.items():
        assert float((g[name] - grad).norm()) <= 1e-4 * float(grad.norm()) + 1e-7, name


@pytest.mark.skipif(
    not any(shutil.which(cc) for cc in ("g++", "c++", "clang++")), reason="torch.compile needs a C++ compiler"
)
def test_compiled_layers_equal_eager_to_rounding_and_copies_drop_the_compiled_function() -> None:
    """``compile_layers=True`` (tiny: 2 layers, d = 8, 4 areas, one no-grad call): the encoding of
    eager mode to 1e-5; a deep copy (as the rollout baseline's frozen policy) compiles its own."""
    import copy

    th.manual_seed(0)
    eager = GatedGCNEncoder(4, embed_dim=8, n_layers=2).eval()
    compiled = copy.deepcopy(eager)
    compiled.compile_layers = True
    m = MissionTensors.from_obs(obs_of(make_missions("paper", 4, 2, seed=3), 4))
    with th.no_grad():
        want = eager(m.corners, m.centers, m.area_mask)
        got = compiled(m.corners, m.centers, m.area_mask)
    assert compiled.compile_layers and compiled._compiled_run is not None  # compiled, no fallback
    assert th.allclose(got, want, atol=1e-5)
    copied = copy.deepcopy(compiled)
    assert copied.compile_layers and copied._compiled_run is None


def test_compile_failure_warns_once_and_runs_eagerly(monkeypatch: pytest.MonkeyPatch) -> None:
    """Where ``torch.compile`` cannot compile (no C++ compiler, ...), ``compile_encoder=True``
    warns, switches the encoder to eager mode and gives the eager results."""

    def failing(fn):
        def run(*args, **kwargs):
            raise RuntimeError("no C++ compiler")

        return run

    policy = make_policy(4, "batch", compile_encoder=True)
    assert policy.encoder.compile_layers
    assert policy._get_constructor_parameters()["compile_encoder"] is True  # saved with the model
    reference = make_policy(4, "batch")
    obs = obs_of(make_missions("paper", 4, 2, seed=3), 4)
    monkeypatch.setattr(th, "compile", failing)
    with th.no_grad():
        with pytest.warns(UserWarning, match="torch.compile of the layers failed.*no C\\+\\+ compiler"):
            got = policy.encode(obs).nodes
        want = reference.encode(obs).nodes
    assert not policy.encoder.compile_layers
    assert th.equal(got, want)


@pytest.mark.parametrize("aggregation", ["mean", "sum"])
def test_inference_kernel_equals_the_eager_layers_bit_for_bit(
    monkeypatch: pytest.MonkeyPatch, aggregation: str
) -> None:
    """Without gradients, running-statistics BatchNorm in eval mode (the default) and a dense graph,
    the layers run as one TorchScript kernel (``dense_inference_layers``); its encoding equals the
    eager layers' exactly, alone and in a padded batch; other norms and training mode keep the
    eager layers."""
    import rf_sb3.policy.encoder as encoder_module
    from rf_sb3.policy.scripting import scripted

    policy = make_policy(6, "batch", aggregation=aggregation)
    policy.set_training_mode(True)  # running statistics away from their initial values
    with th.no_grad():
        for seed in range(3):
            policy.encode(obs_of(make_missions("paper", 6, 4, seed=seed), 6))
    policy.set_training_mode(False)
    assert all(layer.inference_params() is not None for layer in policy.encoder.layers)
    assert isinstance(scripted(encoder_module.dense_inference_layers), th.jit.ScriptFunction)
    batches = [
        make_missions("paper", 6, 1, seed=7),
        make_missions("paper", 4, 2, seed=8) + make_missions("paper", 6, 1, seed=9),
    ]
    with th.inference_mode():
        kernel = [policy.encode(obs_of(ms, 6)).nodes for ms in batches]
        monkeypatch.setattr(encoder_module.GatedGCNLayer, "inference_params", lambda self: None)
        eager = [policy.encode(obs_of(ms, 6)).nodes for ms in batches]
    for a, b in zip(kernel, eager):
        assert th.equal(a, b)
    assert make_policy(6, "layer").encoder.layers[0].inference_params() is None
    policy.set_training_mode(True)
    assert policy.encoder.layers[0].inference_params() is None
