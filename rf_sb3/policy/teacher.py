"""Log-probabilities of whole decoded episodes in one pass over all steps (teacher forcing, batched in time).

Once an episode's actions are known, so is the decoding state before every step (areas still
valid, first and last area, current position): the ``T`` steps' log-probabilities do not depend on
each other and are computed together on ``(B, T, ...)`` tensors, with the decoders' own query and
logit functions (their ``(B, *S)`` forms), instead of ``T`` sequential steps. REINFORCE's training
episode uses it (:meth:`rf_sb3.policy.player.EpisodePlayer.play`): the episode is sampled without
autograd, then this pass gives ``log p`` with gradients — the same values as the sequential loop
to float rounding (``tests/test_policy_teacher.py``), one autograd graph of about fifty operations
instead of about eighty per step, and each gathered per-episode tensor gets its gradient in one
scatter instead of one per step.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch as th

from envs.heads import required_choices
from rf_sb3.policy.attention_ops import gather_rows, gather_rows2, masked
from rf_sb3.policy.decoders import AreaDecoder, are_default_decoders
from rf_sb3.policy.state import DecodeState, Encoding

if TYPE_CHECKING:
    from rf_sb3.policy.routeformer_policy import RouteFormerPolicy


def batched_log_probs_apply(policy: RouteFormerPolicy) -> bool:
    """Whether :func:`episode_log_probs` can score ``policy``'s episodes: the default decision heads
    ``area → start → pattern`` with their own decoder classes."""
    return are_default_decoders(policy.decoders)


def step_states(encoding: Encoding, state: DecodeState, actions: th.Tensor, live: th.Tensor) -> DecodeState:
    """The decoding state before every step of given episodes, as one state with a step dimension.

    :param encoding: the episodes' encoding
    :param state: the initial state ``(B, ...)``
    :param actions: ``(B, T, 3)`` the episodes' actions (zeros after a row finished)
    :param live: ``(B, T)`` the real steps (a prefix of each row)
    :return: a :class:`DecodeState` whose fields are ``(B, T, ...)``: ``visited``/``area_valid``
        ``(B, T, N)``, ``first``/``last``/``step`` ``(B, T)``, ``current`` ``(B, T, 2)``
    """
    bsz, steps = live.shape
    j, k, z = required_choices(actions)
    taken = th.zeros((bsz, steps, state.visited.shape[1]), dtype=th.bool, device=live.device)
    taken.scatter_(2, j[..., None], live[..., None])
    before = (taken.cumsum(dim=1) - taken.long()) > 0  # visited by an earlier step of the episode
    visited = state.visited[:, None] | before
    area_valid = state.area_valid[:, None] & ~before
    prev_j = th.cat([state.last[:, None], j[:, :-1]], dim=1)  # the area before each step
    first = th.where(state.first[:, None] >= 0, state.first[:, None], j[:, :1])
    first = th.cat([state.first[:, None], first.expand(bsz, steps - 1)], dim=1)
    exits = encoding.mission.exits[encoding.rows[:, None], j, k, z]  # (B, T, 2) exit of each step
    current = th.cat([state.current[:, None], exits[:, :-1]], dim=1)
    step = state.step[:, None] + th.arange(steps, device=live.device)[None]
    return DecodeState(visited, first, prev_j, current, step, area_valid)


def _area_logits(dec: AreaDecoder, enc: Encoding, q: th.Tensor, valid: th.Tensor) -> th.Tensor:
    """:meth:`AreaDecoder.logits_for_query` for all ``T`` steps, with matrix products over the steps.

    The step-by-step form multiplies and sums broadcast tensors (one query per mission: a matrix
    product would be a matrix-vector product, slower to differentiate); with ``T`` queries per
    mission those broadcasts are ``(B, T, h, N, d / h)`` tensors that no longer fit in the cache,
    and batched matrix products over the steps are the cheaper form. Same maths, other rounding.

    :param q: ``(B, T, d)`` context queries
    :param valid: ``(B, T, N)`` the areas still valid before each step
    :return: ``(B, T, N)`` clipped logits
    """
    c, (bsz, steps, d), h = enc.cache[dec.name], q.shape, dec.cfg.n_attention_heads
    qh = q.view(bsz, steps, h, d // h).transpose(1, 2)  # (B, h, T, d/h)
    scores = qh @ c["glimpse_k"].transpose(-1, -2)  # (B, h, T, N); keys carry 1/sqrt(d/h)
    attn = th.softmax(masked(valid[:, None], scores), dim=-1)
    glimpse = (attn @ c["glimpse_v"]).transpose(1, 2).reshape(bsz, steps, d)  # (B, T, d)
    return dec.cfg.tanh_clip * th.tanh(glimpse @ c["logit_k"].transpose(-1, -2))


def episode_log_probs(
    policy: RouteFormerPolicy,
    encoding: Encoding,
    state: DecodeState,
    actions: th.Tensor,
    live: th.Tensor,
    first_areas: th.Tensor | None = None,
) -> th.Tensor:
    """Joint log-probability of every step of given episodes, all steps at once (gradients flow
    into ``encoding`` when grad is enabled). Needs :func:`batched_log_probs_apply`.

    :param policy: the policy whose decoders score the actions
    :param encoding: the episodes' encoding
    :param state: the initial state ``(B, ...)``
    :param actions: ``(B, T, 3)`` long, valid actions (e.g. sampled by the policy)
    :param live: ``(B, T)`` the real steps
    :param first_areas: ``(B,)`` the forced first area of each row (its step-0 area probability is 1)
    :return: ``(B, T)``, 0 where not ``live``
    """
    enc, rows = encoding, encoding.rows
    states = step_states(enc, state, actions, live)
    valid = choosable = states.area_valid
    if first_areas is not None:  # only the forced area at step 0, as the sequential loop's first-step mask
        forced = th.zeros_like(valid[:, 0]).scatter_(1, first_areas.long().view(-1, 1), True)
        choosable = th.cat([(valid[:, 0] & forced)[:, None], valid[:, 1:]], dim=1)
    j, k, z = required_choices(actions)
    total = None
    for name, a in (("area", j), ("start", k), ("pattern", z)):
        if enc.fixed.get(name, False):  # a single valid choice: log-probability 0, not evaluated
            continue
        dec = policy.decoders[name]
        if name == "area":
            mask = choosable
            logits = _area_logits(dec, enc, dec.query(enc, states), valid)
        elif name == "start":
            mask = gather_rows(enc.mission.corner_mask, j, rows)
            logits = dec.logits_for_query(enc, dec.query(enc, states, j), j, mask)
        else:
            mask = gather_rows2(enc.mission.pattern_mask, j, k, rows)
            logits = gather_rows2(enc.cache[name]["logits"], j, k, rows)
        picked = th.log_softmax(masked(mask, logits), dim=-1).gather(-1, a[..., None])[..., 0]
        total = picked if total is None else total + picked
    if total is None:
        total = th.zeros(live.shape, device=live.device)
    return th.where(live, total, th.zeros((), dtype=total.dtype, device=total.device))
