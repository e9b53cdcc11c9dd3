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


class GatedSum(th.autograd.Function):
    """``out[b, i] = Σ_j σ(e[b, i, j]) ⊙ v[b, j]``.

    Inputs ``e`` ``(B, N, N, d)``, ``v`` ``(B, 1, N, d)`` (broadcast over ``i``) and the chunk size
    in batch rows; output ``(B, N, d)``.
    """

    @staticmethod
    def forward(ctx: Any, e: th.Tensor, v: th.Tensor, chunk: int) -> th.Tensor:
        out = e.new_empty((e.shape[0], e.shape[1], e.shape[3]))
        gates = th.empty_like(e)  # kept for backward: one write instead of a second sigmoid pass
        for s in range(0, e.shape[0], chunk):
            gate = th.sigmoid(e[s : s + chunk], out=gates[s : s + chunk])
            th.sum(gate * v[s : s + chunk], dim=2, out=out[s : s + chunk])
        ctx.save_for_backward(gates, v)
        ctx.chunk = chunk
        return out

    @staticmethod
    def backward(ctx: Any, grad: th.Tensor) -> tuple[th.Tensor | None, th.Tensor | None, None]:
        gates, v = ctx.saved_tensors
        chunk = ctx.chunk
        need_e, need_v = ctx.needs_input_grad[0], ctx.needs_input_grad[1]
        grad_e = th.empty_like(gates) if need_e else None
        grad_v = th.empty_like(v) if need_v else None
        for s in range(0, gates.shape[0], chunk):
            part = slice(s, s + chunk)
            gate = gates[part]
            weighted = grad[part, :, None] * gate  # dL/d(message) ⊙ σ(e)
            if need_v:
                th.sum(weighted, dim=1, keepdim=True, out=grad_v[part])
            if need_e:  # dL/de = dL/dmsg ⊙ v ⊙ σ(e) (1 − σ(e))
                th.mul(weighted.mul_(v[part]), 1.0 - gate, out=grad_e[part])
        return grad_e, grad_v, None


def gated_sum(e: th.Tensor, v: th.Tensor) -> th.Tensor:
    """``Σ_j σ(e_ij) ⊙ v_j`` over the third dimension: :class:`GatedSum` when gradients are recorded,
    else the plain expression (in place, no graph to save).

    :param e: ``(B, N, N, d)`` edge embeddings
    :param v: ``(B, 1, N, d)`` neighbour values
    :return: ``(B, N, d)``
    """
    if th.is_grad_enabled() and (e.requires_grad or v.requires_grad):
        # CPU: chunks that stay in cache; CUDA: one chunk (no cache to fit, fewer kernel launches)
        chunk = e.shape[0] if e.is_cuda else max(1, CHUNK_ELEMS // max(1, e[0].numel()))
        return GatedSum.apply(e, v, chunk)
    return th.sigmoid(e).mul_(v).sum(dim=2)
