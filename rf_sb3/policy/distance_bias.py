"""A distance- and size-aware bias on the area head's logits (``policy_kwargs["distance_bias"]``).

ICAM (Zhou et al. 2024), DAR (Wang et al. 2024) and L2R add ``-α · log2(n) · d(i, j)`` to a
routing decoder's compatibilities, so the choice among far and near nodes keeps its scale as the
instance grows (``n`` nodes in the same square are ``√n`` times closer). Here, at each step after
the first, area ``j``'s clipped logit gets

    b_j = -α · log2(n) · min_k ‖C[j, k] − current‖₂

with ``n`` the mission's real areas, ``current`` the position the drone is at (the exit of the
last area) and the minimum over ``j``'s valid entry corners: the length of the shortest leg into
``j``, whatever corner the start head then picks. ``α`` is fixed (``learn_distance_bias=False``)
or a parameter learned with the rest (initialized at the given value); ``α = 0`` is off, the
paper's configuration.

The module is a subclass of the area decoder, so a policy with the bias decodes through the
general step loop and scores teacher-forced episodes step by step (the TorchScript fast decode
and the batched teacher forcing apply to the default decoder classes only): the same values,
more operations.
"""

from __future__ import annotations

import torch as th
from torch import nn

from rf_sb3.policy.decoder_base import DecoderConfig, Prefix
from rf_sb3.policy.decoders import AreaDecoder
from rf_sb3.policy.state import DecodeState, Encoding


def leg_lengths(enc: Encoding, state: DecodeState) -> th.Tensor:
    """``(B, N)`` the shortest leg from the current position into each area (over its valid entry
    corners; ``inf`` for padded areas).

    :param enc: the episode's encoding (corners ``(B, N, K, 2)``, ``corner_mask`` ``(B, N, K)``)
    :param state: the step's state (``current`` ``(B, 2)``)
    """
    mission = enc.mission
    gaps = (mission.corners - state.current[:, None, None, :]).norm(dim=-1)  # (B, N, K)
    return gaps.masked_fill(~mission.corner_mask, float("inf")).amin(-1)


class DistanceBiasedAreaDecoder(AreaDecoder):
    """Network I with the bias of the module docstring added to its clipped logits.

    :param cfg: the decoders' shared sizes and options
    :param alpha: ``α`` (its initial value when learned)
    :param learned: learn ``α`` (a parameter ``distance_alpha``) instead of fixing it
    """

    def __init__(self, cfg: DecoderConfig, alpha: float, learned: bool = False):
        super().__init__(cfg)
        self.learned = bool(learned)
        if self.learned:
            self.distance_alpha = nn.Parameter(th.tensor(float(alpha)))
        else:
            self.register_buffer("distance_alpha", th.tensor(float(alpha)), persistent=False)

    def bias(self, enc: Encoding, state: DecodeState, legs: th.Tensor | None = None) -> th.Tensor:
        """``(B, N)`` the bias of this step (zeros before the first visit).

        :param enc: the episode's encoding (its mission tensors: corners ``(B, N, K, 2)``)
        :param state: the step's state (``current`` ``(B, 2)``, ``first`` ``(B,)``)
        :param legs: :func:`leg_lengths` of the step if the caller has them
        """
        legs = leg_lengths(enc, state) if legs is None else legs
        gaps = th.where(th.isfinite(legs), legs, th.zeros_like(legs))  # padded areas: masked anyway
        n_real = enc.mission.area_mask.sum(-1, keepdim=True).clamp_min(2).to(gaps.dtype)
        started = (state.first >= 0)[:, None].to(gaps.dtype)
        return -self.distance_alpha * th.log2(n_real) * gaps * started

    def logits(self, enc: Encoding, state: DecodeState, prefix: Prefix) -> th.Tensor:
        return super().logits(enc, state, prefix) + self.bias(enc, state)


__all__ = ["DistanceBiasedAreaDecoder", "leg_lengths"]
