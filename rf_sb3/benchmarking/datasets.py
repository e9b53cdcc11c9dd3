"""The fixed evaluation sets: regenerated bit for bit from (regime, n, count, seed), never committed.

The same table is in ``docs/results.md``; ``rf-sb3 data eval`` writes these files.
"""

from __future__ import annotations

from dataclasses import dataclass

import envs
from envs import Mission


@dataclass(frozen=True)
class EvalSet:
    """One fixed evaluation set.

    :param name: file stem (``<name>.npz``)
    :param regime: generator regime
    :param n: areas per mission
    :param count: missions
    :param seed: generator seed
    """

    name: str
    regime: str
    n: int
    count: int
    seed: int

    def missions(self, count: int | None = None) -> list[Mission]:
        """The set's missions (the first ``count`` of them if given: a prefix of the full set)."""
        full = envs.make_missions(self.regime, self.n, self.count, seed=self.seed)
        return full if count is None else full[:count]


#: the issue's evaluation sets (seeds 3000 + index, distinct from any training seed)
EVAL_SETS: tuple[EvalSet, ...] = (
    EvalSet("paper_n10", "paper", 10, 1280, 3010),
    EvalSet("paper_n15", "paper", 15, 1280, 3015),
    EvalSet("paper_n20", "paper", 20, 1280, 3020),
    EvalSet("paper_n30", "paper", 30, 256, 3030),
    EvalSet("paper_n40", "paper", 40, 256, 3040),
    EvalSet("paper_n50", "paper", 50, 256, 3050),
    EvalSet("large_n10", "large", 10, 1280, 3110),
    EvalSet("large_n20", "large", 20, 1280, 3120),
    EvalSet("dense_n10", "dense", 10, 1280, 3210),
    EvalSet("dense_n20", "dense", 20, 1280, 3220),
    EvalSet("polygons_n20", "polygons", 20, 1280, 3320),
)


def eval_set(name: str) -> EvalSet:
    """Look up an evaluation set by name.

    :raises ValueError: naming the unknown set and the known ones
    """
    for s in EVAL_SETS:
        if s.name == name:
            return s
    raise ValueError(f"unknown evaluation set {name!r}; known: {[s.name for s in EVAL_SETS]}")
