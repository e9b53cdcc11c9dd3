"""``benchmarks/select_checkpoint.py``: the rule picks the lowest mean gap, ``--cap`` restricts the
candidates to those meeting a target, and says so when none does."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

from envs.vec_env import CoverageRoutingVecEnv
from rf_sb3 import Imitation

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import select_checkpoint as sc

TINY = dict(embed_dim=16, n_attention_heads=2, n_layers=2)
SMALL = ["--n", "5", "--count", "6", "--seed", "11"]


def _saved(tmp_path: Path, name: str, seed: int) -> Path:
    env = CoverageRoutingVecEnv(8, n_areas=5, seed=0)
    model = Imitation(
        "RouteFormerPolicy", env, n_workers=0, val_missions=0, eval_freq=0, seed=seed, policy_kwargs=TINY
    )
    path = tmp_path / name
    model.save(path)
    return path


def _gaps(text: str) -> dict[tuple[str, str], float]:
    rows = re.findall(r"^\| `(\S+)` \| (\S+) \| (-?[\d.]+) % \|", text, flags=re.M)
    return {(name, decode): float(gap) for name, decode, gap in rows}


def test_rule_and_caps(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a, b = _saved(tmp_path, "a.zip", 0), _saved(tmp_path, "b.zip", 1)
    out = tmp_path / "sel.md"
    assert sc.main([str(a), str(b), *SMALL, "--rule", "greedy", "--out", str(out)]) == 0
    text = out.read_text()
    gaps = _gaps(text)
    assert len(gaps) == 6
    best = min(("a.zip", "b.zip"), key=lambda q: gaps[(q, "greedy")])
    assert f"Chosen by the lowest mean greedy gap: `{best}`" in text

    # cap the symmetry decode just above the better of the two: only that one qualifies
    sym = {q: gaps[(q, "symmetry+mode_dp")] for q in ("a.zip", "b.zip")}
    assert sym["a.zip"] != sym["b.zip"]
    qualified = min(sym, key=sym.get)
    cap = f"symmetry+mode_dp:{sym[qualified] + 0.004}"
    assert sc.main([str(a), str(b), *SMALL, "--rule", "greedy", "--cap", cap, "--out", str(out)]) == 0
    last = out.read_text().splitlines()[-1]
    assert last.startswith("Chosen by the lowest mean greedy gap among those with symmetry+mode_dp ≤")
    assert f"`{qualified}`" in last

    # no checkpoint meets an impossible cap: said, and the rule picks among all
    sc.main([str(a), str(b), *SMALL, "--rule", "greedy", "--cap", "greedy:-1000", "--out", str(out)])
    last = out.read_text().splitlines()[-1]
    assert last.startswith("No checkpoint meets greedy ≤ -1000 %; chosen among all.") and f"`{best}`" in last


def test_bad_cap_is_rejected(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        sc.main(["x.zip", "--cap", "fastest:1"])
    assert "DECODE:PERCENT" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        sc.main(["x.zip", "--cap", "greedy:abc"])
    assert "'abc' is not a number" in capsys.readouterr().err
