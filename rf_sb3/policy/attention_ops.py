"""Tensor operations of the decoders: row gathers, masking with a cached ``-1e9``, one-query
attention and clipped compatibilities, and the geometric frames of Networks II/III.

Shared by the decoder modules (:mod:`rf_sb3.policy.decoders`), the TorchScript fast decode
(:mod:`rf_sb3.policy.fast_decode`), teacher forcing and the action distribution; shapes in each
docstring (``B`` rows, ``N`` areas, ``K`` corners, ``C`` keys, ``d`` features).
"""

from __future__ import annotations

import torch as th
from torch import nn


def _row_index(x: th.Tensor, idx: th.Tensor) -> th.Tensor:
    return th.arange(x.shape[0], device=x.device).view(-1, *([1] * (idx.dim() - 1)))


def gather_rows(x: th.Tensor, idx: th.Tensor, rows: th.Tensor | None = None) -> th.Tensor:
    """``out[b, *s] = x[b, idx[b, *s]]``.

    :param x: ``(B, N, ...)``
    :param idx: ``(B, *S)`` long
    :param rows: optional cached ``arange(B)`` (used when ``idx`` is ``(B,)``)
    :return: ``(B, *S, ...)``
    """
    b = rows if rows is not None and idx.dim() == 1 else _row_index(x, idx)
    return x[b, idx]


def gather_rows2(x: th.Tensor, i: th.Tensor, j: th.Tensor, rows: th.Tensor | None = None) -> th.Tensor:
    """``out[b, *s] = x[b, i[b, *s], j[b, *s]]`` for ``x`` ``(B, N, K, ...)``."""
    b = rows if rows is not None and i.dim() == 1 else _row_index(x, i)
    return x[b, i, j]


def _dot(k: th.Tensor, q: th.Tensor) -> th.Tensor:
    """``out[..., c] = k[..., c, :] · q[..., :]``.

    A broadcast product and a sum rather than a batched matrix product: the matrices are tiny
    (one query), and on CPU ``bmm``'s backward over thousands of them is 3-5x slower.

    :param k: ``(..., C, d)``
    :param q: ``(..., d)``
    :return: ``(..., C)``
    """
    return (k * q.unsqueeze(-2)).sum(-1)


def clipped_compatibility(q: th.Tensor, k: th.Tensor, clip: float) -> th.Tensor:
    """``M · tanh(qᵀk)`` (keys already carry the ``1 / √d`` scale and any output projections).

    :param q: ``(..., d)``
    :param k: ``(..., C, d)``
    :return: ``(..., C)``
    """
    return clip * th.tanh(_dot(k, q))


MASKED_LOGIT = -1e9
_MASKED_VALUES: dict[tuple[th.dtype, th.device], th.Tensor] = {}


def masked_value(x: th.Tensor) -> th.Tensor:
    """The cached 0-dim ``-1e9`` tensor of ``x``'s dtype and device (see :func:`masked`)."""
    key = (x.dtype, x.device)
    value = _MASKED_VALUES.get(key)
    if value is None:
        with th.inference_mode(False):  # a normal tensor: usable with and without autograd
            value = _MASKED_VALUES[key] = th.tensor(MASKED_LOGIT, dtype=x.dtype, device=x.device)
    return value


def masked(mask: th.Tensor, x: th.Tensor) -> th.Tensor:
    """``where(mask, x, -1e9)``, the ``-1e9`` a cached 0-dim tensor of ``x``'s dtype and device.

    The same values as with the python scalar, but a scalar makes ``where`` build and convert a
    tensor at every call (two more operations, about 40 % of its time for a decoder step's sizes).

    :param mask: bool, broadcastable to ``x``
    :param x: values kept where ``mask`` is true
    """
    return th.where(mask, x, masked_value(x))


def filled_attention(q: th.Tensor, k: th.Tensor, v: th.Tensor, mask: th.Tensor, fill: th.Tensor) -> th.Tensor:
    """:func:`attention` with the masked score given (``fill``: :func:`masked_value`); TorchScript-able.

    :param q: ``(..., d)``
    :param k: ``(..., C, d)``
    :param v: ``(..., C, d)``
    :param mask: bool, broadcastable to ``(..., C)``
    :param fill: 0-dim score of masked keys
    :return: ``(..., d)``
    """
    attn = th.softmax(th.where(mask, _dot(k, q), fill), dim=-1)
    return (attn.unsqueeze(-1) * v).sum(-2)


def attention(q: th.Tensor, k: th.Tensor, v: th.Tensor, mask: th.Tensor) -> th.Tensor:
    """Scaled dot-product attention of one query over ``C`` keys (keys already scaled by ``1 / √d``).

    :param q: ``(..., d)``
    :param k: ``(..., C, d)``
    :param v: ``(..., C, d)``
    :param mask: bool, broadcastable to ``(..., C)`` (rows without any valid key attend uniformly;
        they are unused)
    :return: ``(..., d)``
    """
    return filled_attention(q, k, v, mask, masked_value(q))


def moved_query(rel: th.Tensor, w: th.Tensor) -> th.Tensor:
    """Network II's query part of a started row, ``W_dir dir + w_dist dist`` (TorchScript-able).

    :param rel: ``(..., 2)`` current location minus the chosen area's center
    :param w: ``(m, 4)`` the weight of ``W_C2`` (columns: direction x, y, distance, flag)
    :return: ``(..., m)``
    """
    dist = th.linalg.vector_norm(rel, 2.0, [-1], True)
    return th.addcmul(nn.functional.linear(rel, w[:, :2]) / dist.clamp_min(1e-6), dist, w[:, 2])


def area_frame(corners: th.Tensor, centers: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
    """Corner offsets in each area's frame and its mean corner radius.

    :param corners: ``(B, N, K, 2)``
    :param centers: ``(B, N, 2)``
    :return: ``u = (C - p) / r`` ``(B, N, K, 2)`` and ``r`` ``(B, N, 1)`` (clamped away from 0)
    """
    off = corners - centers[:, :, None]
    r = off.norm(dim=-1).mean(dim=-1, keepdim=True).clamp_min(1e-6)
    return off / r[..., None], r
