"""Statistics behind REINFORCE baselines: the greedy-rollout replacement test and the exponential mean."""

from __future__ import annotations

import numpy as np
from scipy import stats


def rollout_should_replace(
    candidate_costs: np.ndarray, baseline_costs: np.ndarray, alpha: float = 0.05
) -> bool:
    """Kool et al.'s rule: replace the frozen baseline when the candidate is significantly better.

    A paired one-sided t-test on the same evaluation missions: the candidate must have a lower
    mean cost and ``p < alpha`` for the hypothesis "candidate mean cost < baseline mean cost".

    :param candidate_costs: ``(B,)`` greedy costs of the current policy
    :param baseline_costs: ``(B,)`` greedy costs of the baseline policy on the same missions
    :param alpha: significance level
    """
    cand = np.asarray(candidate_costs, dtype=np.float64)
    base = np.asarray(baseline_costs, dtype=np.float64)
    if cand.shape != base.shape or cand.ndim != 1:
        raise ValueError(f"candidate {cand.shape} and baseline {base.shape} costs must be equal 1-D shapes")
    if cand.size < 2:
        raise ValueError("the t-test needs at least 2 paired evaluation costs")
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha must lie in (0, 1), got {alpha}")
    diff = cand - base
    if not diff.mean() < 0.0:
        return False
    if np.all(diff == diff[0]):  # zero variance: a constant improvement is significant
        return True
    p_value = stats.ttest_rel(cand, base, alternative="less").pvalue
    return bool(p_value < alpha)


class ExponentialMean:
    """Exponential moving average of batch mean costs, ``b ← β b + (1 − β) mean(costs)``.

    :param beta: decay ``β``; the first update sets ``b`` to the batch mean
    """

    def __init__(self, beta: float = 0.8) -> None:
        if not 0.0 <= beta < 1.0:
            raise ValueError(f"beta must lie in [0, 1), got {beta}")
        self.beta = beta
        self.value: float | None = None

    def update(self, costs: np.ndarray) -> float:
        mean = float(np.mean(costs))
        self.value = mean if self.value is None else self.beta * self.value + (1.0 - self.beta) * mean
        return self.value
