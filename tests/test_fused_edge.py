"""The fused training edge update (``rf_sb3/policy/fused_edge.py``) against autograd and the eager layer."""

from __future__ import annotations

import copy

import pytest
import torch as th

from rf_sb3.policy import fused_edge
from rf_sb3.policy.encoder import GatedGCNEncoder, GatedGCNLayer
from rf_sb3.policy.fused_edge import (
    FusedEdgeUpdate,
    FusedRank1EdgeUpdate,
    fused_edge_applies,
    fused_edge_update,
)
from rf_sb3.policy.norm import MaskedNorm

B, N, D = 2, 4, 3


def _edge_mask(padded: bool) -> th.Tensor | None:
    if not padded:
        return None
    area = th.ones(B, N, dtype=th.bool)
    area[1, 2:] = False
    return area[:, :, None] & area[:, None, :]


def _inputs(seed: int) -> tuple[th.Tensor, ...]:
    g = th.Generator().manual_seed(seed)

    def r(*shape: int) -> th.Tensor:
        return th.randn(*shape, generator=g, dtype=th.float64).requires_grad_()

    gamma = (th.rand(D, generator=g, dtype=th.float64) + 0.5).requires_grad_()
    return r(B, N, N, D), r(B, N, D), r(B, N, D), gamma, r(D)


def _values(seed: int) -> th.Tensor:
    """``v`` ``(B, 1, N, d)`` of the gated sum, zero for the padded areas of :func:`_edge_mask`."""
    v = th.randn(B, 1, N, D, generator=th.Generator().manual_seed(seed), dtype=th.float64)
    v[1, :, 2:] = 0.0
    return v.requires_grad_()


@pytest.mark.parametrize("padded", [False, True])
@pytest.mark.parametrize("with_sum", [False, True])
@pytest.mark.parametrize("chunk", [1, 2])
def test_dense_fused_edge_update_passes_gradcheck(padded: bool, with_sum: bool, chunk: int) -> None:
    e, bh, ch, gamma, beta = _inputs(0)
    g = th.Generator().manual_seed(1)
    weight = th.randn(D, D, generator=g, dtype=th.float64).requires_grad_()
    bias = th.randn(D, generator=g, dtype=th.float64).requires_grad_()
    mask = _edge_mask(padded)
    inputs = (e, weight, bias, bh, ch, gamma, beta) + ((_values(4),) if with_sum else ())

    def fn(*args: th.Tensor) -> tuple[th.Tensor, ...]:
        v = args[7] if with_sum else None
        out = FusedEdgeUpdate.apply(*args[:7], mask, 1e-5, v, chunk)
        return out[:2] if with_sum else out[:1]

    assert th.autograd.gradcheck(fn, inputs)


@pytest.mark.parametrize("padded", [False, True])
@pytest.mark.parametrize("with_sum", [False, True])
def test_rank1_fused_edge_update_passes_gradcheck(padded: bool, with_sum: bool) -> None:
    e, bh, ch, gamma, beta = _inputs(2)
    g = th.Generator().manual_seed(3)
    dist = th.rand(B, N, N, generator=g, dtype=th.float64).requires_grad_()
    a = th.randn(D, generator=g, dtype=th.float64).requires_grad_()
    mask = _edge_mask(padded)
    inputs = (e, dist, a, bh, ch, gamma, beta) + ((_values(5),) if with_sum else ())

    def fn(*args: th.Tensor) -> tuple[th.Tensor, ...]:
        v = args[7] if with_sum else None
        out = FusedRank1EdgeUpdate.apply(*args[:7], mask, 1e-5, v, 1)
        return out[:2] if with_sum else out[:1]

    assert th.autograd.gradcheck(fn, inputs)


