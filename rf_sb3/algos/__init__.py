"""Training algorithms built on Stable-Baselines3."""

from rf_sb3.algos.imitation import Imitation, init_policy_from
from rf_sb3.algos.reinforce import REINFORCE

__all__ = ["REINFORCE", "Imitation", "init_policy_from"]
