"""The encoder's training edge update ``e' = e + ReLU(BN(A e + B h_i + C h_j))`` as fused CPU kernels.

With autograd's own graph this update costs about forty passes over memory of the dense edge
tensor's size ``(B, N, N, d)`` per layer (the matrix product's output, the broadcast node parts, the
masked BatchNorm's centring, squaring, scaling and shifting, the ReLU, the residual; backward the
same again, and the gradients of ``e`` from its three uses summed); at the paper's sizes (128
missions of 20 areas, ``d = 128``) one such tensor is 26 MB, beyond the core's caches.
:class:`FusedEdgeUpdate` does, per layer, together with the layer's gated sum ``Σ_j σ(e_ij) ⊙ v_j``
when ``v`` is given (:func:`rf_sb3.policy.gated_sum.gated_sum_forward`, its gates kept):

* forward: the matrix product ``A e`` (torch, one read of ``e``, one write of ``pre``); one numba
  pass reading ``pre`` for the BatchNorm statistics (the node parts ``B h_i + C h_j`` are added on
  the fly; per-row partial sums added into float64 totals, shifted by a real edge's value); one pass
  reading ``pre`` and ``e`` and writing ``e'``. Of the edge-sized tensors only ``pre`` (and the
  gates) are kept for the backward: the normalized value and the ReLU's mask are recomputed;
* backward: one pass reading the gradient and ``pre`` for the BatchNorm's two gradient sums, one
  writing the gradient of ``pre`` (summing the node parts' gradients on the way); ``e``'s three
  gradients go into one buffer: the gated sum's backward writes it, the residual's gradient is
  added and ``A``'s backward adds into it in place (``addmm_``).

Layer 0's ``A e^0`` has the rank-1 form ``dist · a + c`` (``e^0 = dist · w + b``, ``a = A w``,
``c = A b``): :class:`FusedRank1EdgeUpdate` never forms ``pre`` (forward reads ``e^0`` and writes
``e^1``; backward reads the gradient twice).

Statistics over the real edges only (``edge_mask``), the normalization applied to every edge (padded
ones too), as :class:`rf_sb3.policy.norm.MaskedBatchNorm` with batch statistics; running statistics
are updated the same way. The results equal the eager layer's to float rounding (tested, with
``torch.autograd.gradcheck`` in float64, in ``tests/test_fused_edge.py``). The backward is
once-differentiable (a second-order gradient raises).

Used by :meth:`rf_sb3.policy.encoder.GatedGCNLayer.forward` when :func:`fused_edge_applies`
(CPU tensors, gradients recorded, BatchNorm with batch statistics, numba importable, dense graph);
otherwise, on CUDA and under ``compile_encoder`` the eager code runs. :data:`ENABLED` switches it off.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from torch.autograd.function import once_differentiable

from rf_sb3.policy import fused_edge_kernels as kernels
from rf_sb3.policy.gated_sum import chunk_rows, gated_sum_backward, gated_sum_forward
from rf_sb3.policy.norm import MaskedBatchNorm, MaskedNorm

#: use the fused kernels where they apply (tests and benchmarks switch it off for the eager reference)
ENABLED = True

#: passes over edge-sized memory the numba kernels make per call, forward + backward (dense: statistics
#: 1, apply 3, gradient sums 2, gradient 3; rank-1: apply 2, gradient sums 1, gradient 1); the matrix
#: products and allocations around them are torch operations
KERNEL_PASSES = {"dense": 9, "rank1": 4}


def fused_edge_applies(norm: MaskedNorm, e: th.Tensor) -> bool:
    """Whether the fused training edge update handles this layer's call.

    :param norm: the layer's edge norm
    :param e: ``(B, N, N, d)`` edge embeddings (dense graph)
    :return: true for CPU float32/float64 tensors with gradients recorded and a BatchNorm that
        normalizes with batch statistics in the current mode, numba importable and :data:`ENABLED`
    """
    layer = norm.layer
    return (
        ENABLED
        and kernels.AVAILABLE
        and th.is_grad_enabled()
        and e.device.type == "cpu"
        and e.dtype in (th.float32, th.float64)
        and isinstance(layer, MaskedBatchNorm)
        and (layer.training or not layer.track_running_stats)
    )


def _np(t: th.Tensor | None, like: th.Tensor, ndim: int) -> np.ndarray:
    """``t`` as a contiguous numpy array, or an empty one of ``like``'s dtype with ``ndim`` dims."""
    if t is None:
        return np.zeros((0,) * ndim, dtype=like.detach().numpy().dtype)
    return t.detach().contiguous().numpy()


