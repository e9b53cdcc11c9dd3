"""rf-sb3: RouteFormer, a learned coverage-mission planner for Stable-Baselines3.

Heavy pieces (torch policy, algorithms, solvers) are imported lazily, so ``import rf_sb3`` stays
cheap and the env package works without torch.
"""

from __future__ import annotations

import importlib
from typing import Any

from envs import Mission, Plan, make_missions, make_plan, plan_cost

__version__ = "0.1.0"

_LAZY = {
    "RouteFormerPolicy": "rf_sb3.policy.routeformer_policy",
    "REINFORCE": "rf_sb3.algos.reinforce",
    "Imitation": "rf_sb3.algos.imitation",
    "Planner": "rf_sb3.planner",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'rf_sb3' has no attribute {name!r}")


__all__ = [
    "REINFORCE",
    "Imitation",
    "Mission",
    "Plan",
    "Planner",
    "RouteFormerPolicy",
    "make_missions",
    "make_plan",
    "plan_cost",
]
