"""The encoder's edge features ``f_ij`` and the edge embedding's product ``f W^T`` (see
:mod:`rf_sb3.policy.encoder`, whose docstring defines ``"center"`` and ``"corners"``)."""

from __future__ import annotations

import torch as th

#: the encoder's edge-feature sets (see :mod:`rf_sb3.policy.encoder`)
EDGE_FEATURES: tuple[str, ...] = ("center", "corners")


def n_edge_features(edge_features: str, n_corners: int) -> int:
    """``F``, the width of the edge features ``f_ij``: 1 for ``"center"``, ``1 + K²`` for ``"corners"``.

    :raises ValueError: for an unknown ``edge_features``
    """
    if edge_features not in EDGE_FEATURES:
        raise ValueError(f"unknown edge_features {edge_features!r}; choose one of {list(EDGE_FEATURES)}")
    return 1 if edge_features == "center" else 1 + n_corners * n_corners


def corner_distances(corners: th.Tensor) -> th.Tensor:
    """The ``K × K`` corner-to-corner distances of every pair of areas.

    :param corners: ``(B, N, K, 2)``
    :return: ``(B, N, N, K * K)``, entry ``[b, i, j, a * K + c]`` = ``‖corners[b, i, a] - corners[b, j, c]‖``
    """
    bsz, n, k, _ = corners.shape
    flat = corners.reshape(bsz, n * k, 2)
    exact = "donot_use_mm_for_euclid_dist"  # not |x|² + |y|² - 2 x·y, which rounds short distances
    d = th.cdist(flat, flat, compute_mode=exact).view(bsz, n, k, n, k)
    return d.permute(0, 1, 3, 2, 4).reshape(bsz, n, n, k * k)


def outer(x: th.Tensor, w: th.Tensor) -> th.Tensor:
    """The edge embedding's product ``f W^T`` over the edges: for one feature ``x[..., None] * w``
    as a matrix product ``(E, 1) @ (1, d)`` (its backward is two matrix-vector products instead of
    a broadcast product over the ``(..., d)`` edge tensor); for ``F`` features ``(E, F) @ (F, d)``.

    :param x: ``(...)`` with ``w`` ``(d,)``, or ``(..., F)`` with ``w`` ``(d, F)``
    :param w: ``(d,)`` or ``(d, F)``
    :return: ``(..., d)``
    """
    if w.dim() == 1:
        shape = list(x.shape)
        shape.append(w.shape[0])
        return (x.reshape(-1, 1) @ w.view(1, -1)).view(shape)
    shape = list(x.shape[:-1])
    shape.append(w.shape[0])
    return (x.reshape(-1, w.shape[1]) @ w.t()).view(shape)
