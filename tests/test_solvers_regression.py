"""Solver plans on seeded missions, bit for bit as recorded before the solvers were reorganised.

``tests/data/solver_regression.json`` holds the order, corners, patterns and cost every listed
solver returned on three seeded missions (polygons and three cost models included), recorded from
the code before its kernels were split by solver; a change of any solver's search shows up here.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import envs
from rf_sb3.solvers import solve

RECORDS = json.loads((Path(__file__).parent / "data" / "solver_regression.json").read_text())
#: options of the recording (the default rounds of local_search would make the test slow at n = 20)
OPTIONS = {"local_search": {"restarts": 20}}


@pytest.mark.parametrize(
    "record", RECORDS, ids=lambda r: f"{r['regime']}{r['n']}-{r['cost_model']}-{r['method']}"
)
def test_plan_is_the_recorded_one(record: dict) -> None:
    mission = envs.make_missions(record["regime"], record["n"], 1, seed=record["seed"])[0]
    method = record["method"]
    plan = solve(mission, method, cost_model=record["cost_model"], **OPTIONS.get(method, {}))
    assert plan.order.tolist() == record["order"]
    assert plan.corners.tolist() == record["corners"]
    assert plan.patterns.tolist() == record["patterns"]
    assert plan.cost == record["cost"]
