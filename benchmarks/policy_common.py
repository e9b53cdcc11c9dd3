"""Shared pieces of the policy benchmarks: greedy evaluation and the ``## Policy`` section of the docs.

Only the ``## Policy`` section of ``docs/benchmarks.md`` is written, and within it only the
``### <title>`` subsection a script owns; everything else in the file is left as it is.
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
from rf_sb3.policy import RouteFormerPolicy, reset_observation, to_tensors, tour_cost

DOCS = Path(__file__).resolve().parents[1] / "docs" / "benchmarks.md"
SECTION = "## Policy"


def machine() -> str:
    """One line describing where a benchmark ran."""
    return f"{platform.processor() or platform.machine()}, torch {th.__version__}, {th.get_num_threads()} threads"


def greedy_costs(
    policy: RouteFormerPolicy, missions: Sequence[Mission], cost_model: str = "transit", batch: int = 256
) -> np.ndarray:
    """Greedy plan cost of every mission (encode once, decode on the encoding), in batches.

    :return: ``(len(missions),)`` float64
    """
    policy.set_training_mode(False)
    n = max(m.n_areas for m in missions)
    out = []
    with th.no_grad():
        for s in range(0, len(missions), batch):
            obs = to_tensors(reset_observation(missions[s : s + batch], max_areas=n, cost_model=cost_model))
            r = policy.rollout(obs, deterministic=True)
            out.append(tour_cost(r.encoding.mission, r.actions, r.live, cost_model).double().numpy())
    return np.concatenate(out)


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


def write_subsection(title: str, body: str) -> None:
    """Replace (or add) ``### title`` inside the ``## Policy`` section of ``docs/benchmarks.md``."""
    text = DOCS.read_text() if DOCS.exists() else "# Benchmarks\n"
    block = f"### {title}\n\n{body.strip()}\n"
    sec = re.search(rf"^{re.escape(SECTION)}\s*$", text, flags=re.M)
    if sec is None:
        text = text.rstrip("\n") + f"\n\n{SECTION}\n\n{block}"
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