def _mask_np(mask: th.Tensor | None) -> np.ndarray:
    """``mask`` ``(B, N, N)`` bool as uint8, or an empty array (all real)."""
    if mask is None:
        return np.zeros((0, 0, 0), dtype=np.uint8)
    return mask.contiguous().numpy().view(np.uint8)


class _EdgeNormBase(th.autograd.Function):
    """Shared forward/backward of the two fused edge updates (``pre`` given, or its rank-1 form),
    with the layer's gated sum ``Σ_j σ(e_ij) ⊙ v_j`` when ``v`` is given (so that ``e``'s three
    gradients, from the sum, the residual and ``A e``, are summed into one buffer)."""

    @staticmethod
    def _forward(
        ctx: Any,
        pre: th.Tensor | None,
        dist: th.Tensor | None,
        a: th.Tensor | None,
        e: th.Tensor,
        bh: th.Tensor,
        ch: th.Tensor,
        gamma: th.Tensor,
        beta: th.Tensor,
        mask: th.Tensor | None,
        eps: float,
        v: th.Tensor | None,
        chunk: int,
        extra: tuple[th.Tensor, ...] = (),
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor]:
        """Gated sum (with ``v``), statistics, normalized output; saves what :meth:`_backward` reads and
        ``extra``, more tensors a subclass's backward reads (after the shared ones, for in-place checks).

        :return: ``e'``, the gated sum (empty without ``v``), the batch mean and biased variance
        """
        dtype = e.dtype
        ref = e.detach()
        if v is not None:
            agg, gates = gated_sum_forward(ref, v.detach(), chunk)
        else:
            agg, gates = ref.new_zeros(0), None
        arrays = (_np(pre, ref, 4), _np(dist, ref, 3), _np(a, ref, 1), _np(bh, ref, 3), _np(ch, ref, 3))
        mask_np = _mask_np(mask)
        d = e.shape[-1]
        shift = np.empty(d, dtype=arrays[3].dtype)
        kernels.first_real(*arrays, mask_np, shift)
        s1, s2 = np.zeros(d), np.zeros(d)
        count = kernels.stats(*arrays, mask_np, shift, s1, s2)
        n = max(count, 1)
        centred = s1 / n  # mean of x - shift
        mean = th.from_numpy(centred + shift).to(dtype)
        var = th.from_numpy(np.maximum(s2 / n - centred * centred, 0.0)).to(dtype)
        rstd = th.rsqrt(var + eps)
        scale = gamma.detach() * rstd
        out = th.empty_like(ref)
        zero = np.zeros(1, dtype=arrays[3].dtype)
        kernels.apply(
            *arrays, _np(e, ref, 4), mean.numpy(), scale.numpy(), beta.detach().numpy(), zero, out.numpy()
        )
        # saved, not kept as attributes: autograd then raises if one is changed in place before the backward
        ctx.save_for_backward(pre, dist, a, bh, ch, gamma, beta, mask, mean, rstd, scale, gates, v, *extra)
        ctx.count, ctx.chunk = n, chunk
        ctx.mark_non_differentiable(mean, var)
        if v is None:
            ctx.mark_non_differentiable(agg)
        return out, agg, mean, var

    @staticmethod
    def _backward(
        ctx: Any, grad: th.Tensor, grad_agg: th.Tensor | None, need_e: bool, need_v: bool, need_dist: bool
    ) -> dict[str, th.Tensor | None]:
        """Every gradient; ``"e"`` = the residual's plus the gated sum's (not yet ``A e``'s)."""
        pre, dist, a, bh, ch, gamma, beta, mask, mean, rstd, scale, gates, v = ctx.saved_tensors[:13]
        g = grad.detach().contiguous()
        arrays = (_np(pre, g, 4), _np(dist, g, 3), _np(a, g, 1), _np(bh, g, 3), _np(ch, g, 3))
        d = g.shape[-1]
        zero = np.zeros(1, dtype=arrays[3].dtype)
        g_np = g.numpy()
        stats = (mean.numpy(), rstd.numpy(), scale.numpy(), beta.detach().numpy())
        sg, sgx = np.zeros(d), np.zeros(d)
        kernels.grad_stats(*arrays, g_np, *stats, zero, sg, sgx)
        k = rstd.double().numpy() * gamma.detach().double().numpy() / ctx.count
        m1 = th.from_numpy(k * sg).to(g.dtype)
        m2 = th.from_numpy(k * sgx).to(g.dtype)
        nb, n = bh.shape[:2]
        dpre = th.empty_like(g) if pre is not None else None
        ga = np.zeros(d)
        gdist = th.empty(dist.shape, dtype=g.dtype) if (dist is not None and need_dist) else None
        gbh, gch = np.zeros((nb, n, d), dtype=g_np.dtype), np.zeros((nb, n, d), dtype=g_np.dtype)
        kernels.grad_apply(
            *arrays,
            g_np,
            _mask_np(mask),
            *stats,
            m1.numpy(),
            m2.numpy(),
            zero,
            _np(dpre, g, 4),
            ga,
            _np(gdist, g, 3),
            gbh,
            gch,
        )
        grad_e: th.Tensor | None = g if need_e else None
        grad_v = None
        if v is not None and grad_agg is not None and (need_e or need_v):
            grad_e, grad_v = gated_sum_backward(
                gates, v, grad_agg.detach(), ctx.chunk, need_e, need_v, residual=g if need_e else None
            )
        return {
            "e": grad_e,
            "v": grad_v,
            "gamma": th.from_numpy(sgx).to(g.dtype),
            "beta": th.from_numpy(sg).to(g.dtype),
            "bh": th.from_numpy(gbh),
            "ch": th.from_numpy(gch),
            "a": th.from_numpy(ga).to(g.dtype),
            "dist": gdist,
            "dpre": dpre,
        }


