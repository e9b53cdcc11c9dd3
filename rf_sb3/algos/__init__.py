"""Training algorithms built on Stable-Baselines3."""

from rf_sb3.algos.imitation import Imitation
from rf_sb3.algos.reinforce import REINFORCE
from rf_sb3.algos.route_algorithm import RouteFormerAlgorithm
from rf_sb3.algos.warm_start import init_policy_from

__all__ = ["REINFORCE", "Imitation", "RouteFormerAlgorithm", "init_policy_from"]
