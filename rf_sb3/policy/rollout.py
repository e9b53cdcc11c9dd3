"""Whole-episode decoding on one encoding (REINFORCE, greedy inference) and the tour cost in torch."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch as th

from rf_sb3.policy.state import DecodeState, Encoding, MissionTensors

if TYPE_CHECKING:
    from rf_sb3.policy.routeformer_policy import RouteFormerPolicy


@dataclass
class Rollout:
    """A decoded batch of episodes.

    :param actions: ``(B, T, H)`` long, the action of every step (``T`` = steps until every
        mission in the batch is finished; a finished mission's later steps hold zeros)
    :param step_log_probs: ``(B, T)`` joint log-probability of each step's action (0 when finished)
    :param live: ``(B, T)`` bool, the step was a real decision
    :param entropy: ``(B, T)`` per-step joint entropy (0 when finished), or ``None``
    :param encoding: the encoding that was decoded
    """

    actions: th.Tensor
    step_log_probs: th.Tensor
    live: th.Tensor
    entropy: th.Tensor | None
    encoding: Encoding

    @property
    def log_prob(self) -> th.Tensor:
        """``(B,)`` log-probability of each whole plan: the sum of its steps' joint log-probabilities."""
        return self.step_log_probs.sum(dim=1)


def decode_episode(
    policy: RouteFormerPolicy,
    encoding: Encoding,
    state: DecodeState,
    deterministic: bool = False,
    actions: th.Tensor | None = None,
    with_entropy: bool = False,
) -> Rollout:
    """Decode from ``state`` until every mission is finished, reusing ``encoding`` at every step.

    :param policy: the policy whose decoders are used
    :param encoding: :meth:`RouteFormerPolicy.encode` of the missions
    :param state: the start state (usually :meth:`DecodeState.from_obs` of the reset observation)
    :param deterministic: greedy (each head's argmax given the earlier heads) instead of sampling
    :param actions: ``(B, T, H)`` teacher-forced actions (e.g. a stored episode): their
        log-probabilities are computed instead of choosing actions
    :param with_entropy: also compute each step's exact joint entropy
    """
    steps, lps, lives, ents = [], [], [], []
    t = 0
    while True:
        live = ~state.done
        if not bool(live.any()) or (actions is not None and t >= actions.shape[1]):
            break
        dist = policy.decode_step(encoding, state, allow_empty=True)
        if actions is None:
            a = dist.get_actions(deterministic=deterministic)
            lp = dist.log_prob(a)
        else:
            a = actions[:, t].long()
            lp = dist.log_prob(a)
        zero = th.zeros((), dtype=lp.dtype, device=lp.device)
        lps.append(th.where(live, lp, zero))
        if with_entropy:
            ents.append(th.where(live, dist.entropy(), zero))
        a = th.where(live[:, None], a, th.zeros_like(a))
        steps.append(a)
        lives.append(live)
        state = state.advance(encoding.mission, a, check=actions is not None)
        t += 1
    if actions is not None and bool((~state.done).any()):
        raise ValueError(f"teacher-forced actions end after {t} steps but some missions are not finished")
    return Rollout(
        actions=th.stack(steps, dim=1),
        step_log_probs=th.stack(lps, dim=1),
        live=th.stack(lives, dim=1),
        entropy=th.stack(ents, dim=1) if with_entropy else None,
        encoding=encoding,
    )


def tour_cost(
    mission: MissionTensors, actions: th.Tensor, live: th.Tensor, cost_model: str = "transit"
) -> th.Tensor:
    """Closed-tour cost of decoded plans, computed from the observation's geometry.

    Same definition as ``envs.plan_cost``: legs from each exit to the next entry, the last leg back
    to the first entry; ``"mission"`` adds the coverage lengths; ``"tsp"`` treats areas as points.

    :param mission: static tensors of the missions
    :param actions: ``(B, T, 3)`` long ``(area, corner, pattern)`` per step
    :param live: ``(B, T)`` bool, real steps (a prefix of each row)
    :param cost_model: ``"transit"``, ``"mission"`` or ``"tsp"``
    :return: ``(B,)``
    """
    if cost_model not in ("transit", "mission", "tsp"):
        raise ValueError(f"unknown cost_model {cost_model!r}; choose 'transit', 'mission' or 'tsp'")
    bsz, steps = live.shape
    b = th.arange(bsz, device=actions.device)[:, None]
    j, k, z = actions[..., 0], actions[..., 1], actions[..., 2]
    if cost_model == "tsp":
        entry = exit_point = mission.centers[b, j]
    else:
        entry, exit_point = mission.corners[b, j, k], mission.exits[b, j, k, z]
    n = live.sum(dim=1, keepdim=True)
    t = th.arange(steps, device=actions.device)[None]
    nxt = th.where(t + 1 < n, t + 1, th.zeros_like(t))
    legs = (entry[b, nxt] - exit_point).norm(dim=-1) * live
    cost = legs.sum(dim=1)
    if cost_model == "mission":
        cost = cost + (mission.lengths[b, j, k, z] * live).sum(dim=1)
    return cost