class FusedEdgeUpdate(_EdgeNormBase):
    """``e' = e + ReLU(BN(e Wᵀ + bias + bh_i + ch_j))`` with batch statistics over the real edges,
    and optionally the gated sum ``Σ_j σ(e_ij) ⊙ v_j``.

    Inputs ``e`` ``(B, N, N, d)``, ``weight`` ``(d, d)``, ``bias`` ``(d,)`` (the layer's ``A``),
    ``bh``, ``ch`` ``(B, N, d)`` (``B h``, ``C h`` with their biases), ``gamma``, ``beta`` ``(d,)``
    (the norm's affine parameters), ``mask`` ``(B, N, N)`` bool real edges or ``None``, ``eps``,
    ``v`` ``(B, 1, N, d)`` or ``None`` and the gated sum's chunk in batch rows; outputs ``e'``
    ``(B, N, N, d)``, the gated sum ``(B, N, d)`` (empty without ``v``) and the batch ``mean``,
    biased ``var`` ``(d,)`` (not differentiable; for the running statistics).
    """

    @staticmethod
    def forward(
        ctx: Any,
        e: th.Tensor,
        weight: th.Tensor,
        bias: th.Tensor,
        bh: th.Tensor,
        ch: th.Tensor,
        gamma: th.Tensor,
        beta: th.Tensor,
        mask: th.Tensor | None,
        eps: float,
        v: th.Tensor | None,
        chunk: int,
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor]:
        d = e.shape[-1]
        ed = e.detach().contiguous()
        pre = th.addmm(bias.detach(), ed.view(-1, d), weight.detach().t()).view(ed.shape)
        return _EdgeNormBase._forward(
            ctx, pre, None, None, ed, bh, ch, gamma, beta, mask, eps, v, chunk, extra=(e, weight)
        )

    @staticmethod
    @once_differentiable  # numba kernels: a second-order gradient through them raises instead of being wrong
    def backward(ctx: Any, grad: th.Tensor, grad_agg: th.Tensor, _gm: Any, _gv: Any) -> tuple:
        need = ctx.needs_input_grad
        gr = _EdgeNormBase._backward(ctx, grad, grad_agg, need[0], need[9], False)
        e, weight = (t.detach() for t in ctx.saved_tensors[13:])
        d = grad.shape[-1]
        dpre = gr["dpre"].view(-1, d)
        grad_e = gr["e"]
        if grad_e is not None:
            if grad_e is grad or grad_e.data_ptr() == grad.data_ptr():  # not ours to write into
                grad_e = th.addmm(grad_e.reshape(-1, d), dpre, weight).view(grad.shape)
            else:  # the gated sum's fresh buffer: A's backward adds into it
                grad_e.view(-1, d).addmm_(dpre, weight)
        grad_w = dpre.t() @ e.reshape(-1, d) if need[1] else None
        grad_b = gr["bh"].sum((0, 1)) if need[2] else None
        return (
            grad_e,
            grad_w,
            grad_b,
            gr["bh"],
            gr["ch"],
            gr["gamma"],
            gr["beta"],
            None,
            None,
            gr["v"],
            None,
        )


