"""Benchmark harness (plug-in methods, cache, tables) and the ``data`` / ``benchmark`` commands."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import envs
from rf_sb3.benchmarking import (
    METHODS,
    Method,
    MethodResult,
    make_method,
    markdown_table,
    parse_spec,
    register_method,
    run_benchmark,
    summarize,
    write_tables,
)
from rf_sb3.benchmarking.datasets import EVAL_SETS, eval_set
from rf_sb3.cli import main


class IdentityMethod(Method):
    """Visits areas in index order with mode 0; counts its calls (a stand-in for a plug-in)."""

    name = "identity"
    calls = 0

    def solve_one(self, mission: envs.Mission, cost_model: str) -> MethodResult:
        type(self).calls += 1
        n = mission.n_areas
        plan = envs.make_plan(mission, np.arange(n), np.zeros(n, int), np.zeros(n, int), cost_model)
        return MethodResult(plan, 0.0)


@pytest.fixture(scope="module")
def missions() -> list[envs.Mission]:
    return envs.make_missions("dense", 6, 4, seed=1)


def data_make_argv(regime: str, out: Path) -> list[str]:
    """``rf-sb3 data make`` of 3 missions of 6 areas of ``regime`` (seed 4) into ``out``."""
    return ["data", "make", "--regime", regime, "--n", "6", "--count", "3", "--seed", "4", "--out", str(out)]


def test_plugin_method_registry_and_specs() -> None:
    if "identity" not in METHODS:
        register_method("identity", lambda label=None, **kw: IdentityMethod(label))
    with pytest.raises(ValueError, match="already registered"):
        register_method("identity", IdentityMethod)
    assert isinstance(make_method("identity"), IdentityMethod)
    assert parse_spec("lkh:runs=5:max_candidates=20") == ("lkh", {"runs": 5, "max_candidates": 20})
    m = make_method("local_search:restarts=3")
    assert m.label == "local_search:restarts=3" and m.options() == {"restarts": 3}
    with pytest.raises(ValueError, match="'nope'"):
        make_method("nope")
    with pytest.raises(ValueError, match="'restart'"):
        make_method("local_search:restart=3")
    with pytest.raises(ValueError, match="key=value"):
        make_method("lkh:runs")


def test_run_benchmark_tables_and_cache(missions: list[envs.Mission], tmp_path: Path) -> None:
    if "identity" not in METHODS:
        register_method("identity", lambda label=None, **kw: IdentityMethod(label))
    methods = [make_method("exact"), make_method("nearest"), make_method("identity")]
    res = run_benchmark(missions, methods, cache_dir=tmp_path / "cache", dataset="t", progress=False)
    rows = {r["method"]: r for r in summarize(res)}
    assert rows["exact"]["gap_mean_pct"] == pytest.approx(0.0, abs=1e-9)
    assert rows["exact"]["proven_optimal"] == len(missions)
    assert rows["identity"]["gap_mean_pct"] > 0
    assert rows["nearest"]["mean_cost"] >= rows["exact"]["mean_cost"]
    best = res.best_known()
    assert np.allclose(best, [envs.plan_cost(m, r.plan) for m, r in zip(missions, res.results["exact"])])
    md = markdown_table(res)
    assert "| exact |" in md and "proven optimal on 4/4" in md
    paths = write_tables(res, tmp_path / "out")
    assert paths["csv"].read_text().startswith("dataset,cost_model,method")
    # a second run takes everything from the cache
    calls = IdentityMethod.calls
    again = run_benchmark(missions, [make_method("identity")], cache_dir=tmp_path / "cache", progress=False)
    assert IdentityMethod.calls == calls
    assert [r.plan.cost for r in again.results["identity"]] == [r.plan.cost for r in res.results["identity"]]
    # a tampered cache entry is recomputed, not trusted
    files = list((tmp_path / "cache").glob("identity-*.json"))
    assert len(files) == 1
    data = json.loads(files[0].read_text())
    data["results"][0]["cost"] = 0.0
    files[0].write_text(json.dumps(data))
    run_benchmark(missions, [make_method("identity")], cache_dir=tmp_path / "cache", progress=False)
    assert IdentityMethod.calls == calls + 1 + len(missions)  # warm-up + every mission


def test_run_benchmark_errors(missions: list[envs.Mission]) -> None:
    with pytest.raises(ValueError, match="at least one mission"):
        run_benchmark([], [make_method("nearest")], progress=False)
    with pytest.raises(ValueError, match="duplicate"):
        run_benchmark(missions, [make_method("nearest"), make_method("nearest")], progress=False)
    with pytest.raises(ValueError, match="cost_model"):
        run_benchmark(missions, [make_method("nearest")], cost_model="fuel", progress=False)


def test_eval_sets_are_reproducible() -> None:
    s = eval_set("paper_n20")
    assert (s.regime, s.n, s.count) == ("paper", 20, 1280)
    assert len({x.seed for x in EVAL_SETS}) == len(EVAL_SETS)
    a = s.missions(count=3)
    b = envs.make_missions("paper", 20, 1280, seed=s.seed)[:3]
    assert all(np.array_equal(x.corners, y.corners) for x, y in zip(a, b))
    with pytest.raises(ValueError, match="unknown evaluation set"):
        eval_set("paper_n99")


def test_cli_data_make_and_benchmark(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "d.npz"
    assert main(data_make_argv("large", out)) == 0
    loaded = envs.load_missions(out)
    ref = envs.make_missions("large", 6, 3, seed=4)
    assert all(np.array_equal(x.corners, y.corners) for x, y in zip(loaded, ref))
    rc = main(
        [
            "benchmark",
            "--data",
            str(out),
            "--methods",
            "exact,two_stage",
            "--out",
            str(tmp_path / "b"),
            "--no-progress",
        ]
    )
    assert rc == 0
    assert "| two_stage |" in (tmp_path / "b" / "summary.md").read_text()
    assert (tmp_path / "b" / "summary_instances.csv").exists()


def test_cli_errors_leave_no_file(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "bad.npz"
    rc = main(data_make_argv("moon", out))
    assert rc == 2 and "moon" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []
    rc = main(data_make_argv("paper", tmp_path / "x.txt"))
    assert rc == 2 and not (tmp_path / "x.txt").exists()
    good = tmp_path / "g.npz"
    main(["data", "make", "--regime", "paper", "--n", "5", "--count", "2", "--seed", "1", "--out", str(good)])
    rc = main(["benchmark", "--data", str(good), "--methods", "nearest,bogus", "--out", str(tmp_path / "o")])
    assert rc == 2 and "bogus" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_solvers_honour_omp_num_threads(monkeypatch: pytest.MonkeyPatch, missions) -> None:
    """CP-SAT (``exact`` above Held-Karp's n) ran 2 worker threads under ``OMP_NUM_THREADS=1``; the
    harness now passes the budget as ``workers`` unless the spec gives its own."""
    import rf_sb3.solvers

    seen: list[dict] = []
    real = rf_sb3.solvers.solve_with_info

    def spy(mission, method, **options):
        seen.append(options)
        return real(mission, method, **options)

    monkeypatch.setattr(rf_sb3.solvers, "solve_with_info", spy)
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    make_method("exact:backend=cpsat:time_limit=60").solve_one(missions[0], "transit")  # stops at optimal
    assert seen[-1]["workers"] == 1
    assert make_method("exact:workers=3").options()["workers"] == 3  # the spec wins
    assert "workers" not in make_method("local_search").options()  # only solvers that have threads
    monkeypatch.delenv("OMP_NUM_THREADS")
    assert "workers" not in make_method("exact").options()  # the solver's own default
