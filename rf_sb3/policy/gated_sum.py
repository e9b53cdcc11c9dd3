"""The encoder's gated message sum ``Σ_j σ(e_ij) ⊙ v_j`` with a hand-written backward, in cache-sized chunks.

With autograd's own graph the message ``σ(e) ⊙ v`` of the dense edge tensor ``(B, N, N, d)``
costs about thirteen passes over memory of that size per layer (the gate is written and saved,
the message written and read by the sum; backward writes the gate's and the message's gradients
and reads them again); at the paper's sizes (128 missions of 20 areas, ``d = 128``) one such
tensor is 26 MB, beyond the core's caches. :class:`GatedSum` reads ``e`` and writes the gate once
forward, and reads the gate and writes ``e``'s gradient once backward, chunk by chunk while the
chunk is in cache (keeping the gate costs one write; recomputing it, a second sigmoid pass over
``e``, measured about 20 % more for the pair). The result is the same sum (forward: the same operations; backward: the same
derivative ``g ⊙ v ⊙ σ(e)(1 − σ(e))``, other rounding), tested against autograd in
``tests/test_policy_encoder.py``.
"""

from __future__ import annotations

from typing import Any

import torch as th

#: floats of the edge tensor per chunk (1 MB): the chunk and its temporaries stay in cache
CHUNK_ELEMS = 1 << 18


def chunk_rows(e: th.Tensor) -> int:
    """Batch rows per chunk of :class:`GatedSum` for the edge tensor ``e`` ``(B, N, N, d)``: rows
    that stay in cache on CPU; the whole batch on CUDA (no cache to fit, fewer kernel launches)."""
    return e.shape[0] if e.is_cuda else max(1, CHUNK_ELEMS // max(1, e[0].numel()))


def gated_sum_forward(e: th.Tensor, v: th.Tensor, chunk: int) -> tuple[th.Tensor, th.Tensor]:
    """:class:`GatedSum`'s forward: the sum ``(B, N, d)`` and the gates ``σ(e)`` ``(B, N, N, d)``
    its backward needs (kept: one write instead of a second sigmoid pass).

    :param e: ``(B, N, N, d)``; ``v``: ``(B, 1, N, d)``; ``chunk``: batch rows per chunk
    """
    out = e.new_empty((e.shape[0], e.shape[1], e.shape[3]))
    gates = th.empty_like(e)
    for s in range(0, e.shape[0], chunk):
        gate = th.sigmoid(e[s : s + chunk], out=gates[s : s + chunk])
        th.sum(gate * v[s : s + chunk], dim=2, out=out[s : s + chunk])
    return out, gates


def gated_sum_backward(
    gates: th.Tensor,
    v: th.Tensor,
    grad: th.Tensor,
    chunk: int,
    need_e: bool,
    need_v: bool,
    residual: th.Tensor | None = None,
) -> tuple[th.Tensor | None, th.Tensor | None]:
    """:class:`GatedSum`'s backward: ``e``'s gradient ``grad_i ⊙ v_j ⊙ σ(e)(1 − σ(e))`` (plus
    ``residual``, another edge-sized gradient of ``e``, added chunk by chunk while in cache) and
    ``v``'s ``Σ_i grad_i ⊙ σ(e_ij)``.

    :param gates: ``(B, N, N, d)`` from :func:`gated_sum_forward`; ``v``: ``(B, 1, N, d)``
    :param grad: ``(B, N, d)`` the sum's gradient
    :param residual: ``(B, N, N, d)`` or ``None``
    :return: ``(B, N, N, d)`` (or ``None`` unless ``need_e``) and ``(B, 1, N, d)`` (or ``None``)
    """
    grad_e = th.empty_like(gates) if need_e else None
    grad_v = th.empty_like(v) if need_v else None
    for s in range(0, gates.shape[0], chunk):
        part = slice(s, s + chunk)
        gate = gates[part]
        weighted = grad[part, :, None] * gate  # dL/d(message) ⊙ σ(e)
        if need_v:
            th.sum(weighted, dim=1, keepdim=True, out=grad_v[part])
        if need_e:  # dL/de = dL/dmsg ⊙ v ⊙ σ(e) (1 − σ(e))
            if residual is None:
                th.mul(weighted.mul_(v[part]), 1.0 - gate, out=grad_e[part])
            else:
                th.addcmul(residual[part], weighted.mul_(v[part]), 1.0 - gate, out=grad_e[part])
    return grad_e, grad_v


class GatedSum(th.autograd.Function):
    """``out[b, i] = Σ_j σ(e[b, i, j]) ⊙ v[b, j]``.

    Inputs ``e`` ``(B, N, N, d)``, ``v`` ``(B, 1, N, d)`` (broadcast over ``i``) and the chunk size
    in batch rows; output ``(B, N, d)``.
    """

    @staticmethod
    def forward(ctx: Any, e: th.Tensor, v: th.Tensor, chunk: int) -> th.Tensor:
        out, gates = gated_sum_forward(e, v, chunk)
        ctx.save_for_backward(gates, v)
        ctx.chunk = chunk
        return out

    @staticmethod
    def backward(ctx: Any, grad: th.Tensor) -> tuple[th.Tensor | None, th.Tensor | None, None]:
        gates, v = ctx.saved_tensors
        need_e, need_v = ctx.needs_input_grad[0], ctx.needs_input_grad[1]
        grad_e, grad_v = gated_sum_backward(gates, v, grad, ctx.chunk, need_e, need_v)
        return grad_e, grad_v, None


def gated_sum(e: th.Tensor, v: th.Tensor) -> th.Tensor:
    """``Σ_j σ(e_ij) ⊙ v_j`` over the third dimension: :class:`GatedSum` when gradients are recorded,
    else the plain expression (in place, no graph to save).

    :param e: ``(B, N, N, d)`` edge embeddings
    :param v: ``(B, 1, N, d)`` neighbour values
    :return: ``(B, N, d)``
    """
    if th.is_grad_enabled() and (e.requires_grad or v.requires_grad):
        return GatedSum.apply(e, v, chunk_rows(e))
    return th.sigmoid(e).mul_(v).sum(dim=2)
