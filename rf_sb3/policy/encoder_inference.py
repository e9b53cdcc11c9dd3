"""The encoder's default inference path: its layers without gradients for a dense graph with
running-statistics BatchNorm, in place on the edge tensors and TorchScript-able
(:meth:`rf_sb3.policy.encoder.GatedGCNEncoder._run` calls :func:`dense_inference_layers` under
:func:`rf_sb3.policy.scripting.scripted`; same results as the layers' own forward)."""

from __future__ import annotations

import torch as th
from torch import nn

from rf_sb3.policy.edge_features import outer


def _running_norm(x: th.Tensor, p: list[th.Tensor], eps: float) -> th.Tensor:
    """:class:`MaskedBatchNorm` in eval mode (running statistics ``p = [mean, var, weight, bias]``)."""
    return nn.functional.batch_norm(x.reshape(-1, x.shape[-1]), p[0], p[1], p[2], p[3], False, 0.0, eps).view(
        x.shape
    )


def dense_inference_layer(
    h: th.Tensor,
    e: th.Tensor,
    count: th.Tensor | None,
    node_mask: th.Tensor | None,
    p: list[th.Tensor],
    eps: list[float],
    rank1: list[th.Tensor],
) -> tuple[th.Tensor, th.Tensor | None]:
    """:meth:`GatedGCNLayer.forward` without gradients for a dense graph, ``"mean"`` (``count``
    given) or ``"sum"`` aggregation and running-statistics BatchNorm (:meth:`GatedGCNLayer.inference_params`
    gives ``p`` and ``eps``); in place on the edge tensors, TorchScript-able.

    :param h: ``(B, N, d)``; ``e``: ``(B, N, N, d)``; ``count``: ``(B, N, 1)``; ``node_mask``: ``(B, N)`` or ``None``
    :param p: ``U.w, U.b, V.w, V.b`` and ``norm_h``'s ``mean, var, weight, bias``, then, if the layer
        updates edges, the same for ``A, B, C`` and ``norm_e``
    :param rank1: ``[f, w, b]`` when ``e = outer(f, w) + b`` (layer 0: ``f`` ``(B, N, N)`` with ``w``
        ``(d,)``, or ``(B, N, N, F)`` with ``w`` ``(d, F)``; ``b`` ``(d,)``), else empty
    :return: ``h^{l+1}`` and ``e^{l+1}`` (``None`` without the edge update)
    """
    vh = nn.functional.linear(h, p[2], p[3])
    if node_mask is not None:
        vh = vh * node_mask.unsqueeze(-1).to(vh.dtype)  # padded j contribute nothing
    agg = th.sigmoid(e).mul_(vh.unsqueeze(1)).sum(dim=2)
    if count is not None:
        agg = agg / count.clamp_min(1.0)
    h_new = h + th.relu(_running_norm(nn.functional.linear(h, p[0], p[1]) + agg, p[4:8], eps[0]))
    if len(p) == 8:
        return h_new, None
    if len(rank1) > 0:
        pre = outer(rank1[0], p[8] @ rank1[1]).add_(nn.functional.linear(rank1[2], p[8], p[9]))
    else:
        pre = nn.functional.linear(e, p[8], p[9])
    pre = pre.add_(nn.functional.linear(h, p[10], p[11]).unsqueeze(2)).add_(
        nn.functional.linear(h, p[12], p[13]).unsqueeze(1)
    )
    return h_new, th.relu_(_running_norm(pre, p[14:18], eps[1])).add_(e)


def dense_inference_layers(
    corners: th.Tensor,
    feats: th.Tensor,
    count: th.Tensor | None,
    node_mask: th.Tensor | None,
    area_mask: th.Tensor,
    embed: list[th.Tensor],
    params: list[list[th.Tensor]],
    eps: list[list[float]],
) -> th.Tensor:
    """:meth:`GatedGCNEncoder._run` without gradients, on :func:`dense_inference_layer` (TorchScript-able).

    :param feats: the edge features: ``(B, N, N)`` (one feature) or ``(B, N, N, F)``
    :param embed: ``[node_embed.weight, node_embed.bias, w, edge_embed.bias]`` with ``w`` the edge
        embedding's weight as :meth:`GatedGCNEncoder.edge_weight` gives it (``(d,)`` or ``(d, F)``)
    :param params: per layer, :func:`dense_inference_layer`'s ``p``; ``eps`` likewise
    :return: ``(B, N, d)``, zero for padded areas
    """
    h = nn.functional.linear(corners.flatten(2), embed[0], embed[1])
    e = outer(feats, embed[2]).add_(embed[3])
    rank1 = [feats, embed[2], embed[3]]
    for p, ep in zip(params, eps):
        h, e_next = dense_inference_layer(h, e, count, node_mask, p, ep, rank1)
        rank1 = []
        if e_next is not None:
            e = e_next
    return h * area_mask.unsqueeze(-1).to(h.dtype)