def _layer_case(
    layer: GatedGCNLayer, fused: bool, dtype: th.dtype, padded: bool, rank1: bool, seed: int = 0
) -> tuple[list[th.Tensor], list[th.Tensor]]:
    """Outputs, then gradients of ``(h, e, dist, every parameter)``, of one layer call."""
    fused_edge.ENABLED = fused
    g = th.Generator().manual_seed(seed)
    n, d = 5, layer.U.in_features
    h = th.randn(3, n, d, generator=g, dtype=dtype).requires_grad_()
    dist = th.rand(3, n, n, generator=g, dtype=dtype).requires_grad_()
    w, b = th.randn(d, generator=g, dtype=dtype), th.randn(d, generator=g, dtype=dtype)
    area = th.ones(3, n, dtype=th.bool)
    if padded:
        area[0, 3:] = False
        area[2, 4] = False
    pair = area[:, :, None] & area[:, None, :]
    graph = {
        "nbr": None,
        "node_mask": area if padded else None,
        "edge_mask": pair if padded else None,
        "count": pair.sum(-1, keepdim=True).to(dtype),
    }
    e = (
        (dist[..., None] * w + b)
        if rank1
        else th.randn(3, n, n, d, generator=g, dtype=dtype).requires_grad_()
    )
    h_new, e_new = layer(h, e, graph, (dist, w, b) if rank1 else None)
    wh = th.randn(h_new.shape, generator=g, dtype=dtype)
    we = th.randn(e_new.shape, generator=g, dtype=dtype)
    loss = (h_new * wh).sum() + (e_new * we).sum()  # padded edges too: the eager layer gives them gradients
    inputs = [h, dist] if rank1 else [h, e]
    grads = th.autograd.grad(loss, inputs + list(layer.parameters()), allow_unused=True)
    outs = [h_new.detach(), e_new.detach()] + [buf.clone() for buf in layer.buffers()]
    return outs, [th.zeros(()) if x is None else x for x in grads]


@pytest.fixture(autouse=True)
def _restore_switch():
    yield
    fused_edge.ENABLED = True


@pytest.mark.parametrize("norm", ["batch", "batch_stats"])
@pytest.mark.parametrize("aggregation", ["mean", "sum", "max"])
@pytest.mark.parametrize("padded", [False, True])
@pytest.mark.parametrize("rank1", [False, True])
def test_fused_layer_equals_the_eager_layer(norm: str, aggregation: str, padded: bool, rank1: bool) -> None:
    """Values, gradients (inputs and parameters) and running statistics, float64 and float32."""
    th.manual_seed(0)
    layer = GatedGCNLayer(4, norm, aggregation).double()
    layer.train()
    assert fused_edge_applies(layer.norm_e, th.zeros(1, 1, 1, 4, dtype=th.float64))
    for dtype, tol in ((th.float64, 1e-10), (th.float32, 1e-4)):
        base = layer.to(dtype)
        eager = _layer_case(copy.deepcopy(base), False, dtype, padded, rank1)
        fused = _layer_case(copy.deepcopy(base), True, dtype, padded, rank1)
        for ref, got in zip(eager[0] + eager[1], fused[0] + fused[1]):
            scale = ref.abs().max().item() + 1.0
            assert (ref - got).abs().max().item() <= tol * scale


