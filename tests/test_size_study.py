"""``benchmarks/size_study.py`` on a tiny case: a model graded on small validation sets, CSV resumed, plot."""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import pytest
from _env_helpers import save_tiny_maskable_ppo

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import size_study


@pytest.fixture()
def tiny(monkeypatch, tmp_path: Path) -> Path:
    monkeypatch.setattr(size_study, "SIZES", (6, 9))
    monkeypatch.setattr(size_study, "COUNTS", {6: 3, 9: 2})
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    return save_tiny_maskable_ppo(run / "checkpoints" / "ppo_1_steps.zip", 6, 6)


def test_grades_every_size_and_decode_and_resumes(tiny: Path, tmp_path: Path, monkeypatch) -> None:
    out = tmp_path / "out"
    argv = ["size_study.py", "--run", f"tiny={tiny.parent}/*.zip", "--decodes", "greedy,clusters_redecode",
            "--trust-checkpoint", "--out", str(out), "--no-docs"]  # fmt: skip
    monkeypatch.setattr(sys, "argv", argv)
    size_study.main()
    rows = list(csv.DictReader((out / "size_study.csv").open()))
    assert {(int(r["n"]), r["decode"]) for r in rows} == {
        (n, d) for n in (6, 9) for d in ("greedy", "clusters_redecode")
    }
    assert all(
        float(r["gap_pct"]) >= -1e-9 for r in rows
    )  # never below the best known of two solvers... or equal
    assert (out / "size_study.png").stat().st_size > 5_000
    graded = []
    monkeypatch.setattr(size_study, "grade", lambda *a, **k: graded.append(a) or [])
    size_study.main()  # everything is in the CSV already: nothing graded again
    assert graded == []


def test_unknown_decode_is_named(tiny: Path, monkeypatch, capsys) -> None:
    monkeypatch.setattr(sys, "argv", ["size_study.py", "--run", f"x={tiny}", "--decodes", "beam"])
    with pytest.raises(SystemExit):
        size_study.main()
    assert "unknown decodes ['beam']" in capsys.readouterr().err
