"""``benchmarks/recipe_study.py``: recipe commands and checkpoint bookkeeping.

The training itself is ``rf-sb3 train`` (tested in ``tests/test_train_cli.py``); here the study's
own logic: what each stage runs and how CPU-minutes and missions accumulate over stages.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import recipe_study as rs


def test_second_stage_warm_starts_from_the_first_and_splits_the_budget(tmp_path: Path) -> None:
    recipe = rs.RECIPES["imitation_then_reinforce"]
    first = rs.train_command(recipe, 0, tmp_path, minutes=10.0, points=4, extra=["n_envs:4"], seed=3)
    second = rs.train_command(recipe, 1, tmp_path, minutes=10.0, points=4, extra=["n_envs:4"], seed=3)
    assert first[first.index("--algo") + 1] == "imitation"
    assert second[second.index("--algo") + 1] == "reinforce"
    assert float(first[first.index("--max-minutes") + 1]) == pytest.approx(5.0)
    assert float(second[second.index("--checkpoint-minutes") + 1]) == pytest.approx(2.5)
    init = [p for p in second if p.startswith("init_from:")]
    assert init == [f"init_from:{tmp_path / 'imitation_then_reinforce' / 'stage0' / 'final.zip'}"]
    assert "n_envs:4" in second and not any(p.startswith("init_from:") for p in first)


def _stage(
    out: Path, recipe: str, k: int, start: float, wall: float, cpu: float, ckpts: dict, final: int
) -> None:
    d = rs.stage_dir(out, recipe, k)
    (d / "checkpoints").mkdir(parents=True)
    manifest = {"start": start, "wall_s": wall, "cpu_s": cpu}
    (d / "manifest.json").write_text(json.dumps(manifest))
    (d / "train.log").write_text(f"saved model to final.zip after {final} env steps (time budget reached)\n")
    for name, (steps, at) in ckpts.items():
        path = d / "checkpoints" / f"{name}_{steps}_steps.zip"
        path.write_bytes(b"")
        os.utime(path, (start + at, start + at))
    (d / "final.zip").write_bytes(b"")
    os.utime(d / "final.zip", (start + wall, start + wall))


def test_checkpoints_accumulate_cpu_minutes_and_missions_over_stages(tmp_path: Path) -> None:
    recipe = rs.RECIPES["imitation_then_reinforce"]
    # stage 0: 120 s wall at half a core, checkpoints at 60 s and at the end (final = last checkpoint)
    _stage(
        tmp_path,
        recipe.name,
        0,
        1000.0,
        120.0,
        60.0,
        {"imitation": (2000, 60.0), "imitation_b": (4000, 120.0)},
        4000,
    )
    # stage 1: one checkpoint at 60 s; the final model (6000 steps) is a point of its own
    _stage(tmp_path, recipe.name, 1, 2000.0, 120.0, 120.0, {"reinforce": (2000, 60.0)}, 6000)
    rows = rs.checkpoints(tmp_path, recipe)
    assert [r["missions"] for r in rows] == [100, 200, 300, 500]
    # stage 0 at a CPU/wall ratio of 0.5; stage 1 starts after stage 0's 1 CPU-minute, at ratio 1
    assert [r["cpu_min"] for r in rows] == pytest.approx([0.5, 1.0, 2.0, 3.0])
    assert Path(rows[-1]["path"]).name == "final.zip" and rows[-1]["stage"] == 1


def test_unknown_recipe_is_rejected_by_name() -> None:
    with pytest.raises(argparse.ArgumentTypeError, match=r"unknown recipe\(s\) \['bogus'\]"):
        rs.recipe_list("imitation,bogus")


def test_pomo_recipes_count_distinct_missions(tmp_path: Path) -> None:
    """A POMO row's episodes are starts x symmetries of one drawn mission: counted once."""
    recipe = rs.RECIPES["pomo_aug8"]
    assert recipe.episodes_per_mission == 64 and rs.RECIPES["pomo"].episodes_per_mission == 8
    _stage(tmp_path, recipe.name, 0, 1000.0, 60.0, 60.0, {"reinforce": (128 * 20 * 10, 30.0)}, 128 * 20 * 20)
    assert [r["missions"] for r in rs.checkpoints(tmp_path, recipe)] == [20, 40]  # 2 missions per update


def test_evaluate_keeps_rows_written_by_another_evaluate_meanwhile(tmp_path: Path, monkeypatch) -> None:
    _stage(tmp_path, "pomo", 0, 1000.0, 60.0, 60.0, {}, 2000)
    path = tmp_path / "validation.json"
    old = {"val": 4, "seed": rs.VAL_SEED, "load": [1.0], "recipes": {"stale": [], "pomo": [{"old": 1}]}}
    path.write_text(json.dumps(old))
    gaps = {label: {"mean": 0.1, "max": 0.2, "ms": 1.0} for label in rs.DECODES}

    def plan_gaps(*_args):  # meanwhile another checkout's evaluate writes its recipe
        path.write_text(json.dumps({**old, "recipes": {**old["recipes"], "solved_heads": [{"x": 1}]}}))
        return gaps

    monkeypatch.setattr(rs, "plan_gaps", plan_gaps)
    monkeypatch.setattr(rs, "reference_costs", lambda missions, solver: None)
    monkeypatch.setattr("envs.make_missions", lambda *a, **k: [])
    rs.evaluate(
        rs.build_parser().parse_args(["evaluate", "--recipes", "pomo", "--val", "4", "--out", str(tmp_path)])
    )
    after = json.loads(path.read_text())
    assert after["recipes"]["solved_heads"] == [{"x": 1}] and after["recipes"]["stale"] == []
    assert [r["val"] for r in after["recipes"]["pomo"]] == [gaps]
    assert not list(tmp_path.glob("*.tmp"))
