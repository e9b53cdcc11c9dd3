"""Shared pieces of the policy and REINFORCE benchmarks: greedy evaluation and their docs sections.

Only the ``### <title>`` subsection a script owns, inside its ``## <section>`` of
``docs/benchmarks.md`` (``## Policy`` or ``## REINFORCE``), is written; everything else in the
file is left as it is.
"""

from __future__ import annotations

import platform
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch as th

from envs import Mission
from rf_sb3.io.atomic import atomic_path
from rf_sb3.policy import EpisodePlayer, RouteFormerPolicy

DOCS = Path(__file__).resolve().parents[1] / "docs" / "benchmarks.md"
SECTION = "## Policy"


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
    text = DOCS.read_text() if DOCS.exists() else "# Benchmarks\n"
    block = f"### {title}\n\n{body.strip()}\n"
    sec = re.search(rf"^{re.escape(section)}\s*$", text, flags=re.M)
    if sec is None:
        text = text.rstrip("\n") + f"\n\n{section}\n\n{block}"
    else:
        nxt = re.search(r"^## ", text[sec.end() :], flags=re.M)
        end = sec.end() + nxt.start() if nxt else len(text)
        section = text[sec.end() : end]
        sub = re.search(rf"^### {re.escape(title)}\s*$", section, flags=re.M)
        if sub is None:
            section = section.rstrip("\n") + f"\n\n{block}"
        else:
            after = re.search(r"^###? ", section[sub.end() :], flags=re.M)
            stop = sub.end() + after.start() if after else len(section)
            section = section[: sub.start()] + block + ("\n" if after else "") + section[stop:]
        text = text[: sec.end()] + section.rstrip("\n") + ("\n\n" + text[end:] if nxt else "\n")
    with atomic_path(DOCS) as tmp:
        tmp.write_text(text)
