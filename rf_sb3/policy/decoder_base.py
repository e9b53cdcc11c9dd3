"""The interface of a decoder module (one per decision head): :class:`HeadDecoder`, the sizes and
options it is built with (:class:`DecoderConfig`) and :func:`folded_logit_keys`, the weight
folding the default decoders share. The decoders and their registry: :mod:`rf_sb3.policy.decoders`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import torch as th
from torch import nn

from rf_sb3.policy.state import DecodeState, Encoding

#: the earlier heads' actions a decoder is given, each ``(B, *S)`` long, in the cycle's order
Prefix = tuple[th.Tensor, ...]


@dataclass(frozen=True)
class DecoderConfig:
    """Sizes and options shared by the decoder modules.

    :param embed_dim: encoder embedding ``d`` (``d1``)
    :param n_attention_heads: attention heads of Network I
    :param mode_dim: embedding ``d2 = d3`` of Networks II and III
    :param tanh_clip: ``M`` in ``M · tanh(·)``
    :param head_context: add ``h_j^L`` to the queries of Networks II/III
    :param n_areas: ``N`` (``max_areas``)
    :param n_corners: ``K``
    :param n_patterns: ``P``
    """

    embed_dim: int
    n_attention_heads: int
    mode_dim: int
    tanh_clip: float
    head_context: bool
    n_areas: int
    n_corners: int
    n_patterns: int


def folded_logit_keys(decoder: HeadDecoder, keys: th.Tensor, w_q: nn.Linear, w_o: nn.Linear) -> th.Tensor:
    """Keys ``k'`` with ``(W_Q W_O g)ᵀ k / √d = gᵀ k'``: the per-step output projections move to the keys.

    :param decoder: the module owning ``w_q`` and ``w_o`` (caches the folded matrix)
    :param keys: ``(..., C, d)`` logit keys ``W_K h``
    :return: ``(..., C, d)``
    """
    scale = 1.0 / math.sqrt(keys.shape[-1])
    return keys @ decoder.folded("logit", lambda: w_q.weight @ w_o.weight * scale, w_q.weight, w_o.weight)


class HeadDecoder(nn.Module):
    """Base class of a decoder module for one decision head.

    :param cfg: shared sizes and options
    """

    name: ClassVar[str] = ""

    def __init__(self, cfg: DecoderConfig):
        super().__init__()
        self.cfg = cfg
        self._folds: dict[str, tuple[tuple, th.Tensor]] = {}

    def folded(self, key: str, fn: Callable[[], th.Tensor], *params: th.Tensor) -> th.Tensor:
        """``fn()``, a product of weight matrices; without gradients it is cached until one of
        ``params`` changes (new storage or an in-place update such as an optimizer step)."""
        if th.is_grad_enabled():
            return fn()
        version = tuple((p.data_ptr(), p._version) for p in params)
        hit = self._folds.get(key)
        if hit is None or hit[0] != version:
            hit = self._folds[key] = (version, fn())
        return hit[1]

    @property
    def n_choices(self) -> int:
        """Size of the head's action dimension."""
        raise NotImplementedError

    def precompute(self, enc: Encoding) -> dict[str, th.Tensor]:
        """Tensors that depend only on the encoding (computed once per episode), batch first."""
        return {}

    def is_fixed(self, enc: Encoding) -> bool:
        """Whether the observation's mask allows at most one choice everywhere (a fixed head)."""
        return False

    def mask(self, enc: Encoding, state: DecodeState, prefix: Prefix) -> th.Tensor:
        """Valid choices given the earlier heads' actions.

        :param prefix: the earlier heads' actions, each ``(B, *S)`` long
        :return: ``(B, *S, n_choices)`` bool
        """
        raise NotImplementedError

    def logits(self, enc: Encoding, state: DecodeState, prefix: Prefix) -> th.Tensor:
        """Clipped logits (unmasked).

        :param prefix: the earlier heads' actions, each ``(B, *S)`` long
        :return: ``(B, *S, n_choices)``
        """
        raise NotImplementedError
