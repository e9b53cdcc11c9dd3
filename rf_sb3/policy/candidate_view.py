"""A local candidate view for the area head (``policy_kwargs["candidate_areas"]``).

INViT (Fang et al. 2024), ELG (Gao et al. 2024) and L2R let a routing decoder choose only among the
``k`` nodes nearest to where it is, so a decoder trained on small instances sees, at any size,
a choice of the size it learned on. Here, from the second step on, the area head's glimpse and
its logits cover only the ``k`` unvisited areas with the shortest leg from the current position
(:func:`~rf_sb3.policy.distance_bias.leg_lengths`; ties at the ``k``-th leg are all kept); the
first area is still chosen among all. With fewer than ``k`` areas left the view is every valid
area, so a mission of at most ``k + 1`` areas is decoded exactly as without the view.

The view is applied in the logits (areas outside it get the masked value ``-1e9``, as the
distribution gives invalid choices), computed once per step: the policy's distribution, its
log-probabilities and its sampling see only the candidates, in training as in planning. The
planner's solved heads, refinements and local search still see the whole mission.

The module is a subclass of the distance-biased area decoder (``distance_bias`` 0: no bias), so a
policy with a view decodes through the general step loop, like one with a bias.
"""

from __future__ import annotations

import torch as th

from rf_sb3.policy.attention_ops import masked
from rf_sb3.policy.decoder_base import DecoderConfig, Prefix
from rf_sb3.policy.distance_bias import DistanceBiasedAreaDecoder, leg_lengths
from rf_sb3.policy.state import DecodeState, Encoding


def nearest_candidates(valid: th.Tensor, legs: th.Tensor, k: int) -> th.Tensor:
    """``(B, N)`` bool: of the ``valid`` ``(B, N)`` areas, those whose leg ``legs`` ``(B, N)`` is
    among the ``k`` shortest of their row (all of them where ``k`` or fewer are valid)."""
    if k >= valid.shape[-1]:
        return valid
    far = legs.masked_fill(~valid, float("inf"))
    kth = far.topk(k, dim=-1, largest=False).values[:, -1:]  # (B, 1)
    return valid & ((far <= kth) | ~th.isfinite(kth))


class CandidateAreaDecoder(DistanceBiasedAreaDecoder):
    """Network I over the ``k`` nearest unvisited areas (module docstring), with the optional
    distance bias of :class:`~rf_sb3.policy.distance_bias.DistanceBiasedAreaDecoder`.

    :param cfg: the decoders' shared sizes and options
    :param candidates: ``k``, the areas in view from the second step on
    :param alpha: ``α`` of the distance bias (``0``: none)
    :param learned: learn ``α``
    """

    def __init__(self, cfg: DecoderConfig, candidates: int, alpha: float = 0.0, learned: bool = False):
        super().__init__(cfg, alpha, learned)
        self.candidates = int(candidates)
        self.biased = self.learned or float(alpha) != 0.0

    def logits(self, enc: Encoding, state: DecodeState, prefix: Prefix) -> th.Tensor:
        """Clipped logits ``(B, N)`` over the view (the masked value outside it; every valid area
        before the first visit)."""
        legs = leg_lengths(enc, state)
        started = (state.first >= 0)[:, None]
        view = th.where(
            started, nearest_candidates(state.area_valid, legs, self.candidates), state.area_valid
        )
        logits = self.logits_for_query(enc, self.query(enc, state), view)
        if self.biased:
            logits = logits + self.bias(enc, state, legs)
        return masked(view, logits)


__all__ = ["CandidateAreaDecoder", "nearest_candidates"]
