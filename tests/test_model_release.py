"""``rf-sb3 model average | labels | merge-labels | select | curve`` (``rf_sb3.models.release``):
the mean policy of a run's checkpoints with the rest from the last; a model's own best plans as
imitation labels started at its greedy first area; the selection rule and its caps; learning
curves. Tiny models trained here (5 areas) and the shipped ``paper`` model."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import torch as th

from envs import make_plan
from envs.vec_env import CoverageRoutingVecEnv
from rf_sb3 import Imitation, Planner
from rf_sb3.algos.label_file import load_labels
from rf_sb3.cli import main
from rf_sb3.models.release import parse_cap, read_xy, rotate_to

TINY = dict(embed_dim=16, n_attention_heads=2, n_layers=2)


def _saved(tmp_path: Path, name: str, updates: int = 0, embed_dim: int = 16, seed: int = 0) -> Path:
    env = CoverageRoutingVecEnv(8, n_areas=5, seed=0)
    model = Imitation(
        "RouteFormerPolicy", env, n_workers=0, val_missions=0, eval_freq=0, seed=seed,
        policy_kwargs={**TINY, "embed_dim": embed_dim},
    )  # fmt: skip
    if updates:
        model.learn(updates * 8 * 5)
    path = tmp_path / name
    model.save(path)
    return path


def _error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    assert err.startswith("rf-sb3 model: error: ") and len(err.splitlines()) == 1, err
    return err


# --------------------------------------------------------------------------- average
def test_the_average_is_the_mean_policy_and_the_rest_is_the_last_checkpoint(tmp_path: Path) -> None:
    a, b = _saved(tmp_path, "a.zip", 1), _saved(tmp_path, "b.zip", 3)
    out = tmp_path / "avg.zip"
    assert main(["model", "average", str(a), str(b), "--out", str(out), "--trust-checkpoint"]) == 0
    env = CoverageRoutingVecEnv(8, n_areas=5, seed=0)
    pa, pb, avg = (Imitation.load(p, env=env) for p in (a, b, out))
    sa, sb, sm = pa.policy.state_dict(), pb.policy.state_dict(), avg.policy.state_dict()
    moved = 0
    for key, value in sm.items():
        if value.is_floating_point():
            assert th.allclose(value, (sa[key] + sb[key]) / 2, atol=1e-6), key
            moved += int(not th.equal(sa[key], sb[key]))
        else:
            assert th.equal(value, sb[key]), key  # num_batches_tracked: the last checkpoint's
    assert moved > 10  # the two checkpoints differ, so the test compares real averages
    assert avg._n_updates == 3 and avg.num_timesteps == pb.num_timesteps  # counters of the last
    avg.learn(8 * 5, reset_num_timesteps=False)  # and it resumes
    assert avg._n_updates == 4


def test_weighted_mean_interpolates(tmp_path: Path) -> None:
    a, b = _saved(tmp_path, "a.zip", 1), _saved(tmp_path, "b.zip", 3)
    out = tmp_path / "wise.zip"
    argv = ["model", "average", str(a), str(b), "--trust-checkpoint"]
    assert main([*argv, "--weights", "1,3", "--out", str(out)]) == 0
    env = CoverageRoutingVecEnv(8, n_areas=5, seed=0)
    sa, sb, sm = (Imitation.load(p, env=env).policy.state_dict() for p in (a, b, out))
    for key, value in sm.items():
        if value.is_floating_point():
            assert th.allclose(value, 0.25 * sa[key] + 0.75 * sb[key], atol=1e-6), key


def test_averaging_refuses_bad_input_with_one_line(tmp_path: Path, capsys) -> None:
    a, wide = _saved(tmp_path, "a.zip"), _saved(tmp_path, "w.zip", embed_dim=24)
    b = _saved(tmp_path, "b.zip", seed=1)
    out = tmp_path / "avg.zip"
    trust = ["--trust-checkpoint", "--out", str(out)]
    cases = [
        ([str(a), str(wide), *trust], r"w\.zip: .* has shape"),
        ([str(a), str(tmp_path / "nope.zip"), *trust], r"nope\.zip' does not exist"),
        ([str(a), *trust], "at least two"),
        ([str(a), str(b), "--weights", "1", *trust], "1 weights for 2 checkpoints"),
        ([str(a), str(b), "--weights", "1,-1", *trust], "weights must be >= 0"),
        ([str(a), str(b), "--out", str(out)], "trust"),  # a checkpoint is unpickled: trust is asked for
    ]
    for argv, said in cases:
        assert main(["model", "average", *argv]) == 2
        assert re.search(said, _error(capsys)), said
    with pytest.raises(SystemExit):  # argparse: not numbers
        main(["model", "average", str(a), str(b), "--weights", "1,x", *trust])
    assert not out.exists()


# --------------------------------------------------------------------------- labels
def test_labels_are_the_models_best_plans_started_at_its_greedy_first_area(tmp_path: Path) -> None:
    small = ["model", "labels", "--model", "paper", "--n", "6", "--chunk-size", "4", "--starts", "2"]
    out = tmp_path / "a.npz"
    assert main([*small, "--chunks", "2", "--out", str(out)]) == 0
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
    assert main([*small, "--chunks", "1", "--first-chunk", "1", "--out", str(again)]) == 0
    assert np.array_equal(load_labels(again)[0].corners, labels.corners[4:])
    merged = tmp_path / "m.npz"
    assert main(["model", "merge-labels", str(merged), str(out), str(again)]) == 0
    assert np.array_equal(load_labels(merged)[0].order, np.concatenate([labels.order, labels.order[4:]]))


def test_labels_refuse_bad_input(tmp_path: Path, capsys) -> None:
    out = tmp_path / "a.npz"
    assert main(["model", "labels", "--model", "paper", "--chunks", "0", "--out", str(out)]) == 2
    assert "chunks must be a positive integer" in _error(capsys)
    assert main(["model", "merge-labels", str(out), str(tmp_path / "none.npz")]) == 2
    assert "does not exist" in _error(capsys) and not out.exists()


def test_rotate_to_starts_the_tour_at_an_area() -> None:
    class P:
        order, corners, patterns = np.array([2, 0, 1]), np.array([3, 1, 2]), np.array([0, 1, 2])

    order, corners, patterns = rotate_to(P, 0)
    assert order.tolist() == [0, 1, 2] and corners.tolist() == [1, 2, 3] and patterns.tolist() == [1, 2, 0]
    with pytest.raises(ValueError, match="area 7 is not in the plan's order"):
        rotate_to(P, 7)


# --------------------------------------------------------------------------- select
def _gaps(text: str) -> dict[tuple[str, str], float]:
    rows = re.findall(r"^\| `(\S+)` \| (\S+) \| (-?[\d.]+) % \|", text, flags=re.M)
    return {(name, decode): float(gap) for name, decode, gap in rows}


def test_selection_rule_and_caps(tmp_path: Path) -> None:
    a, b = _saved(tmp_path, "a.zip", seed=0), _saved(tmp_path, "b.zip", seed=1)
    out = tmp_path / "sel.md"
    argv = [
        "model",
        "select",
        str(a),
        str(b),
        "--n",
        "5",
        "--count",
        "6",
        "--seed",
        "11",
        "--trust-checkpoint",
    ]
    argv += ["--rule", "greedy", "--out", str(out)]
    assert main(argv) == 0
    text = out.read_text()
    gaps = _gaps(text)
    assert len(gaps) == 6 and len(out.with_suffix(".csv").read_text().splitlines()) == 7
    best = min(("a.zip", "b.zip"), key=lambda q: gaps[(q, "greedy")])
    assert f"Chosen by the lowest mean greedy gap: `{best}`" in text

    # cap the symmetry decode just above the better of the two: only that one qualifies
    sym = {q: gaps[(q, "symmetry+mode_dp")] for q in ("a.zip", "b.zip")}
    assert sym["a.zip"] != sym["b.zip"]
    qualified = min(sym, key=sym.get)
    assert main([*argv, "--cap", f"symmetry+mode_dp:{sym[qualified] + 0.004}"]) == 0
    last = out.read_text().splitlines()[-1]
    assert last.startswith("Chosen by the lowest mean greedy gap among those with symmetry+mode_dp ≤")
    assert f"`{qualified}`" in last

    # no candidate meets an impossible cap: said, and the rule picks among all
    assert main([*argv, "--cap", "greedy:-1000"]) == 0
    last = out.read_text().splitlines()[-1]
    assert last.startswith("No candidate meets greedy ≤ -1000 %; chosen among all.") and f"`{best}`" in last


def test_bad_cap_or_rule_is_rejected(tmp_path: Path, capsys) -> None:
    with pytest.raises(ValueError, match="DECODE:PERCENT"):
        parse_cap("fastest:1")
    with pytest.raises(ValueError, match="'abc' is not a number"):
        parse_cap("greedy:abc")
    a = _saved(tmp_path, "a.zip")
    out = tmp_path / "s.md"
    assert main(["model", "select", str(a), "--cap", "fastest:1", "--out", str(out)]) == 2
    assert "DECODE:PERCENT" in _error(capsys)
    assert main(["model", "select", str(a), "--rule", "fastest", "--out", str(out)]) == 2
    assert "rule 'fastest'" in _error(capsys) and not out.exists()


# --------------------------------------------------------------------------- curve
def test_curve_plots_several_columns_and_names_a_missing_one(tmp_path: Path, capsys) -> None:
    csv = tmp_path / "curve.csv"
    csv.write_text("missions,greedy,sym\n100,0.05,0.006\n200,,0.005\n300,0.04,nan\n")
    assert read_xy(csv, "missions", "greedy") == ([100.0, 300.0], [0.05, 0.04])
    out = tmp_path / "curve.png"
    argv = ["model", "curve", str(csv), "--x", "missions", "--y", "greedy,sym", "--reference", "0.005:target"]
    assert main([*argv, "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "(4 points)" in capsys.readouterr().out  # 2 greedy + 2 sym values
    bad = [
        "model",
        "curve",
        str(csv),
        "--x",
        "missions",
        "--y",
        "greedy,gap",
        "--out",
        str(tmp_path / "x.png"),
    ]
    assert main(bad) == 2
    assert "no column 'gap'" in _error(capsys) and not (tmp_path / "x.png").exists()
