"""``benchmarks/planner_labels.py``: a model's own best plans as imitation labels, rotated to start
where its greedy rollout starts, readable by ``Imitation``'s label files; ``--merge`` concatenates."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from envs import make_plan
from rf_sb3 import Planner
from rf_sb3.algos.label_file import load_labels

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import planner_labels as pl

SMALL = ["--model", "paper", "--n", "6", "--chunk-size", "4", "--starts", "2"]


def test_labels_are_the_models_best_plans_started_at_its_greedy_first_area(tmp_path: Path) -> None:
    out = tmp_path / "a.npz"
    assert pl.main([*SMALL, "--chunks", "2", "--out", str(out)]) == 0
    labels, sweep, cost_model = load_labels(out)
    assert len(labels) == 8 and cost_model == "transit"
    planner = Planner.load("paper")
    missions = labels.missions(sweep)
    greedy = planner.plan(missions)
    best = planner.plan(missions, decode="symmetry", starts=2, refine="mode_dp")
    for i, (m, g, b) in enumerate(zip(missions, greedy, best)):
        assert labels.order[i, 0] == g.order[0]
        plan = make_plan(m, labels.order[i], labels.entry[i], labels.patterns[i], cost_model)
        assert plan.cost == pytest.approx(b.cost, rel=1e-9) == labels.costs[i]  # a rotation of the best
        assert plan.cost <= g.cost + 1e-12
    # chunk c is a pure function of (seed, c): a run from chunk 1 repeats the second half
    again = tmp_path / "b.npz"
    assert pl.main([*SMALL, "--chunks", "1", "--first-chunk", "1", "--out", str(again)]) == 0
    assert np.array_equal(load_labels(again)[0].corners, labels.corners[4:])
    merged = tmp_path / "m.npz"
    assert pl.main(["--merge", str(merged), str(out), str(again)]) == 0
    assert np.array_equal(load_labels(merged)[0].order, np.concatenate([labels.order, labels.order[4:]]))
