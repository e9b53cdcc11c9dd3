"""Training algorithms built on Stable-Baselines3."""

from rf_sb3.algos.reinforce import REINFORCE

__all__ = ["REINFORCE"]
