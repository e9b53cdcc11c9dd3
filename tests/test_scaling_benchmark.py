"""``benchmarks/scaling.py`` on a tiny case: solver rows, RouteFormer rows from a model zip, table, plot."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
from _env_helpers import save_tiny_maskable_ppo

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import scaling


@pytest.fixture(scope="module")
def model_zip(tmp_path_factory) -> Path:
    from rf_sb3.models.registry import ModelInfo
    from rf_sb3.models.weights import export_checkpoint

    folder = tmp_path_factory.mktemp("model")
    checkpoint = save_tiny_maskable_ppo(folder / "tiny_ppo.zip", 20, 20)
    return export_checkpoint(checkpoint, folder / "tiny.zip", ModelInfo(name="tiny"), trusted=True)


def test_rows_for_solvers_and_the_learned_planner(model_zip: Path, tmp_path: Path) -> None:
    def planner(options: dict, label: str):
        return lambda: scaling.PlannerMethod(str(model_zip), options, label, "transit")

    methods = [
        ("two_stage", "two_stage"),
        ("local_search", "local_search:restarts=5"),
        ("RF greedy", planner({"decode": "greedy"}, "RF greedy")),
        ("RF symmetry + mode_dp", planner({"decode": "symmetry", "refine": "mode_dp"}, "RF symmetry + mode_dp")),
    ]  # fmt: skip
    rows, where = scaling.run_size(20, 2, methods, "transit", tmp_path / "cache")
    assert where.startswith("paper_n20[:2]")
    by = {r["method"]: r for r in rows}
    assert set(by) == {m[0] for m in methods}
    assert min(r["gap_mean_pct"] for r in rows) == 0.0  # the best known comes from some row
    assert by["local_search"]["mean_cost"] <= by["two_stage"]["mean_cost"]
    assert all(r["instances"] == 2 and r["time_ms_mean"] > 0 and r["cpu_ms_mean"] > 0 for r in rows)
    # a second run reads the checkpoints and gives the same table
    again, _ = scaling.run_size(20, 2, methods, "transit", tmp_path / "cache")
    assert [r["mean_cost"] for r in again] == [r["mean_cost"] for r in rows]
    scaling.write_outputs(rows, {20: where}, tmp_path / "out", docs=False, learned="RF")
    table = (tmp_path / "out" / "scaling.md").read_text()
    assert "RF symmetry + mode_dp" in table and "paper_n20[:2]" in table
    assert (tmp_path / "out" / "scaling.csv").read_text().count("\n") == 1 + len(rows)
    scaling.plot(rows, tmp_path / "s.png")
    assert (tmp_path / "s.png").stat().st_size > 5_000


def test_missing_model_is_a_clear_error(tmp_path: Path) -> None:
    from rf_sb3.policy_backend import ModelNotFoundError

    with pytest.raises(ModelNotFoundError, match=r"tiny\.zip"):
        scaling.PlannerMethod(str(tmp_path / "tiny.zip"), {"decode": "greedy"}, "x", "transit")


def test_learned_rows_beyond_the_training_size(model_zip: Path, tmp_path: Path) -> None:
    """The model (built for 20 areas) plans n = 30 with every row's decode: valid plans."""
    methods = [
        (f"RF {tag}", lambda o=options, t=tag: scaling.PlannerMethod(str(model_zip), o, f"RF {t}", "transit"))
        for tag, options in scaling.MODEL_ROWS
    ]
    rows, _ = scaling.run_size(30, 1, methods, "transit", tmp_path / "cache")
    assert len(rows) == len(scaling.MODEL_ROWS)
    assert all(r["instances"] == 1 for r in rows) and min(r["gap_mean_pct"] for r in rows) == 0.0
