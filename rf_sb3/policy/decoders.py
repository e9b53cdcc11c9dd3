"""Decoder modules, one per env decision head, found by the head's name in :data:`DECODERS`.

Every decoder maps (encoding, decoding state, the actions of the heads before it) to clipped
logits ``M · tanh(·)`` over its choices, plus the mask of valid choices read from the observation:

* ``"area"`` — Network I: context ``ĥ^C = W_F[h_G, h_first, h_last]`` (learned placeholders
  before the first step), ``h^C = MHA_1(W_C1 ĥ^C, W_A1 h, W_A2 h)`` with ``n_attention_heads`` attention heads over the
  areas still valid, logits ``M · tanh((W_Q1 h^C)ᵀ (W_K1 h_j) / √d)``;
* ``"start"`` — Network II: the current location as query, 1-head attention over the chosen
  area's corner embeddings, logits over the ``K`` corners;
* ``"pattern"`` — Network III: the chosen corner as query, 1-head attention over the embeddings of
  the modes' exit points, logits over the ``P`` patterns.

Deviations from the paper's Networks II/III, both about what the linear embeddings see:

* geometric inputs are expressed in the chosen area's frame (offsets from its center divided by
  its mean corner radius; the current location as a unit direction and a distance from the
  center), so the same network serves every position and size (raw unit-square coordinates
  differ by ~0.01 between the corners of one area and are hard to separate);
* the query also adds a projection of the chosen area's encoder embedding ``h_j^L``
  (``head_context=True``), so the corner and pattern choices can depend on where the rest of the
  mission lies — the exit point fixes the next leg. ``head_context=False`` gives the paper's form.

A new head is one :class:`~rf_sb3.policy.decoder_base.HeadDecoder` subclass registered with
:func:`register_decoder` under the env head's name.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import ClassVar

import torch as th
from torch import nn

from envs.heads import head_position
from rf_sb3.policy.attention_ops import (
    area_frame,
    attention,
    clipped_compatibility,
    gather_rows,
    gather_rows2,
    moved_query,
)
from rf_sb3.policy.decoder_base import DecoderConfig, HeadDecoder, Prefix, folded_logit_keys
from rf_sb3.policy.state import DecodeState, Encoding

#: where the earlier heads' choices sit in a decoder's ``prefix`` (the cycle's order, by head name)
AREA, START = head_position("area"), head_position("start")


#: the decoder class of each decision head, by the head's name (:func:`register_decoder`)
DECODERS: dict[str, type[HeadDecoder]] = {}


def register_decoder(name: str) -> Callable[[type[HeadDecoder]], type[HeadDecoder]]:
    """Class decorator: register a decoder module for the env decision head ``name``."""

    def wrap(cls: type[HeadDecoder]) -> type[HeadDecoder]:
        cls.name = name
        DECODERS[name] = cls
        return cls

    return wrap


def make_decoder(name: str, cfg: DecoderConfig) -> HeadDecoder:
    """Instantiate the decoder registered for head ``name``."""
    if name not in DECODERS:
        raise ValueError(f"no decoder module registered for head {name!r}; registered: {sorted(DECODERS)}")
    return DECODERS[name](cfg)


@register_decoder("area")
class AreaDecoder(HeadDecoder):
    """Network I: which area next (paper eqs. h_c_init, MHA_1, P_j)."""

    def __init__(self, cfg: DecoderConfig):
        super().__init__(cfg)
        d = cfg.embed_dim
        if d % cfg.n_attention_heads:
            raise ValueError(f"embed_dim {d} must be divisible by n_attention_heads {cfg.n_attention_heads}")
        self.W_F = nn.Linear(3 * d, d, bias=False)
        self.first_placeholder = nn.Parameter(th.empty(d).uniform_(-1, 1))
        self.last_placeholder = nn.Parameter(th.empty(d).uniform_(-1, 1))
        self.W_C1 = nn.Linear(d, d, bias=False)
        self.W_A1 = nn.Linear(d, d, bias=False)
        self.W_A2 = nn.Linear(d, d, bias=False)
        self.W_O1 = nn.Linear(d, d, bias=False)
        self.W_Q1 = nn.Linear(d, d, bias=False)
        self.W_K1 = nn.Linear(d, d, bias=False)

    @property
    def n_choices(self) -> int:
        return self.cfg.n_areas

    def _context_maps(self) -> th.Tensor:
        """``(W_C1 W_F^g)ᵀ, (W_C1 W_F^f)ᵀ, (W_C1 W_F^l)ᵀ`` and the query part of the two placeholders,
        stacked ``(4, d, d)`` (the placeholder row is broadcast over the last matrix's rows)."""
        d = self.cfg.embed_dim
        wc = self.W_C1.weight
        wg, wf, wl = ((wc @ self.W_F.weight[:, i * d : (i + 1) * d]).T for i in range(3))
        placeholder = self.first_placeholder @ wf + self.last_placeholder @ wl
        return th.stack([wg, wf, wl, placeholder.expand(d, d)])

    def precompute(self, enc: Encoding) -> dict[str, th.Tensor]:
        """Static parts: ``Q_1 = W_C1 W_F [h_G, h_first, h_last]`` is linear, so ``W_C1 W_F`` is applied
        to each third ahead (to ``h_G``, to every ``h_j`` and to the placeholders)."""
        bsz, n, d = enc.nodes.shape
        h = self.cfg.n_attention_heads
        wg, wf, wl, placeholder_rows = self.folded(
            "context",
            self._context_maps,
            self.W_C1.weight,
            self.W_F.weight,
            self.first_placeholder,
            self.last_placeholder,
        )
        return {
            "q_graph": enc.graph @ wg,
            "q_first": enc.nodes @ wf,
            "q_last": enc.nodes @ wl,
            "q_placeholder": placeholder_rows[0].expand(bsz, d),
            "glimpse_k": (self.W_A1(enc.nodes) / math.sqrt(d // h))
            .view(bsz, n, h, d // h)
            .transpose(1, 2)
            .contiguous(),
            "glimpse_v": self.W_A2(enc.nodes).view(bsz, n, h, d // h).transpose(1, 2).contiguous(),
            "logit_k": folded_logit_keys(self, self.W_K1(enc.nodes), self.W_Q1, self.W_O1),
        }

    def mask(self, enc: Encoding, state: DecodeState, prefix: Prefix) -> th.Tensor:
        return state.area_valid

    def query(
        self,
        enc: Encoding,
        state: DecodeState,
        started: bool | None = None,
        first_part: th.Tensor | None = None,
    ) -> th.Tensor:
        """The context query ``Q_1 = W_C1 W_F [h_G, h_first, h_last]`` ``(B, d)``.

        :param started: ``True``/``False`` when the caller knows that every row has (not) made its
            first step (the same values, fewer operations); ``None``: read it from ``state``
        :param first_part: with ``started``, the first area's part ``(B, d)`` if the caller kept it
            (:meth:`first_part`; it does not change after the first step)
        """
        c, rows = enc.cache[self.name], enc.rows
        if started is False:
            return c["q_graph"] + c["q_placeholder"]
        if started:
            first = self.first_part(enc, state.first) if first_part is None else first_part
            return c["q_graph"] + (first + c["q_last"][rows, state.last])
        first, last = state.first.clamp_min(0), state.last.clamp_min(0)
        tour = gather_rows(c["q_first"], first, rows) + gather_rows(c["q_last"], last, rows)
        q_graph, q_placeholder = c["q_graph"], c["q_placeholder"]
        if first.dim() > 1:  # a state per step (B, T): the static parts broadcast over the steps
            lead = (enc.batch_size, *([1] * (first.dim() - 1)), q_graph.shape[-1])
            q_graph, q_placeholder = q_graph.view(lead), q_placeholder.reshape(lead)
        return q_graph + th.where((state.first >= 0).unsqueeze(-1), tour, q_placeholder)

    def first_part(self, enc: Encoding, first: th.Tensor) -> th.Tensor:
        """The first area's part of the context query, ``(B, d)``; ``first`` ``(B,)`` must be ``>= 0``."""
        return enc.cache[self.name]["q_first"][enc.rows, first]

    def logits_for_query(self, enc: Encoding, q: th.Tensor, valid: th.Tensor) -> th.Tensor:
        """Clipped logits ``(B, *S, N)`` of context queries ``q`` ``(B, *S, d)`` over the ``valid``
        ``(B, *S, N)`` areas (``S``: e.g. the steps of an episode, all at once)."""
        c, bsz, d, h = enc.cache[self.name], enc.batch_size, self.cfg.embed_dim, self.cfg.n_attention_heads
        lead = tuple(q.shape[1:-1])
        keys, values, logit_k = c["glimpse_k"], c["glimpse_v"], c["logit_k"]
        if lead:  # broadcast the per-mission keys over the extra dimensions
            ones = [1] * len(lead)
            keys, values = keys.view(bsz, *ones, *keys.shape[1:]), values.view(bsz, *ones, *values.shape[1:])
            logit_k = logit_k.view(bsz, *ones, *logit_k.shape[1:])
        glimpse = attention(q.view(bsz, *lead, h, d // h), keys, values, valid.unsqueeze(-2))
        return clipped_compatibility(glimpse.reshape(bsz, *lead, d), logit_k, self.cfg.tanh_clip)

    def logits(self, enc: Encoding, state: DecodeState, prefix: Prefix) -> th.Tensor:
        return self.logits_for_query(enc, self.query(enc, state), state.area_valid)


@register_decoder("start")
class StartDecoder(HeadDecoder):
    """Network II: the entry corner of the chosen area (paper eqs. h_s_C, P_k).

    Query features of area ``j``: unit direction from its center to the current location, that
    distance, and a flag "no current location yet" (first step; the features are then zero).
    Key features of corner ``k``: ``(C_jk - p_j) / r_j``.
    """

    n_query_features: ClassVar[int] = 4

    def __init__(self, cfg: DecoderConfig):
        super().__init__(cfg)
        m = cfg.mode_dim
        self.W_Lambda = nn.Linear(2, m, bias=False)
        self.W_Lambda1 = nn.Linear(m, m, bias=False)
        self.W_Lambda2 = nn.Linear(m, m, bias=False)
        self.W_K2 = nn.Linear(m, m, bias=False)
        self.W_C2 = nn.Linear(self.n_query_features, m)
        self.W_H2 = nn.Linear(cfg.embed_dim, m, bias=False) if cfg.head_context else None
        self.W_O2 = nn.Linear(m, m, bias=False)
        self.W_Q2 = nn.Linear(m, m, bias=False)

    @property
    def n_choices(self) -> int:
        return self.cfg.n_corners

    def precompute(self, enc: Encoding) -> dict[str, th.Tensor]:
        u, _ = area_frame(enc.mission.corners, enc.mission.centers)
        emb = self.W_Lambda(u)
        keys = [
            self.W_Lambda1(emb) / math.sqrt(self.cfg.mode_dim),
            self.W_Lambda2(emb),
            folded_logit_keys(self, self.W_K2(emb), self.W_Q2, self.W_O2),
        ]
        query_bias = self.W_C2.bias + (self.W_H2(enc.nodes) if self.W_H2 is not None else 0.0)
        return {
            "kvl": th.stack(keys, dim=2),  # (B, N, 3, K, m): one gather per step, contiguous parts
            "center": enc.mission.centers,
            "query_bias": query_bias.expand(*enc.nodes.shape[:2], -1),
        }

    def is_fixed(self, enc: Encoding) -> bool:
        return bool((enc.mission.corner_mask.sum(-1) <= 1).all())

    def mask(self, enc: Encoding, state: DecodeState, prefix: Prefix) -> th.Tensor:
        return gather_rows(enc.mission.corner_mask, prefix[AREA], enc.rows)

    def query(
        self, enc: Encoding, state: DecodeState, area: th.Tensor, started: bool | None = None
    ) -> th.Tensor:
        """``q = W_C2 [dir · s, dist · s, 1 - s] + W_H2 h_j`` (``s``: started), computed as
        ``where(s, W_dir dir + w_dist dist, w_flag) + b + W_H2 h_j`` (the same map, fewer ops).

        :param area: ``(B, *S)`` the chosen areas ``j``
        :param started: ``True``/``False`` when the caller knows that every row has (not) made its
            first step (the same values, fewer operations); ``None``: read it from ``state``
        :return: ``(B, *S, m)``
        """
        c, rows = enc.cache[self.name], enc.rows
        w = self.W_C2.weight
        bias = gather_rows(c["query_bias"], area, rows)
        if started is False:
            return w[:, 3] + bias
        per_step = state.first.dim() == area.dim() > 1  # a state per step (B, T) and its areas
        shape = (-1, *([1] * (area.dim() - 1)), 2)
        current = state.current if per_step else state.current.view(shape)
        moved = moved_query(current - gather_rows(c["center"], area, rows), w)
        if started:
            return moved + bias
        started_t = (
            (state.first >= 0).unsqueeze(-1) if per_step else (state.first >= 0).view((*shape[:-1], 1))
        )
        return th.where(started_t, moved, w[:, 3]) + bias

    def logits_for_query(self, enc: Encoding, q: th.Tensor, area: th.Tensor, mask: th.Tensor) -> th.Tensor:
        """Clipped logits ``(B, *S, K)`` of the query ``q`` ``(B, *S, m)`` over area ``j``'s corners.

        :param mask: ``(B, *S, K)`` the valid corners of the chosen areas (:meth:`mask`)
        """
        k, v, logit_k = gather_rows(enc.cache[self.name]["kvl"], area, enc.rows).unbind(dim=-3)
        return clipped_compatibility(attention(q, k, v, mask), logit_k, self.cfg.tanh_clip)

    def logits(self, enc: Encoding, state: DecodeState, prefix: Prefix) -> th.Tensor:
        area = prefix[AREA]
        mask = gather_rows(enc.mission.corner_mask, area, enc.rows)
        return self.logits_for_query(enc, self.query(enc, state, area), area, mask)


@register_decoder("pattern")
class PatternDecoder(HeadDecoder):
    """Network III: the coverage pattern given area and corner (paper eqs. hK, P_p).

    Query features: the chosen corner ``(C_jk - p_j) / r_j``. Key features of pattern ``z``: the
    exit ``e_jkz`` relative to the corner and to the center, and the coverage length relative to
    the area's mean, all divided by ``r_j``.
    """

    n_key_features: ClassVar[int] = 5

    def __init__(self, cfg: DecoderConfig):
        super().__init__(cfg)
        m = cfg.mode_dim
        self.W_Psi = nn.Linear(self.n_key_features, m, bias=False)
        self.W_Psi1 = nn.Linear(m, m, bias=False)
        self.W_Psi2 = nn.Linear(m, m, bias=False)
        self.W_K3 = nn.Linear(m, m, bias=False)
        self.W_C3 = nn.Linear(2, m)
        self.W_H3 = nn.Linear(cfg.embed_dim, m, bias=False) if cfg.head_context else None
        self.W_O3 = nn.Linear(m, m, bias=False)
        self.W_Q3 = nn.Linear(m, m, bias=False)

    @property
    def n_choices(self) -> int:
        return self.cfg.n_patterns

    def precompute(self, enc: Encoding) -> dict[str, th.Tensor]:
        """All of Network III depends only on the (area, corner) pair: its logits for every pair
        ``(B, N, K, P)`` are computed here, once per episode."""
        ms = enc.mission
        u, r = area_frame(ms.corners, ms.centers)
        r5 = r[..., None, None]  # (B, N, 1, 1, 1)
        from_corner = (ms.exits - ms.corners[:, :, :, None]) / r5
        from_center = (ms.exits - ms.centers[:, :, None, None]) / r5
        rel_len = (ms.lengths - ms.lengths.mean(dim=(2, 3), keepdim=True)) / r[..., None]
        feats = th.cat([from_corner, from_center, rel_len[..., None]], dim=-1)
        q = self.W_C3(u)  # (B, N, K, m)
        if self.W_H3 is not None:
            q = q + self.W_H3(enc.nodes)[:, :, None]
        # keys, values and logit keys are linear in the 5 exit features: one product with the
        # folded (5, 3m) map instead of materializing the (B, N, K, P, m) embedding W_Psi g
        keys, values, logit_k = (feats @ self.folded("keys", self._key_maps, *self._key_params())).chunk(
            3, dim=-1
        )
        glimpse = attention(q, keys, values, ms.pattern_mask)
        return {"logits": clipped_compatibility(glimpse, logit_k, self.cfg.tanh_clip)}

    def _key_params(self) -> tuple[th.Tensor, ...]:
        return tuple(
            m.weight for m in (self.W_Psi, self.W_Psi1, self.W_Psi2, self.W_K3, self.W_Q3, self.W_O3)
        )

    def _key_maps(self) -> th.Tensor:
        """``[(W_Psi1 W_Psi)ᵀ / √m | (W_Psi2 W_Psi)ᵀ | (W_K3 W_Psi)ᵀ W_Q3 W_O3 / √m]``, ``(5, 3m)``."""
        scale = 1.0 / math.sqrt(self.cfg.mode_dim)
        w = self.W_Psi.weight  # (m, 5)
        return th.cat(
            [
                (self.W_Psi1.weight @ w).T * scale,
                (self.W_Psi2.weight @ w).T,
                (self.W_K3.weight @ w).T @ (self.W_Q3.weight @ self.W_O3.weight) * scale,
            ],
            dim=1,
        )

    def is_fixed(self, enc: Encoding) -> bool:
        return bool((enc.mission.pattern_mask.sum(-1) <= 1).all())

    def mask(self, enc: Encoding, state: DecodeState, prefix: Prefix) -> th.Tensor:
        return gather_rows2(enc.mission.pattern_mask, prefix[AREA], prefix[START], enc.rows)

    def logits(self, enc: Encoding, state: DecodeState, prefix: Prefix) -> th.Tensor:
        return gather_rows2(enc.cache[self.name]["logits"], prefix[AREA], prefix[START], enc.rows)


#: the default decision heads in action order and the decoder class each must have for the
#: fast paths (``rf_sb3.policy.fast_decode``, ``rf_sb3.policy.teacher``), which call their forms
DEFAULT_DECODERS: tuple[tuple[str, type[HeadDecoder]], ...] = (
    ("area", AreaDecoder),
    ("start", StartDecoder),
    ("pattern", PatternDecoder),
)


def are_default_decoders(decoders: Mapping[str, HeadDecoder]) -> bool:
    """Whether ``decoders`` (name → module, in action order) are exactly :data:`DEFAULT_DECODERS`."""
    if tuple(decoders) != tuple(name for name, _ in DEFAULT_DECODERS):
        return False
    return all(type(decoders[name]) is cls for name, cls in DEFAULT_DECODERS)
