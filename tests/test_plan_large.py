"""Large missions end to end: a generated 300-field GeoJSON through ``rf-sb3 plan``, and its progress display."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from rf_sb3.cli import main
from rf_sb3.io import qgc_waypoints

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from large_geojson import field_collection


def _write(tmp_path: Path, fields: int) -> str:
    path = tmp_path / f"fields_{fields}.geojson"
    path.write_text(json.dumps(field_collection(fields, seed=1)))
    return str(path)


def test_generator_is_seeded_and_checks_its_argument() -> None:
    a, b = field_collection(12, seed=3), field_collection(12, seed=3)
    assert a == b and len(a["features"]) == 12
    assert field_collection(12, seed=4) != a
    with pytest.raises(ValueError, match="fields"):
        field_collection(0)


def test_plan_300_fields_with_the_default_planner(tmp_path: Path, capsys) -> None:
    out = tmp_path / "m.plan"
    assert main(["plan", _write(tmp_path, 300), "--out", str(out)]) == 0
    said = capsys.readouterr()
    assert "planned 300 areas with local_search" in said.out
    assert "planning" not in said.err  # stderr is not a terminal here: no progress display
    doc = json.loads(out.read_text())
    assert len(qgc_waypoints(doc)) > 600  # every field's coverage pattern is flown


@pytest.mark.parametrize("quiet", [False, True])
def test_progress_display_on_a_terminal_unless_quiet(
    tmp_path: Path, capsys, monkeypatch, quiet: bool
) -> None:
    src = _write(tmp_path, 20)
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    args = ["plan", src, "--out", str(tmp_path / "m.plan"), "--method", "two_stage"]
    assert main([*args, *(["--quiet"] if quiet else [])]) == 0
    err = capsys.readouterr().err
    assert ("planning 20 areas" in err) != quiet
    assert ("writing" in err) != quiet
