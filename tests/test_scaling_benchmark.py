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
    methods = [
        ("two_stage", "two_stage"),
        ("local_search", "local_search:restarts=5"),
        ("RF greedy (knn=4)", lambda: scaling.PlannerMethod(str(model_zip), "greedy", None, 4, "RF greedy (knn=4)", "transit")),
        (
            "RF symmetry + mode_dp",
            lambda: scaling.PlannerMethod(str(model_zip), "symmetry", "mode_dp", None, "RF symmetry + mode_dp", "transit"),
        ),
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
    table = scaling.markdown(rows, {20: where})
    assert "RF symmetry + mode_dp" in table and "paper_n20[:2]" in table
    scaling.plot(rows, tmp_path / "s.png")
    assert (tmp_path / "s.png").stat().st_size > 5_000


def test_missing_model_is_a_clear_error(tmp_path: Path) -> None:
    from rf_sb3.policy_backend import ModelNotFoundError

    with pytest.raises(ModelNotFoundError, match=r"tiny\.zip"):
        scaling.PlannerMethod(str(tmp_path / "tiny.zip"), "greedy", None, 4, "x", "transit")


def test_learned_rows_beyond_the_training_size(model_zip: Path, tmp_path: Path) -> None:
    """The model (max_areas = 20) is rebuilt for the row's size: n = 30 plans, and a valid plan."""
    label = "RF greedy (dense)"
    methods = [(label, lambda: scaling.PlannerMethod(str(model_zip), "greedy", None, None, label, "transit", max_areas=30))]  # fmt: skip
    rows, _ = scaling.run_size(30, 1, methods, "transit", tmp_path / "cache")
    assert rows[0]["instances"] == 1 and rows[0]["gap_mean_pct"] == 0.0  # the only row is the best known
    with pytest.raises(ValueError, match="has 30 areas; this planner is capped at 20"):
        scaling.PlannerMethod(str(model_zip), "greedy", None, None, label, "transit", max_areas=20).solve_one(
            scaling.scaling_missions(30, 1)[0][0], "transit"
        )
