"""A decoded batch of episodes (:class:`Rollout`, played by :mod:`rf_sb3.policy.player`) and its tour cost in torch."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch as th

from envs.costs import PENALTY_KEY, get_cost_model
from envs.heads import required_choices
from rf_sb3.policy.state import Encoding, MissionTensors


@dataclass
class Rollout:
    """A decoded batch of episodes.

    :param actions: ``(B, T, H)`` long, the action of every step (``T`` = steps until every
        mission in the batch is finished; a finished mission's later steps hold zeros)
    :param step_log_probs: ``(B, T)`` joint log-probability of each step's action (0 when finished)
    :param live: ``(B, T)`` bool, the step was a real decision
    :param entropy: ``(B, T)`` per-step joint entropy (0 when finished), or ``None``
    :param encoding: the encoding that was decoded
    :param costs: ``(B,)`` closed-tour cost of each episode (set by the
        :class:`~rf_sb3.policy.player.EpisodePlayer`, which knows the cost model), or ``None``
    :param solved_actions: ``(B, T, H)`` with solved heads (``rf_sb3.policy.solved``): ``actions``
        with the solved heads' placeholder 0 replaced by the mode DP's values (the plan that
        ``costs`` prices); ``None`` without solved heads (the plan is ``actions``)
    """

    actions: th.Tensor
    step_log_probs: th.Tensor
    live: th.Tensor
    entropy: th.Tensor | None
    encoding: Encoding
    costs: th.Tensor | None = None
    solved_actions: th.Tensor | None = None

    @property
    def plan_actions(self) -> th.Tensor:
        """``(B, T, H)`` the plans' decisions: :attr:`solved_actions` when heads are solved, else :attr:`actions`."""
        return self.actions if self.solved_actions is None else self.solved_actions

    @property
    def log_prob(self) -> th.Tensor:
        """``(B,)`` log-probability of each whole plan: the sum of its steps' joint log-probabilities."""
        return self.step_log_probs.sum(dim=1)

    @property
    def n_steps(self) -> th.Tensor:
        """``(B,)`` long, decisions of each episode (its mission's number of areas)."""
        return self.live.sum(dim=1)

    def decisions(self, row: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(order, corners, patterns)`` of one row as ``int64`` arrays of its mission's length."""
        n = int(self.live[row].sum())
        a = self.plan_actions[row, :n].cpu().numpy().astype(np.int64)
        return tuple(c.copy() for c in required_choices(a))  # type: ignore[return-value]


def tour_cost(
    mission: MissionTensors, actions: th.Tensor, live: th.Tensor, cost_model: str = "transit"
) -> th.Tensor:
    """Closed-tour cost of decoded plans, computed from the observation's geometry.

    The definition of ``envs.costs`` (as ``envs.plan_cost``): legs from each exit to the next
    entry, the last leg back to the first entry, plus the cost model's per-mode cost (its
    :meth:`~envs.costs.CostModel.mode_cost` of the observation's ``lengths`` and, for a model with
    a penalty, its ``mode_penalty`` key); areas as points (``"tsp"``) enter and leave at the center.

    :param mission: static tensors of the missions
    :param actions: ``(B, T, 3)`` long ``(area, corner, pattern)`` per step
    :param live: ``(B, T)`` bool, real steps (a prefix of each row)
    :param cost_model: a registered cost model: ``"transit"``, ``"mission"``, ``"tsp"``, ...
    :return: ``(B,)``
    """
    model = get_cost_model(cost_model)
    bsz, steps = live.shape
    b = th.arange(bsz, device=actions.device)[:, None]
    j, k, z = required_choices(actions)
    if model.points:
        entry = exit_point = mission.centers[b, j]
    else:
        entry, exit_point = mission.corners[b, j, k], mission.exits[b, j, k, z]
    n = live.sum(dim=1, keepdim=True)
    t = th.arange(steps, device=actions.device)[None]
    nxt = th.where(t + 1 < n, t + 1, th.zeros_like(t))
    legs = (entry[b, nxt] - exit_point).norm(dim=-1) * live
    cost = legs.sum(dim=1)
    per_mode = model.mode_cost(mission.lengths, mission.extra.get(PENALTY_KEY))
    if per_mode is not None:
        cost = cost + (per_mode[b, j, k, z] * live).sum(dim=1)
    return cost
