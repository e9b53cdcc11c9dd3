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
from envs.mode_dp import visits_mode_dp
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
    bsz, steps = live.shape
    n_max, k, p = mission.exits.shape[1:4]
    m = k * p
    a_pos, k_pos, z_pos = (head_position(h) for h in ("area", "start", "pattern"))
    act = actions.detach().cpu().numpy().astype(np.int64)
    real = live.detach().cpu().numpy().astype(bool)
    sizes = real.sum(axis=1).astype(np.int64)
    order = np.where(real, act[..., a_pos], 0)
    if model.points:
        centers = _numpy(mission.centers)[:, :, None, :]
        entries = exits = np.ascontiguousarray(np.broadcast_to(centers, (bsz, n_max, m, 2)))
    else:
        entries = np.broadcast_to(_numpy(mission.corners)[:, :, :, None, :], (bsz, n_max, k, p, 2))
        entries = np.ascontiguousarray(entries).reshape(bsz, n_max, m, 2)
        exits = np.ascontiguousarray(_numpy(mission.exits)).reshape(bsz, n_max, m, 2)
    per_mode = model.mode_cost(mission.lengths, mission.extra.get(PENALTY_KEY))
    extra = np.zeros((bsz, n_max, m)) if per_mode is None else _numpy(per_mode).reshape(bsz, n_max, m)
    allowed = np.broadcast_to(_numpy(mission.area_mask)[:, :, None, None] > 0, (bsz, n_max, k, p)).copy()
    vr, vt = np.nonzero(real)
    for pos, name, size in ((k_pos, "start", k), (z_pos, "pattern", p)):
        if name in solved_heads:
            continue
        chosen = np.zeros((bsz, n_max, size), dtype=bool)
        chosen[vr, order[vr, vt], act[vr, vt, pos]] = True
        allowed &= chosen[:, :, :, None] if name == "start" else chosen[:, :, None, :]
    _, modes = visits_mode_dp(
        entries, exits, np.ascontiguousarray(extra), allowed.reshape(bsz, n_max, m), order, sizes
    )
    out = act.copy()
    if "start" in solved_heads:
        out[..., k_pos] = np.where(real, modes[:, :steps] // p, 0)
    if "pattern" in solved_heads:
        out[..., z_pos] = np.where(real, modes[:, :steps] % p, 0)
    solved = th.as_tensor(out, device=actions.device)
    return tour_cost(mission, solved, live, cost_model), solved
