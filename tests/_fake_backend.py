"""A stand-in for a learned planner (``rf_sb3.policy_backend.PolicyBackend``) without a policy.

Its checks are :class:`~rf_sb3.policy_backend.SB3PolicyBackend`'s own (they read only the sizes,
``batch_size`` and ``model``); its rollouts are fixed rules: greedy = areas by the x of their
center, corner 0, pattern 0; sampled = random decisions from its seed.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from envs import Mission
from rf_sb3.policy_backend import Decisions, SB3PolicyBackend


class FakeBackend:
    """A policy stand-in that records its calls.

    :param max_areas: the cap (``None``: any size)
    :param n_corners: corners per area it reads
    :param seed: seed of the sampled rollouts
    :param model: what the memory check reads the encoder from (``None``: the defaults)
    :param batch_size: rollouts decoded together (the memory check counts one batch)
    """

    solved_heads: tuple[str, ...] = ()
    trained_areas = 1
    check_fits = SB3PolicyBackend.check_fits
    check_memory = SB3PolicyBackend.check_memory
    padded_areas = SB3PolicyBackend.padded_areas

    def __init__(
        self,
        max_areas: int | None = 30,
        n_corners: int = 4,
        seed: int = 0,
        model: Any = None,
        batch_size: int = 1024,
    ) -> None:
        self.max_areas, self.n_corners = max_areas, n_corners
        self.model, self.batch_size = model, batch_size
        self.calls: list[tuple[int, bool]] = []
        self.seen: list[Mission] = []
        self.rng = np.random.default_rng(seed)

    def rollout(self, missions: Sequence[Mission], deterministic: bool) -> list[Decisions]:
        self.calls.append((len(missions), deterministic))
        self.seen.extend(missions)
        out = []
        for m in missions:
            n = m.n_areas
            if deterministic:
                order = np.argsort(m.centers[:, 0], kind="stable")
                out.append(Decisions(order, np.zeros(n, np.int64), np.zeros(n, np.int64)))
            else:
                out.append(
                    Decisions(self.rng.permutation(n), self.rng.integers(0, 4, n), self.rng.integers(0, 3, n))
                )
        return out

    def rollout_multistart(self, missions: Sequence[Mission], n_starts: int) -> list[list[Decisions]]:
        """The greedy rollout, then the same rule from each forced first area of the real backend."""
        out = []
        for m, d in zip(missions, self.rollout(missions, deterministic=True)):
            k = min(n_starts, m.n_areas)
            group = [d]
            for j in range(1, k):
                first = int(d.order[(j * m.n_areas) // k])
                order = np.r_[first, d.order[d.order != first]]
                group.append(Decisions(order, d.corners, d.patterns))
            out.append(group)
        return out

    def forced_orders(self, missions: Sequence[Mission], n_forced: int) -> list[np.ndarray]:
        """The free areas in index order."""
        return [np.arange(n_forced, m.n_areas, dtype=np.int64) for m in missions]

    def next_areas(self, missions: Sequence[Mission], n_forced: int) -> np.ndarray:
        """The first free area of :meth:`forced_orders`."""
        return np.full(len(missions), n_forced, dtype=np.int64)