def test_batch_stats_norm_in_eval_mode_is_fused_and_equal() -> None:
    th.manual_seed(1)
    layer = GatedGCNLayer(4, "batch_stats", "mean").double().eval()
    assert fused_edge_applies(layer.norm_e, th.zeros(1, 1, 1, 4, dtype=th.float64))
    eager = _layer_case(copy.deepcopy(layer), False, th.float64, True, False)
    fused = _layer_case(copy.deepcopy(layer), True, th.float64, True, False)
    for ref, got in zip(eager[0] + eager[1], fused[0] + fused[1]):
        assert th.allclose(ref, got, rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("norm", ["layer", "none"])
def test_other_norms_and_modes_run_the_eager_code(norm: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """LayerNorm, no norm, running-statistics BatchNorm in eval mode, no gradients, CUDA-less switch
    off: the fused kernel is never called."""
    import rf_sb3.policy.encoder as encoder_module

    def boom(*args: object, **kwargs: object) -> th.Tensor:
        raise AssertionError("the fused kernel ran")

    monkeypatch.setattr(encoder_module, "fused_edge_update", boom)
    for layer in (GatedGCNLayer(4, norm, "mean").train(), GatedGCNLayer(4, "batch", "mean").eval()):
        _layer_case(layer, True, th.float32, True, False)
    trained = GatedGCNLayer(4, "batch", "mean").train()
    with pytest.raises(AssertionError, match="fused kernel ran"):
        _layer_case(trained, True, th.float32, False, False)
    _layer_case(trained, False, th.float32, False, False)  # switched off
    with th.no_grad():
        h, e = th.randn(1, 3, 4), th.randn(1, 3, 3, 4)
        graph = {"nbr": None, "node_mask": None, "edge_mask": None, "count": th.full((1, 3, 1), 3.0)}
        trained(h, e, graph)
    assert not fused_edge_applies(MaskedNorm("layer", 4), e)


def test_knn_encoder_runs_the_eager_code(monkeypatch: pytest.MonkeyPatch) -> None:
    import rf_sb3.policy.encoder as encoder_module

    def boom(*args: object, **kwargs: object) -> th.Tensor:
        raise AssertionError("the fused kernel ran")

    monkeypatch.setattr(encoder_module, "fused_edge_update", boom)
    enc = GatedGCNEncoder(4, embed_dim=8, n_layers=2, knn=2).train()
    corners = th.rand(2, 5, 4, 2)
    enc(corners, corners.mean(2), th.ones(2, 5, dtype=th.bool)).sum().backward()


@pytest.mark.parametrize("edge_features", ["center", "corners"])
def test_fused_encoder_equals_eager_on_a_padded_batch(edge_features: str) -> None:
    """The whole encoder (3 layers; layer 0 rank-1 with the center distance, rank-17 with corner
    distances, which the fused kernels take in the dense form) in training mode, float64, missions
    of 6 and 4 areas."""
    th.manual_seed(3)
    enc = GatedGCNEncoder(4, embed_dim=8, n_layers=3, edge_features=edge_features).double().train()
    corners = th.rand(2, 6, 4, 2, dtype=th.float64)
    area = th.ones(2, 6, dtype=th.bool)
    area[1, 4:] = False
    results = []
    for fused in (False, True):
        fused_edge.ENABLED = fused
        model = copy.deepcopy(enc)
        out = model(corners, corners.mean(2), area)
        out.pow(2).sum().backward()
        results.append([out.detach()] + [p.grad for p in model.parameters()] + list(model.buffers()))
    for ref, got in zip(*results):
        assert th.allclose(ref, got, rtol=1e-9, atol=1e-9)


def test_fused_edge_update_rejects_what_it_does_not_handle() -> None:
    e = th.randn(1, 3, 3, 4)
    h = th.randn(1, 3, 4)
    with pytest.raises(TypeError, match="MaskedBatchNorm as norm_e, got LayerNorm"):
        fused_edge_update(GatedGCNLayer(4, "layer", "mean"), h, e, None)
    with pytest.raises(ValueError, match=r"dense edges .* got edges \(1, 3, 2, 4\) and nodes \(1, 3, 4\)"):
        fused_edge_update(GatedGCNLayer(4, "batch", "mean"), h, e[:, :, :2], None)


def test_changing_a_saved_input_in_place_before_the_backward_raises() -> None:
    """Autograd's version check covers every tensor the backward reads (they are saved, not kept
    as attributes)."""
    e, bh, ch, gamma, beta = _inputs(6)
    weight = th.randn(D, D, dtype=th.float64, requires_grad=True)
    bias = th.randn(D, dtype=th.float64, requires_grad=True)
    for target in ("e", "weight"):
        x, w = e.detach().clone().requires_grad_(), weight.detach().clone().requires_grad_()
        inputs = {"e": x * 1.0, "weight": w * 1.0}
        out = FusedEdgeUpdate.apply(
            inputs["e"], inputs["weight"], bias, bh, ch, gamma, beta, None, 1e-5, None, 1
        )[0]
        with th.no_grad():
            inputs[target].add_(1.0)
        with pytest.raises(RuntimeError, match="modified by an inplace operation"):
            out.sum().backward()


def test_a_second_order_gradient_raises() -> None:
    e, bh, ch, gamma, beta = _inputs(7)
    dist = th.rand(B, N, N, dtype=th.float64)
    a = th.randn(D, dtype=th.float64, requires_grad=True)
    out = FusedRank1EdgeUpdate.apply(e, dist, a, bh, ch, gamma, beta, None, 1e-5, None, 1)[0]
    (grad_a,) = th.autograd.grad(out.pow(2).sum(), (a,), create_graph=True)
    with pytest.raises(RuntimeError, match="once_differentiable"):
        grad_a.sum().backward()
