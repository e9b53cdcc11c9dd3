"""Solved heads on the torch side: the mode DP decides the ``start``/``pattern`` heads of decoded episodes.

With the env's ``solved_heads`` (``envs.config.EnvConfig``), a solved head's mask allows only the
placeholder action 0 while the policy decodes (so its log-probability and entropy are 0 and only
the learned heads enter them), and at the end the exact mode DP (:func:`envs.mode_dp.visits_mode_dp`,
the kernel the env and the solvers use) picks the best modes for each decoded order. The episode's
cost is that plan's cost, as in the env (whose last reward pays it).

The DP reads the observation's geometry (float32, as the policy sees it) in float64, and lets a
solved head take every value at a real area (the registered ``start`` and ``pattern`` heads mask
nothing else); a learned or fixed ``start``/``pattern`` keeps the value decoded at each visit.

Shapes: ``B`` episodes, ``T`` steps, ``H`` heads, ``N`` areas, ``K`` corners, ``P`` patterns.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch as th

from envs.costs import PENALTY_KEY, get_cost_model
from envs.heads import head_position
from envs.solved import solve_orders
from rf_sb3.policy.rollout import tour_cost
from rf_sb3.policy.state import MissionTensors


def _numpy(x: th.Tensor) -> np.ndarray:
    return x.detach().to("cpu", th.float64).numpy()


def placeholder_actions(actions: th.Tensor, solved_heads: Sequence[str]) -> th.Tensor:
    """``actions`` with the solved heads' columns set to the placeholder 0 (what the policy decodes).

    Teacher forcing with solved heads forces the order (and the learned heads) only.

    :param actions: ``(B, T, H)`` long
    :param solved_heads: the solved head names
    :return: a copy ``(B, T, H)`` (``actions`` itself when nothing is solved)
    """
    if not solved_heads:
        return actions
    out = actions.clone()
    for name in solved_heads:
        out[..., head_position(name)] = 0
    return out


def solve_modes(
    mission: MissionTensors,
    actions: th.Tensor,
    live: th.Tensor,
    cost_model: str,
    solved_heads: Sequence[str],
) -> tuple[th.Tensor, th.Tensor]:
    """The mode DP's choice for the solved heads of decoded episodes, and the plans' costs.

    :param mission: the missions' tensors (the observation's geometry)
    :param actions: ``(B, T, H)`` long decoded actions (solved heads: placeholder 0)
    :param live: ``(B, T)`` bool, the real steps (a prefix of each row)
    :param cost_model: the episode's cost model (``envs.costs``)
    :param solved_heads: the solved head names (``"start"``, ``"pattern"`` or both)
    :return: ``costs (B,)`` (:func:`~rf_sb3.policy.rollout.tour_cost` of the solved plans) and
        the actions ``(B, T, H)`` with the solved heads' columns set to the DP's values (0 after
        each row's last step)
    """
    model = get_cost_model(cost_model)
    n_max, k, p = mission.exits.shape[1:4]
    a_pos, k_pos, z_pos = (head_position(h) for h in ("area", "start", "pattern"))
    act = actions.detach().cpu().numpy().astype(np.int64)
    real = live.detach().cpu().numpy().astype(bool)
    if model.points:  # as the env: every mode enters at the center (the observation's exits are centers)
        entries = np.broadcast_to(_numpy(mission.centers)[:, :, None, :], (real.shape[0], n_max, k, 2))
    else:
        entries = _numpy(mission.corners)
    per_mode = model.mode_cost(mission.lengths, mission.extra.get(PENALTY_KEY))
    allowed = np.broadcast_to(_numpy(mission.area_mask)[:, :, None, None] > 0, (real.shape[0], n_max, k, p))
    corner, pattern = solve_orders(
        entries,
        _numpy(mission.exits),
        None if per_mode is None else _numpy(per_mode),
        allowed,
        act[..., a_pos],
        real,
        start=None if "start" in solved_heads else act[..., k_pos],
        pattern=None if "pattern" in solved_heads else act[..., z_pos],
    )
    if "start" in solved_heads:
        act[..., k_pos] = corner
    if "pattern" in solved_heads:
        act[..., z_pos] = pattern
    solved = th.as_tensor(act, device=actions.device)
    return tour_cost(mission, solved, live, cost_model), solved
