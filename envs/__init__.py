"""Coverage-routing missions, geometry, decision heads and environments (no dependency on ``rf_sb3``)."""

from __future__ import annotations

import importlib
from typing import Any

import gymnasium

from envs.config import normalizable_keys
from envs.costs import (
    COST_MODELS,
    CostModel,
    mode_cost_tensor,
    mode_costs,
    mode_geometry,
    register_cost_model,
    valid_modes,
)
from envs.generators import REGIMES, make_corners, make_missions
from envs.geometry import N_PATTERNS, PATTERN_NAMES, mode_points
from envs.mission import Mission, load_missions, save_missions
from envs.plan import Plan, make_plan, plan_cost, plans_waypoints
from envs.waypoints import coverage_waypoints

ENV_ID = "RouteFormer/CoverageRouting-v0"

_LAZY = {
    "CoverageRoutingEnv": "envs.coverage_env",
    "CoverageRoutingVecEnv": "envs.vec_env",
    "CoverageRoutingAEC": "envs.aec_env",
    "HEADS": "envs.heads",
    "register_head": "envs.heads",
    "head_position": "envs.heads",
    "head_kind": "envs.heads",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'envs' has no attribute {name!r}")


#: the registered id's defaults: an invalid action costs ``invalid_penalty``, changes nothing and is
#: counted in ``info`` (instead of raising), so that every SB3 algorithm -- PPO, A2C, DQN without
#: masks, ``check_env`` -- runs on ``gym.make(ENV_ID)`` as it is; MaskablePPO masks exactly either
#: way (``action_masks()``). ``CoverageRoutingEnv(...)`` itself keeps ``invalid_action="raise"``.
REGISTERED_KWARGS: dict[str, Any] = {"invalid_action": "penalize"}

if ENV_ID not in gymnasium.registry:
    gymnasium.register(
        id=ENV_ID, entry_point="envs.coverage_env:CoverageRoutingEnv", kwargs=dict(REGISTERED_KWARGS)
    )

__all__ = [
    "COST_MODELS",
    "ENV_ID",
    "HEADS",
    "N_PATTERNS",
    "PATTERN_NAMES",
    "REGIMES",
    "REGISTERED_KWARGS",
    "CostModel",
    "CoverageRoutingAEC",
    "CoverageRoutingEnv",
    "CoverageRoutingVecEnv",
    "Mission",
    "Plan",
    "coverage_waypoints",
    "head_kind",
    "head_position",
    "load_missions",
    "make_corners",
    "make_missions",
    "make_plan",
    "mode_cost_tensor",
    "mode_costs",
    "mode_geometry",
    "mode_points",
    "normalizable_keys",
    "plan_cost",
    "plans_waypoints",
    "register_cost_model",
    "register_head",
    "save_missions",
    "valid_modes",
]
