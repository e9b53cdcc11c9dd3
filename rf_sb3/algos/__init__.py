"""Training algorithms built on Stable-Baselines3."""

from rf_sb3.algos.imitation import Imitation
from rf_sb3.algos.reinforce import REINFORCE
from rf_sb3.algos.warm_start import init_policy_from

__all__ = ["REINFORCE", "Imitation", "init_policy_from"]
