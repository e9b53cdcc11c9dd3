"""Shared pieces of the policy and REINFORCE benchmarks: greedy evaluation and their docs sections.

Only the ``### <title>`` subsection a script owns, inside its ``## <section>`` of
``docs/benchmarks.md`` (``## Policy`` or ``## REINFORCE``), is written; everything else in the
file is left as it is.
"""

from __future__ import annotations

import platform
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import torch as th

from envs import Mission
from rf_sb3.benchmarking.docs_section import write_subsection as write_markdown_subsection
from rf_sb3.policy import EpisodePlayer, RouteFormerPolicy

DOCS = Path(__file__).resolve().parents[1] / "docs" / "benchmarks.md"
SECTION = "## Policy"


def best_cpu_seconds(fn: Callable[[], object], repeats: int) -> float:
    """The smallest process CPU time of ``repeats`` calls of ``fn``, after one untimed warm-up call."""
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.process_time()
        fn()
        times.append(time.process_time() - t0)
    return min(times)


def machine() -> str:
    """One line describing where a benchmark ran."""
    return f"{platform.processor() or platform.machine()}, torch {th.__version__}, {th.get_num_threads()} threads"


def greedy_costs(
    policy: RouteFormerPolicy, missions: Sequence[Mission], cost_model: str = "transit", batch: int = 256
) -> np.ndarray:
    """Greedy plan cost of every mission (the :class:`EpisodePlayer`, in batches of ``batch``).

    :return: ``(len(missions),)`` float64
    """
    return EpisodePlayer(policy, cost_model=cost_model, batch_size=batch).greedy_costs(missions)


def random_valid_costs(missions: Sequence[Mission], seed: int = 0, cost_model: str = "transit") -> np.ndarray:
    """Cost of a uniformly random valid plan (random order, corners and patterns) per mission."""
    from envs import make_plan

    rng = np.random.default_rng(seed)
    out = []
    for m in missions:
        n = m.n_areas
        plan = make_plan(
            m, rng.permutation(n), rng.integers(0, m.n_corners, n), rng.integers(0, 3, n), cost_model
        )
        out.append(plan.cost)
    return np.asarray(out)


def write_subsection(title: str, body: str, section: str = SECTION) -> None:
    """Replace (or add) ``### title`` inside ``section`` (default ``## Policy``) of ``docs/benchmarks.md``."""
    write_markdown_subsection(DOCS, title, body, section)


def write_report(text: str, out: Path, title: str, section: str, docs: bool = True) -> None:
    """Write a benchmark's report ``text`` to ``out``, print it and, if ``docs``, put it in
    ``docs/benchmarks.md`` as ``### title`` under ``section`` (:func:`write_subsection`)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    print(text)
    if docs:
        write_subsection(title, text, section=section)
