"""Decoding without autograd in fewer operations: the fast path of planning, baselines and sampling.

:func:`rf_sb3.policy.player.decode` uses :func:`fast_decode` when it applies
(:func:`fast_decode_applies`): greedy or sampled, no gradients, no teacher forcing, no entropy,
the default decision heads ``area → start → pattern`` with their own decoders, no fixed head, and every
row live with the same number of areas (forced first areas, multi-start, where no row has
started). (REINFORCE samples its training episodes this way and scores them with gradients
afterwards, :mod:`rf_sb3.policy.teacher`.) It computes **the same operations on the same
tensors** as the general path (``RouteFormerDistribution`` step by step), and samples with the
same calls in the same order, so actions and log-probabilities are bit-identical, sampled ones
for the same RNG state (``tests/test_policy_fast_decode.py``); what it leaves out:

* the per-step distribution object, its mask checks and its ``DecodeState`` copies;
* the ``started`` tests of the area and start queries (known: step 0 or not) and the re-gather of
  the first area's query part at every step (fixed after step 0);
* the corner mask gathered twice, the log-probability gathers of every step (one gather per head
  at the end instead) and the visited/step bookkeeping nobody reads.

A mission alone is about eighty tiny torch operations per decoder step in the general path, whose
dispatch cost, not arithmetic, dominates; here it is about fifty, and the step loop
(:func:`decode_steps`, plain tensors in, actions and log-probabilities out) runs under TorchScript
(:func:`decode_kernel`): the same aten operations in the same order, so the same results, without
Python's per-operation overhead (for one mission of 20 areas the decode takes about half the time
of the eager loop; ``docs/benchmarks.md``, Planner speed). Rows with mixed start states (some
started, some not) take the general loop.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import torch as th

from rf_sb3.policy.attention_ops import clipped_compatibility, filled_attention, masked_value, moved_query
from rf_sb3.policy.decoders import are_default_decoders
from rf_sb3.policy.scripting import scripted
from rf_sb3.policy.state import DecodeState, Encoding

if TYPE_CHECKING:
    from rf_sb3.policy.routeformer_policy import RouteFormerPolicy


def fast_decode_applies(policy: RouteFormerPolicy, encoding: Encoding, state: DecodeState) -> int | None:
    """The number of steps every row takes if :func:`fast_decode` applies, else ``None``.

    Needs: no autograd, the default decision heads with their own decoder classes, no row finished, the same
    number of areas left in every row, and every row started or none. Fixed and solved heads
    (masks that allow one value: ``fixed_heads``, TSP mode, ``solved_heads``) need nothing more:
    their masked softmax puts probability 1 (log-probability exactly 0) on that value, as the
    general loop does.
    """
    if th.is_grad_enabled() or not are_default_decoders(policy.decoders):
        return None
    left = state.area_valid.sum(-1)
    if not bool((left > 0).all()) or not bool((left == left[0]).all()):
        return None
    started = state.first >= 0
    if bool(started.any()) and not bool(started.all()):  # mixed rows: the general loop
        return None
    return int(left[0])


def decode_steps(
    q_graph: th.Tensor,
    q_first: th.Tensor,
    q_last: th.Tensor,
    q_placeholder: th.Tensor,
    glimpse_k: th.Tensor,
    glimpse_v: th.Tensor,
    logit_k: th.Tensor,
    kvl: th.Tensor,
    centers: th.Tensor,
    query_bias: th.Tensor,
    w_start: th.Tensor,
    pattern_logits: th.Tensor,
    corner_mask: th.Tensor,
    pattern_mask: th.Tensor,
    exits: th.Tensor,
    valid: th.Tensor,
    first: th.Tensor,
    last: th.Tensor,
    current: th.Tensor,
    rows: th.Tensor,
    fill: th.Tensor,
    first_areas: th.Tensor,
    clip: float,
    n_attention_heads: int,
    steps: int,
    deterministic: bool,
    started: bool,
    forced: bool,
) -> tuple[th.Tensor, th.Tensor]:
    """The decoder steps of :func:`fast_decode` on plain tensors (TorchScript-able: see :func:`decode_kernel`).

    The operations of :meth:`AreaDecoder.query`/``logits_for_query``, :meth:`StartDecoder.query`/
    ``logits_for_query`` and the pattern head's gather, in their order, on the decoders' cached
    tensors (``B`` rows, ``N`` areas, ``K`` corners, ``P`` patterns, ``d`` and ``m`` the embeddings):

    :param q_graph: ``(B, d)``, ``q_first``/``q_last`` ``(B, N, d)``, ``q_placeholder`` ``(B, d)``:
        Network I's query parts (``q_placeholder``: the learned placeholders', before the first step)
    :param glimpse_k: ``(B, h, N, d / h)``, ``glimpse_v`` likewise, ``logit_k`` ``(B, N, d)``: Network I's keys
    :param kvl: ``(B, N, 3, K, m)`` Network II's keys, values and logit keys; ``centers`` ``(B, N, 2)``;
        ``query_bias`` ``(B, N, m)``; ``w_start`` ``(m, 4)`` the weight of ``W_C2``
    :param pattern_logits: ``(B, N, K, P)`` Network III's logits of every (area, corner)
    :param corner_mask: ``(B, N, K)``, ``pattern_mask`` ``(B, N, K, P)`` bool; ``exits`` ``(B, N, K, P, 2)``
    :param valid: ``(B, N)`` areas still valid; ``first``/``last`` ``(B,)``; ``current`` ``(B, 2)``
    :param rows: ``(B,)`` ``arange``; ``fill``: 0-dim masked logit
    :param first_areas: ``(B,)`` long, with ``forced``: the area each row must choose at its first
        step (no row started): the area head's mask there allows only it (the general loop's
        ``action_masks``), its glimpse still attends over every valid area
    :param clip: ``M`` of ``M · tanh``; ``n_attention_heads``: Network I's attention heads
    :param started: every row has made its first step (else none has)
    :return: actions ``(B, T, 3)`` and step log-probabilities ``(B, T)``
    """
    bsz, d = q_graph.shape
    acts: list[th.Tensor] = []
    lps_area: list[th.Tensor] = []
    lps_start: list[th.Tensor] = []
    lps_pattern: list[th.Tensor] = []
    first_part = q_first[rows, first] if started else q_graph
    only_first = valid
    if forced:
        only_first = valid & th.zeros_like(valid).scatter(1, first_areas.view(-1, 1), True)
    for t in range(steps):
        if started:
            q = q_graph + (first_part + q_last[rows, last])
        else:
            q = q_graph + q_placeholder
        glimpse = filled_attention(
            q.view(bsz, n_attention_heads, d // n_attention_heads),
            glimpse_k,
            glimpse_v,
            valid.unsqueeze(-2),
            fill,
        )
        logits = clipped_compatibility(glimpse.reshape(bsz, d), logit_k, clip)
        area_mask = only_first if forced and t == 0 else valid
        lp_area = th.log_softmax(th.where(area_mask, logits, fill), dim=-1)
        j = lp_area.argmax(dim=-1) if deterministic else th.multinomial(lp_area.exp(), 1)[:, 0]
        corners = corner_mask[rows, j]
        bias = query_bias[rows, j]
        if started:
            q = moved_query(current.view(-1, 2) - centers[rows, j], w_start) + bias
        else:
            q = w_start[:, 3] + bias
        k, v, lk = kvl[rows, j].unbind(dim=-3)
        logits = clipped_compatibility(filled_attention(q, k, v, corners, fill), lk, clip)
        lp_start = th.log_softmax(th.where(corners, logits, fill), -1)
        c = lp_start.argmax(dim=-1) if deterministic else th.multinomial(lp_start.exp(), 1)[:, 0]
        patterns = pattern_mask[rows, j, c]
        lp_pattern = th.log_softmax(th.where(patterns, pattern_logits[rows, j, c], fill), dim=-1)
        z = lp_pattern.argmax(dim=-1) if deterministic else th.multinomial(lp_pattern.exp(), 1)[:, 0]
        acts.append(th.stack([j, c, z], dim=1))
        lps_area.append(lp_area)
        lps_start.append(lp_start)
        lps_pattern.append(lp_pattern)
        valid = valid.scatter(1, j.unsqueeze(1), False)
        if not started:
            first = th.where(first < 0, j, first)
            first_part = q_first[rows, first]
        last = j
        current = exits[rows, j, c, z]
        started = True
    actions = th.stack(acts, dim=1)  # (B, T, 3)
    # log p of each head's action, gathered once per head; summed in head order
    step_lp = th.stack(lps_area, dim=1).gather(-1, actions[:, :, 0:1])[..., 0]
    step_lp = step_lp + th.stack(lps_start, dim=1).gather(-1, actions[:, :, 1:2])[..., 0]
    step_lp = step_lp + th.stack(lps_pattern, dim=1).gather(-1, actions[:, :, 2:3])[..., 0]
    return actions, step_lp


def decode_kernel() -> Callable[..., tuple[th.Tensor, th.Tensor]]:
    """:func:`decode_steps` under TorchScript (:func:`rf_sb3.policy.scripting.scripted`)."""
    return scripted(decode_steps)


def fast_decode(
    policy: RouteFormerPolicy,
    encoding: Encoding,
    state: DecodeState,
    steps: int,
    deterministic: bool = True,
    first_areas: th.Tensor | None = None,
) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
    """Episodes of ``steps`` decisions per row (see :func:`fast_decode_applies`).

    :param policy: the policy whose decoders are used
    :param encoding: :meth:`RouteFormerPolicy.encode` of the missions
    :param state: the initial state (every row live, ``steps`` areas left in each)
    :param steps: decisions per row
    :param deterministic: greedy (each head's argmax) instead of sampling (torch's global RNG)
    :param first_areas: ``(B,)`` long, the valid area each row must visit first (no row started)
    :return: actions ``(B, T, 3)``, step log-probabilities ``(B, T)``, live ``(B, T)`` (all true)
    """
    area_dec = policy.decoders["area"]
    enc, ms = encoding, encoding.mission
    for name, dec in policy.decoders.items():  # encode() skips fixed (and solved) heads' tensors
        if name not in enc.cache:
            enc.cache[name] = dec.precompute(enc)
    area, start = enc.cache["area"], enc.cache["start"]
    actions, step_lp = decode_kernel()(
        area["q_graph"],
        area["q_first"],
        area["q_last"],
        area["q_placeholder"],
        area["glimpse_k"],
        area["glimpse_v"],
        area["logit_k"],
        start["kvl"],
        start["center"],
        start["query_bias"],
        policy.decoders["start"].W_C2.weight,
        enc.cache["pattern"]["logits"],
        ms.corner_mask,
        ms.pattern_mask,
        ms.exits,
        state.area_valid,
        state.first,
        state.last,
        state.current,
        enc.rows,
        masked_value(area["q_graph"]),
        state.first if first_areas is None else first_areas,  # unused without first areas
        float(area_dec.cfg.tanh_clip),
        int(area_dec.cfg.n_attention_heads),
        int(steps),
        bool(deterministic),
        bool((state.first >= 0).all()),
        first_areas is not None,
    )
    live = th.ones(actions.shape[:2], dtype=th.bool, device=actions.device)
    return actions, step_lp, live
