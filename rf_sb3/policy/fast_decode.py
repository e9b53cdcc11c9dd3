"""Decoding without autograd in fewer operations: the fast path of planning, baselines and sampling.

:func:`rf_sb3.policy.player.decode` uses :func:`fast_decode` when it applies
(:func:`fast_decode_applies`): greedy or sampled, no gradients, no teacher forcing, no forced first
area, no entropy, the default heads ``area → start → pattern`` with their own decoders, no fixed
head, and every row live with the same number of areas. (REINFORCE samples its training episodes
this way and scores them with gradients afterwards, :mod:`rf_sb3.policy.teacher`.) It computes **the same operations on the same
tensors** as the general path (``RouteFormerDistribution`` step by step), and samples with the
same calls in the same order, so actions and log-probabilities are bit-identical, sampled ones
for the same RNG state (``tests/test_policy_fast_decode.py``); what it leaves out:

* the per-step distribution object, its mask checks and its ``DecodeState`` copies;
* the ``started`` tests of the area and start queries (known: step 0 or not) and the re-gather of
  the first area's query part at every step (fixed after step 0);
* the corner mask gathered twice, the log-probability gathers of every step (one gather per head
  at the end instead) and the visited/step bookkeeping nobody reads.

A mission alone is about eighty tiny torch operations per decoder step in the general path, whose
dispatch cost, not arithmetic, dominates; here it is about fifty.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch as th

from rf_sb3.policy.decoders import are_default_decoders, gather_rows, gather_rows2, masked
from rf_sb3.policy.state import DecodeState, Encoding

if TYPE_CHECKING:
    from rf_sb3.policy.routeformer_policy import RouteFormerPolicy


def fast_decode_applies(policy: RouteFormerPolicy, encoding: Encoding, state: DecodeState) -> int | None:
    """The number of steps every row takes if :func:`fast_decode` applies, else ``None``.

    Needs: no autograd, the default heads with their own decoder classes, no fixed head, no row
    finished and the same number of areas left in every row.
    """
    if th.is_grad_enabled() or not are_default_decoders(policy.decoders):
        return None
    if any(encoding.fixed.get(name, False) for name in policy.decoders):
        return None
    left = state.area_valid.sum(-1)
    if not bool((left > 0).all()) or not bool((left == left[0]).all()):
        return None
    return int(left[0])


def fast_decode(
    policy: RouteFormerPolicy, encoding: Encoding, state: DecodeState, steps: int, deterministic: bool = True
) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
    """Episodes of ``steps`` decisions per row (see :func:`fast_decode_applies`).

    :param policy: the policy whose decoders are used
    :param encoding: :meth:`RouteFormerPolicy.encode` of the missions
    :param state: the start state (every row live, ``steps`` areas left in each)
    :param steps: decisions per row
    :param deterministic: greedy (each head's argmax) instead of sampling (torch's global RNG)
    :return: actions ``(B, T, 3)``, step log-probabilities ``(B, T)``, live ``(B, T)`` (all true)
    """
    area_dec, start_dec = policy.decoders["area"], policy.decoders["start"]
    enc, ms, rows = encoding, encoding.mission, encoding.rows
    pattern_logits = enc.cache["pattern"]["logits"]
    valid, first, last, current = state.area_valid, state.first, state.last, state.current
    started = bool((first >= 0).all())
    if not started and bool((first >= 0).any()):  # mixed rows: the general query reads each row's state
        started_arg: bool | None = None
    else:
        started_arg = started

    def choose(lp: th.Tensor) -> th.Tensor:  # as RouteFormerDistribution's choice of one head
        return lp.argmax(dim=-1) if deterministic else th.multinomial(lp.exp(), 1)[:, 0]

    acts: list[th.Tensor] = []
    lps: list[tuple[th.Tensor, th.Tensor, th.Tensor]] = []
    first_part = area_dec.first_part(enc, first) if started_arg else None
    for _ in range(steps):
        view = DecodeState(state.visited, first, last, current, state.step, valid)
        q = area_dec.query(enc, view, started_arg, first_part)
        lp_area = th.log_softmax(masked(valid, area_dec.logits_for_query(enc, q, valid)), dim=-1)
        j = choose(lp_area)
        corner_mask = gather_rows(ms.corner_mask, j, rows)
        q = start_dec.query(enc, view, j, started_arg)
        lp_start = th.log_softmax(masked(corner_mask, start_dec.logits_for_query(enc, q, j, corner_mask)), -1)
        k = choose(lp_start)
        pattern_mask = gather_rows2(ms.pattern_mask, j, k, rows)
        lp_pattern = th.log_softmax(masked(pattern_mask, gather_rows2(pattern_logits, j, k, rows)), dim=-1)
        z = choose(lp_pattern)
        acts.append(th.stack([j, k, z], dim=1))
        lps.append((lp_area, lp_start, lp_pattern))
        valid = valid.scatter(1, j[:, None], False)
        if not started_arg:
            first = th.where(first < 0, j, first)
            first_part = area_dec.first_part(enc, first)
        last = j
        current = ms.exits[rows, j, k, z]
        started_arg = True
    actions = th.stack(acts, dim=1)  # (B, T, 3)
    step_lp = None
    for h in range(3):  # log p of each head's action, gathered once per head; summed in head order
        lp_h = th.stack([t[h] for t in lps], dim=1)  # (B, T, n_h)
        picked = lp_h.gather(-1, actions[:, :, h : h + 1])[..., 0]
        step_lp = picked if step_lp is None else step_lp + picked
    live = th.ones(actions.shape[:2], dtype=th.bool, device=actions.device)
    return actions, step_lp, live
