"""``benchmarks/learning_curve.py``: one line per ``--y`` column, empty values skipped, clear errors."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import learning_curve as lc


def test_plots_several_columns_and_names_a_missing_one(tmp_path: Path, capsys) -> None:
    csv = tmp_path / "curve.csv"
    csv.write_text("missions,greedy,sym\n100,0.05,0.006\n200,,0.005\n300,0.04,nan\n")
    assert lc.read_xy(csv, "missions", "greedy") == ([100.0, 300.0], [0.05, 0.04])
    out = tmp_path / "curve.png"
    assert (
        lc.main(
            [
                str(csv),
                "--x",
                "missions",
                "--y",
                "greedy,sym",
                "--reference",
                "0.005:target",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "(4 points)" in capsys.readouterr().out  # 2 greedy + 2 sym values
    with pytest.raises(ValueError, match="no column 'gap'"):
        lc.main([str(csv), "--x", "missions", "--y", "greedy,gap", "--out", str(tmp_path / "x.png")])