class FusedRank1EdgeUpdate(_EdgeNormBase):
    """:class:`FusedEdgeUpdate` with ``e Wᵀ + bias`` in the rank-1 form ``dist · a`` (the constant
    part folded into ``bh``): inputs ``e`` ``(B, N, N, d)`` (the residual), ``dist`` ``(B, N, N)``,
    ``a`` ``(d,)``, then ``bh``, ``ch``, ``gamma``, ``beta``, ``mask``, ``eps``, ``v``, ``chunk``
    and the outputs as there."""

    @staticmethod
    def forward(
        ctx: Any,
        e: th.Tensor,
        dist: th.Tensor,
        a: th.Tensor,
        bh: th.Tensor,
        ch: th.Tensor,
        gamma: th.Tensor,
        beta: th.Tensor,
        mask: th.Tensor | None,
        eps: float,
        v: th.Tensor | None,
        chunk: int,
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor]:
        return _EdgeNormBase._forward(
            ctx, None, dist.detach().contiguous(), a.detach(), e.detach().contiguous(), bh, ch, gamma, beta,
            mask, eps, v, chunk,
        )  # fmt: skip

    @staticmethod
    @once_differentiable  # numba kernels: a second-order gradient through them raises instead of being wrong
    def backward(ctx: Any, grad: th.Tensor, grad_agg: th.Tensor, _gm: Any, _gv: Any) -> tuple:
        need = ctx.needs_input_grad
        gr = _EdgeNormBase._backward(ctx, grad, grad_agg, need[0], need[9], need[1])
        return (
            gr["e"],
            gr["dist"],
            gr["a"],
            gr["bh"],
            gr["ch"],
            gr["gamma"],
            gr["beta"],
            None,
            None,
            gr["v"],
            None,
        )


def fused_edge_update(
    layer: th.nn.Module,
    h: th.Tensor,
    e: th.Tensor,
    edge_mask: th.Tensor | None,
    rank1: tuple[th.Tensor, th.Tensor, th.Tensor] | None = None,
    v: th.Tensor | None = None,
) -> tuple[th.Tensor, th.Tensor | None]:
    """A :class:`~rf_sb3.policy.encoder.GatedGCNLayer`'s edge update ``e + ReLU(norm_e(A e + B h_i +
    C h_j))`` (and, with ``v``, its gated sum) through the fused kernels, updating ``norm_e``'s
    running statistics as :class:`MaskedBatchNorm` does in training.

    :param layer: the layer (its ``A``, ``B``, ``C``, ``norm_e``; :func:`fused_edge_applies` true)
    :param h: ``(B, N, d)`` node embeddings
    :param e: ``(B, N, N, d)`` edge embeddings
    :param edge_mask: ``(B, N, N)`` bool real edges, ``None`` when nothing is padded
    :param rank1: ``(dist (B, N, N), w (d,), b (d,))`` when ``e = dist · w + b`` (layer 0)
    :param v: ``(B, 1, N, d)`` the gated sum's values (padded ``j`` zero), or ``None``
    :return: ``e'`` ``(B, N, N, d)`` and the gated sum ``Σ_j σ(e_ij) ⊙ v_j`` ``(B, N, d)`` (``None``
        without ``v``)
    """
    bn = layer.norm_e.layer
    if not isinstance(bn, MaskedBatchNorm):
        raise TypeError(f"fused_edge_update needs a MaskedBatchNorm as norm_e, got {type(bn).__name__}")
    if e.dim() != 4 or e.shape[1] != e.shape[2] or e.shape[:2] != h.shape[:2]:
        raise ValueError(
            f"fused_edge_update needs dense edges (B, N, N, d) for nodes (B, N, d), got edges "
            f"{tuple(e.shape)} and nodes {tuple(h.shape)}"
        )
    chunk = chunk_rows(e)
    if rank1 is not None:
        dist, w, b = rank1
        out, agg, mean, var = FusedRank1EdgeUpdate.apply(
            e, dist, layer.A.weight @ w, layer.B(h) + layer.A(b), layer.C(h), bn.weight, bn.bias, edge_mask,
            bn.eps, v, chunk,
        )  # fmt: skip
    else:
        out, agg, mean, var = FusedEdgeUpdate.apply(
            e, layer.A.weight, layer.A.bias, layer.B(h), layer.C(h), bn.weight, bn.bias, edge_mask, bn.eps, v,
            chunk,
        )  # fmt: skip
    if bn.training and bn.track_running_stats:
        count = (
            float(edge_mask.sum()) if edge_mask is not None else float(e.shape[0] * e.shape[1] * e.shape[2])
        )
        with th.no_grad():
            bn.running_mean.lerp_(mean, bn.momentum)
            bn.running_var.lerp_(var * (count / max(count - 1.0, 1.0)), bn.momentum)
    return out, (agg if v is not None else None)
