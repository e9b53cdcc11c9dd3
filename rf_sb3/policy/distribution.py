"""The autoregressive joint action distribution ``p[j, k, z] = p[j] · p[k | j] · p[z | j, k]``.

Heads are decoded in order (``area`` → ``start`` → ``pattern``); each head's logits depend on the
actions of the heads before it. Valid choices = the observation's conditional mask of the head
(``action_mask``'s area part, ``corner_mask[j]``, ``pattern_mask[j, k]``) AND the matching part of
any flat ``[area | corner | pattern]`` ``action_masks`` passed by sb3-contrib.

Entropy (:meth:`RouteFormerDistribution.entropy`) is the **exact entropy of one step's joint
distribution** over all ``N · K · P`` actions, by the chain rule
``H = H(J) + Σ_j p(j) H(K | j) + Σ_{j,k} p(j, k) H(Z | j, k)``: the conditional heads are evaluated
for every prefix at once (a ``(B, N)`` grid of areas and a ``(B, N, K)`` grid of (area, corner)
pairs), which is cheap because the conditional heads are small. It is not the entropy of a whole
episode's plan distribution (PPO's entropy bonus is per step anyway).

A head whose observation mask allows a single value everywhere in the batch (a *fixed* head, e.g.
``fixed_heads={"pattern": 0}``) is not evaluated at all: its log-probability and entropy are 0.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch as th
from sb3_contrib.common.maskable.distributions import MaskableDistribution

from rf_sb3.policy.attention_ops import MASKED_LOGIT, masked
from rf_sb3.policy.decoder_base import HeadDecoder
from rf_sb3.policy.state import DecodeState, Encoding

_MASKED = MASKED_LOGIT


class RouteFormerDistribution(MaskableDistribution):
    """Joint distribution of one decision step, conditioned on an encoding and a decoding state.

    :param decoders: one decoder per head, in decision order
    :param encoding: the episode's encoding (from :meth:`RouteFormerPolicy.encode`)
    :param state: the decoding state of this step
    :param action_masks: optional flat ``(B, sum(n_h))`` mask, combined (AND) with the observation's
    :param allow_empty: choosing actions for a row with no valid choice does not raise (finished
        missions in a batched rollout; the caller discards those rows)
    """

    def __init__(
        self,
        decoders: Sequence[HeadDecoder],
        encoding: Encoding,
        state: DecodeState,
        action_masks: np.ndarray | th.Tensor | None = None,
        allow_empty: bool = False,
    ):
        super().__init__()
        self.decoders = list(decoders)
        self.sizes = [d.n_choices for d in self.decoders]
        self.encoding = encoding
        self.state = state
        self.allow_empty = allow_empty
        self._external: list[th.Tensor] | None = None
        self._last_actions: th.Tensor | None = None
        self._last_log_prob: th.Tensor | None = None
        self._area_log_probs: th.Tensor | None = None  # the area head does not depend on a prefix
        self.apply_masking(action_masks)

    # ------------------------------------------------------------------ masks
    def apply_masking(self, masks: np.ndarray | th.Tensor | None) -> None:
        """Set (or with ``None`` remove) the flat external mask ``(B, sum(n_h))``."""
        self._last_actions = self._last_log_prob = self._area_log_probs = None
        if masks is None:
            self._external = None
            return
        bsz, total = self.encoding.batch_size, sum(self.sizes)
        m = th.as_tensor(masks, device=self.encoding.nodes.device)
        if m.numel() != bsz * total:
            layout = " | ".join(f"{d.name}:{n}" for d, n in zip(self.decoders, self.sizes))
            raise ValueError(
                f"action_masks must have shape (batch={bsz}, {total}) = [{layout}], got {tuple(m.shape)}"
            )
        m = m.reshape(bsz, total)
        if m.dtype != th.bool:
            m = m > 0.5
        self._external = list(th.split(m, self.sizes, dim=1))

    def head_mask(self, h: int, prefix: tuple[th.Tensor, ...]) -> th.Tensor:
        """Valid choices of head ``h`` given the earlier heads' actions.

        :param prefix: ``h`` tensors ``(B, *S)``
        :return: ``(B, *S, n_h)`` bool
        """
        mask = self.decoders[h].mask(self.encoding, self.state, prefix)
        if self._external is not None:
            ext = self._external[h]
            mask = mask & ext.view(ext.shape[0], *([1] * (mask.dim() - 2)), ext.shape[1])
        return mask

    def head_log_probs(self, h: int, prefix: tuple[th.Tensor, ...], check: bool = False) -> th.Tensor:
        """Masked log-probabilities of head ``h``.

        A row without any valid choice has uniform log-probabilities over all choices (callers
        ignore such rows: finished missions, prefixes of probability 0 in the entropy grid, or
        an invalid teacher-forced action whose log-probability is then about ``-1e9``).

        :param prefix: ``h`` tensors ``(B, *S)`` of earlier actions
        :param check: raise on a row without valid choice (when choosing actions) unless ``allow_empty``
        :return: ``(B, *S, n_h)``
        """
        mask = self.head_mask(h, prefix)
        if check:
            self._check_nonempty(h, mask)
        if self.encoding.fixed.get(self.decoders[h].name, False):  # fixed head: not evaluated
            return th.log_softmax(th.where(mask, 0.0, _MASKED), dim=-1)
        logits = self.decoders[h].logits(self.encoding, self.state, prefix)
        return th.log_softmax(masked(mask, logits), dim=-1)  # one op (masked_fill: 3)

    def _check_nonempty(self, h: int, mask: th.Tensor) -> None:
        """Raise (unless ``allow_empty``) if a row of ``mask`` ``(B, *S, n_h)`` has no valid choice."""
        if self.allow_empty:
            return
        empty = ~mask.any(dim=-1)
        if bool(empty.any()):
            row = int(th.nonzero(empty.reshape(empty.shape[0], -1).any(-1))[0, 0])
            raise ValueError(
                f"head {self.decoders[h].name!r}: no valid choice in batch row {row} "
                "(the observation's masks AND action_masks leave nothing)"
            )

    # --------------------------------------------------------------- actions
    def _area_lp(self, check: bool = False) -> th.Tensor:
        if self._area_log_probs is None:
            self._area_log_probs = self.head_log_probs(0, (), check=check)
        elif check:
            self._check_nonempty(0, self.head_mask(0, ()))
        return self._area_log_probs

    def _decode(self, deterministic: bool) -> th.Tensor:
        actions, log_prob = [], 0.0
        for h in range(len(self.decoders)):
            lp = self._area_lp(check=True) if h == 0 else self.head_log_probs(h, tuple(actions), check=True)
            if deterministic:
                a = lp.argmax(dim=-1)
            else:
                a = th.multinomial(lp.exp(), 1)[:, 0]
            actions.append(a)
            log_prob = log_prob + lp.gather(-1, a[:, None])[:, 0]
        out = th.stack(actions, dim=1)
        self._last_actions, self._last_log_prob = out, log_prob
        return out

    def sample(self) -> th.Tensor:
        """Sample ``(B, H)`` actions head by head."""
        return self._decode(deterministic=False)

    def mode(self) -> th.Tensor:
        """Greedy ``(B, H)`` actions: the most likely choice of each head given the earlier ones."""
        return self._decode(deterministic=True)

    def get_actions(self, deterministic: bool = False) -> th.Tensor:
        """:meth:`mode` if ``deterministic`` else :meth:`sample`."""
        return self.mode() if deterministic else self.sample()

    def log_prob_per_head(self, actions: th.Tensor) -> th.Tensor:
        """Teacher-forced ``log p`` of each head's action given the earlier ones.

        :param actions: ``(B, H)`` (float actions from a rollout buffer are accepted)
        :return: ``(B, H)``
        """
        actions = actions.reshape(actions.shape[0], -1).long()
        if actions.shape[1] != len(self.decoders):
            raise ValueError(
                f"actions must have {len(self.decoders)} columns (one per head), got {actions.shape[1]}"
            )
        cols = []
        for h in range(len(self.decoders)):
            lp = self._area_lp() if h == 0 else self.head_log_probs(h, tuple(actions[:, i] for i in range(h)))
            cols.append(lp.gather(-1, actions[:, h : h + 1])[:, 0])
        return th.stack(cols, dim=1)

    def log_prob(self, actions: th.Tensor) -> th.Tensor:
        """Joint log-probability ``(B,)`` of ``(B, H)`` actions (teacher forcing)."""
        if actions is self._last_actions and self._last_log_prob is not None:
            return self._last_log_prob
        return self.log_prob_per_head(actions).sum(dim=1)

    def entropy(self) -> th.Tensor:
        """Exact entropy ``(B,)`` of this step's joint distribution (chain rule over all prefixes)."""
        lp = self._area_lp()
        prob = lp.exp()
        ent = -(prob * lp).sum(-1)
        bsz = prob.shape[0]
        grids: list[th.Tensor] = []
        for h in range(1, len(self.decoders)):
            n_prev = self.sizes[h - 1]
            shape = (bsz, *self.sizes[:h])
            idx = th.arange(n_prev, device=prob.device).view(*([1] * h), n_prev)
            grids = [g[..., None].expand(shape) for g in grids] + [idx.expand(shape)]
            lp_h = self.head_log_probs(h, tuple(grids))
            p_h = lp_h.exp()
            h_cond = -(p_h * lp_h).sum(-1)
            ent = ent + (prob * h_cond).reshape(bsz, -1).sum(-1)
            prob = prob[..., None] * p_h
        return ent

    # ------------------------------------------- SB3 Distribution interface
    def proba_distribution_net(self, *args, **kwargs):  # type: ignore[override]
        raise NotImplementedError("RouteFormerDistribution is built by RouteFormerPolicy's decoders")

    def proba_distribution(self, *args, **kwargs):  # type: ignore[override]
        return self

    def actions_from_params(self, *args, deterministic: bool = False, **kwargs) -> th.Tensor:  # type: ignore[override]
        return self.get_actions(deterministic=deterministic)

    def log_prob_from_params(self, *args, **kwargs) -> tuple[th.Tensor, th.Tensor]:  # type: ignore[override]
        actions = self.sample()
        return actions, self.log_prob(actions)
