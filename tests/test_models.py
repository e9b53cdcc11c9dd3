"""Shipped-model registry, weights-only zips, the ``routeformer`` benchmark method, ``rf-sb3 model
export`` / ``card`` and ``rf-sb3 demo``, on a tiny REINFORCE model trained here (5 areas, seconds)."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch as th

import envs
from rf_sb3.models import registry
from rf_sb3.models.registry import ModelInfo, ModelNotFoundError
from rf_sb3.planner import Planner

REPO = Path(__file__).resolve().parent.parent
MAX_AREAS = 10
TINY = dict(embed_dim=16, n_attention_heads=2, n_layers=1, mode_dim=8)


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    from rf_sb3 import REINFORCE

    th.set_num_threads(1)
    env = envs.CoverageRoutingVecEnv(16, n_areas=5, max_areas=MAX_AREAS, seed=0)
    model = REINFORCE(
        "RouteFormerPolicy",
        env,
        baseline="exponential",
        epoch_size=64,
        policy_kwargs=TINY,
        seed=0,
        device="cpu",
    )
    model.learn(16 * 5 * 4)
    path = tmp_path_factory.mktemp("ckpt") / "reinforce_320_steps.zip"
    model.save(path)
    return path


@pytest.fixture(scope="module")
def weights(checkpoint: Path, tmp_path_factory) -> Path:
    from rf_sb3.models.weights import export_checkpoint

    info = ModelInfo(
        name="tiny",
        n=5,
        recipe="REINFORCE, exponential baseline, 4 updates",
        cpu_hours=0.001,
        learning_curve="docs/img/tiny_curve.png",
    )
    return export_checkpoint(checkpoint, tmp_path_factory.mktemp("w") / "tiny.zip", info, trusted=True)


@pytest.fixture()
def models_dir(tmp_path, monkeypatch) -> Path:
    d = tmp_path / "models"
    d.mkdir()
    monkeypatch.setattr(registry, "MODELS_DIR", d)
    return d


@pytest.fixture(scope="module")
def missions() -> list[envs.Mission]:
    return envs.make_missions("paper", 7, 3, seed=11)


# --------------------------------------------------------------------------- weights-only zips
def test_export_keeps_only_the_policy_and_plans_the_same(checkpoint, weights, missions) -> None:
    with zipfile.ZipFile(weights) as zf:
        names = set(zf.namelist())
        data = json.loads(zf.read("data"))
    assert "policy.pth" in names and not any("optimizer" in n for n in names)
    assert weights.stat().st_size < checkpoint.stat().st_size
    meta = registry.read_info(weights)
    assert meta.name == "tiny" and meta.algo == "reinforce" and meta.n == 5
    assert meta.source["checkpoint"] == checkpoint.name and len(meta.source["sha256"]) == 64
    assert meta.policy_kwargs == TINY and data["policy_class"] == "RouteFormerPolicy"
    assert registry.read_info(checkpoint) is None  # a checkpoint has no metadata
    for decode, refine in (("greedy", None), ("symmetry", "mode_dp")):
        a = Planner.load(checkpoint, trusted=True).plan(missions, decode=decode, refine=refine)
        b = Planner.load(weights).plan(missions, decode=decode, refine=refine)
        for pa, pb in zip(a, b):
            assert np.array_equal(pa.order, pb.order) and np.array_equal(pa.corners, pb.corners)
            assert np.array_equal(pa.patterns, pb.patterns) and pa.cost == pb.cost


def test_weights_only_model_keeps_its_env_kwargs(checkpoint, tmp_path) -> None:
    from rf_sb3.models.weights import export_checkpoint

    fixed = {"pattern": 2}
    path = export_checkpoint(
        checkpoint, tmp_path / "f.zip", ModelInfo(name="f", env_kwargs={"fixed_heads": fixed}), trusted=True
    )
    planner = Planner.load(path)
    assert planner.backend.env_kwargs == {"fixed_heads": fixed}
    plans = planner.plan(envs.make_missions("paper", 6, 2, seed=1))
    assert all(np.all(p.patterns == 2) for p in plans)


def test_export_refuses_bad_input_and_leaves_no_file(checkpoint, tmp_path, monkeypatch) -> None:
    from rf_sb3.models import weights as w

    with pytest.raises(ValueError, match=r"env_kwargs \['n_areas'\] are set by the planner"):
        w.export_checkpoint(
            checkpoint, tmp_path / "a.zip", ModelInfo(name="a", env_kwargs={"n_areas": 20}), trusted=True
        )
    with pytest.raises(ValueError, match="not JSON-serializable"):
        w.export_checkpoint(checkpoint, tmp_path / "b.zip", ModelInfo(name="b", notes=object()), trusted=True)  # type: ignore[arg-type]
    monkeypatch.setattr(w, "MAX_BYTES", 1000)
    with pytest.raises(ValueError, match=r"over the .* limit"):
        w.export_checkpoint(checkpoint, tmp_path / "c.zip", ModelInfo(name="c"), trusted=True)
    assert list(tmp_path.iterdir()) == []


def test_model_export_records_the_card_fields(checkpoint, tmp_path, capsys) -> None:
    from rf_sb3.cli import main

    out = tmp_path / "paper.zip"
    argv = ["model", "export", str(checkpoint), str(out), "--trust-checkpoint", "--name", "paper"]
    argv += ["--cpu-hours", "0.5", "--missions", "64"]
    assert main([*argv, "--env-kwargs", "[1]"]) == 2
    assert "--env-kwargs: expected a JSON object" in capsys.readouterr().err and not out.exists()
    assert main([*argv, "--env-kwargs", "{bad"]) == 2
    assert main(["model", "export", str(tmp_path / "nope.zip"), str(out), "--name", "x"]) == 2
    assert "no such file" in capsys.readouterr().err
    assert main([*argv[:-4], "--name", "a/b"]) == 2
    assert "a plain name" in capsys.readouterr().err and not out.exists()
    assert main([*argv, "--zoo-config", "zoo_configs/reinforce.yml", "--regime", "dense"]) == 0
    meta = registry.read_info(out)
    assert (meta.name, meta.cpu_hours, meta.missions, meta.zoo_config, meta.regime) == (
        "paper",
        0.5,
        64,
        "zoo_configs/reinforce.yml",
        "dense",
    )
    again = tmp_path / "again.zip"  # a weights-only source keeps its card; a given field replaces one
    assert main(["model", "export", str(out), str(again), "--recipe", "r2"]) == 0
    kept = registry.read_info(again)
    assert (kept.name, kept.cpu_hours, kept.regime, kept.recipe) == ("paper", 0.5, "dense", "r2")


# --------------------------------------------------------------------------- registry
def test_load_by_name_default_and_path(weights, models_dir, missions) -> None:
    with pytest.raises(
        ModelNotFoundError, match=r"no shipped model exists yet.*'paper'.*shipped: none.*method="
    ):
        Planner.load()
    with pytest.raises(
        ModelNotFoundError, match=r"no shipped model named 'dense' \(dense regime.*shipped: none"
    ):
        Planner.load("dense")
    (models_dir / "paper.zip").write_bytes(weights.read_bytes())
    assert registry.shipped_names() == ["paper"]
    with pytest.raises(ModelNotFoundError, match=r"'other'.*shipped: 'paper'"):
        Planner.load("other")
    with pytest.raises(ModelNotFoundError, match="no such model file"):
        Planner.load(str(models_dir / "dense.zip"))
    expected = [p.cost for p in Planner.load(weights).plan(missions)]
    assert [p.cost for p in Planner.load().plan(missions)] == expected
    assert [p.cost for p in Planner.load("paper").plan(missions)] == expected
    assert registry.info("paper").name == "tiny"


def test_a_checkpoint_has_no_card(checkpoint) -> None:
    with pytest.raises(ValueError, match=r"training checkpoint.*rf-sb3 model export"):
        registry.info(checkpoint)


# --------------------------------------------------------------------------- benchmark method
def test_routeformer_benchmark_method(weights, missions) -> None:
    from rf_sb3.benchmarking import make_method, run_benchmark

    method = make_method(f"routeformer:model={weights}:decode=greedy:refine=mode_dp:batch_size=2")
    result = run_benchmark(missions, [method, make_method("exact")], progress=False)
    res = result.results[method.label]
    expected = Planner.load(weights).plan(missions, refine="mode_dp")
    assert [r.plan.cost for r in res] == [p.cost for p in expected]
    assert res[0].time_s == res[1].time_s > 0  # one batch of 2: its time split evenly
    assert res[2].time_s > 0
    assert np.all(result.costs()[method.label] >= result.costs()["exact"] - 1e-9)
    assert method.label.endswith(" [batch 2]")
    assert method.options()["batch_size"] == 2 and method.version().startswith("routeformer-1-")
    with pytest.raises(ValueError, match=r"unknown option\(s\) \['beam'\] for method 'routeformer'"):
        make_method(f"routeformer:model={weights}:beam=4")
    with pytest.raises(ValueError, match="unknown decode 'beam'"):
        make_method(f"routeformer:model={weights}:decode=beam")
    with pytest.raises(ValueError, match="batch_size must be a positive integer"):
        make_method(f"routeformer:model={weights}:batch_size=0")
    with pytest.raises(ModelNotFoundError, match="no such model file"):
        make_method("routeformer:model=missing/model.zip")


def test_benchmark_cli_runs_routeformer(weights, tmp_path, capsys) -> None:
    from rf_sb3.cli import main

    data = tmp_path / "d.npz"
    envs.save_missions(data, envs.make_missions("paper", 6, 2, seed=5))
    spec = f"routeformer:model={weights}:decode=symmetry:refine=mode_dp"
    rc = main(
        ["benchmark", "--data", str(data), "--methods", f"nearest,{spec}", "--out", str(tmp_path / "r")]
    )
    assert rc == 0
    assert f"| {spec} [batch 64] |" in capsys.readouterr().out


# --------------------------------------------------------------------------- model card
def test_model_card_end_to_end(weights, tmp_path, capsys) -> None:
    from rf_sb3.cli import main
    from rf_sb3.models.card import MODEL_ROWS

    out = tmp_path / "card"
    argv = [
        "model",
        "card",
        str(weights),
        "--missions",
        "2",
        "--sets",
        "paper_n10",
        "--solvers",
        "nearest,exact",
    ]
    assert main([*argv, "--out", str(out)]) == 0
    text = (out / "card.md").read_text()
    assert text.startswith("## Model `tiny`")  # a file's card is named by its metadata
    assert "REINFORCE, exponential baseline, 4 updates" in text and "0.001 CPU-hours" in text
    assert f"`rf-sb3 model card {weights} --missions 2 --sets paper_n10 --solvers nearest,exact" in text
    rows = {line.split(" | ")[1]: line for line in text.splitlines() if line.startswith("| paper_n10")}
    assert set(rows) == {"nearest", "exact", *(row[0] for row in MODEL_ROWS)}
    missions = envs.make_missions("paper", 10, 1280, seed=3010)[:2]
    greedy = np.mean([p.cost for p in Planner.load(weights).plan(missions)])
    assert f"| {greedy:.4f} |" in rows["routeformer greedy"]
    assert "| 0.00 % | 0.00 % | 2 |" in rows["exact"]  # exact is the best known on every mission
    assert (out / "paper_n10.md").exists() and (out / "cache").is_dir()
    csv_rows = (out / "card.csv").read_text().splitlines()
    assert csv_rows[0].startswith("set,missions,proven_optimal,method,") and len(csv_rows) == 1 + len(rows)
    assert "wrote" in capsys.readouterr().out


def test_model_card_of_a_shipped_model_uses_its_registry_name(weights, models_dir, tmp_path) -> None:
    from rf_sb3.cli import main

    (models_dir / "paper.zip").write_bytes(weights.read_bytes())  # metadata name "tiny"
    out = tmp_path / "card"
    argv = ["model", "card", "paper", "--missions", "1", "--sets", "paper_n10", "--solvers", "nearest"]
    assert main([*argv, "--out", str(out), "--no-cache"]) == 0
    assert (out / "card.md").read_text().startswith("## Model `paper`")
    assert not (out / "cache").exists()


@pytest.mark.parametrize(
    "option, value, said",
    [
        ("--missions", "0", "missions must be"),
        ("--solvers", "nope", "'nope' is not a spec"),
        ("--sets", "x", "x"),
    ],
)
def test_model_card_refuses_bad_input_before_running(weights, tmp_path, capsys, option, value, said) -> None:
    from rf_sb3.cli import main

    out = tmp_path / "card"
    assert main(["model", "card", str(weights), option, value, "--out", str(out)]) == 2
    assert said in capsys.readouterr().err and not out.exists()


def test_model_card_refuses_a_checkpoint(checkpoint, tmp_path, capsys) -> None:
    from rf_sb3.cli import main

    assert main(["model", "card", str(checkpoint), "--out", str(tmp_path / "c")]) == 2
    assert "training checkpoint" in capsys.readouterr().err


def test_docs_models_has_a_card_for_every_documented_model() -> None:
    text = (REPO / "docs" / "models.md").read_text()
    for name in registry.DOCUMENTED_MODELS:
        assert text.count(f"## `{name}`") == 1, name


# --------------------------------------------------------------------------- demo
def _demo_table(out: str) -> list[list[str]]:
    """The demo table's rows, split on whitespace (regime first)."""
    return [line.split() for line in out.splitlines() if line.split()[:1] and line.split()[0] in envs.REGIMES]


def test_demo_without_a_shipped_model_shows_the_solvers(models_dir, tmp_path, capsys) -> None:
    from rf_sb3.cli import main

    png = tmp_path / "demo.png"
    assert main(["demo", "--n", "6", "--missions", "3", "--png", str(png)]) == 0
    out = capsys.readouterr().out
    assert sum("no shipped model 'paper'" in line for line in out.splitlines()) == 1
    assert sum("no shipped model 'dense'" in line for line in out.splitlines()) == 1
    table = _demo_table(out)
    assert [r[:2] for r in table] == [
        ["paper", "two_stage"], ["paper", "local_search"], ["dense", "two_stage"], ["dense", "local_search"]
    ]  # fmt: skip
    assert all(r[3] == "%" and r[5] == "/" and r[6] == "3" and r[-1] == "ms" for r in table)
    for regime in ("paper", "dense"):  # gaps against the best plan shown of each mission
        gaps = [float(r[2]) for r in table if r[0] == regime]
        assert min(gaps) >= 0.0 and max(int(r[4]) for r in table if r[0] == regime) >= 2
    assert "mission 0 of paper, plan of " in out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_demo_with_a_model(weights, models_dir, capsys) -> None:
    from rf_sb3.cli import main
    from rf_sb3.solvers import solve

    (models_dir / "paper.zip").write_bytes(weights.read_bytes())
    assert (
        main(["demo", "--n", "6", "--missions", "3", "--regime", "paper", "--solvers", "local_search"]) == 0
    )
    out = capsys.readouterr().out
    label = "routeformer paper (symmetry x 4 starts + mode_dp)"
    table = _demo_table(out)
    assert [r[0] for r in table] == ["paper", "paper"] and " ".join(table[1][1:2]) == "local_search"
    missions = envs.make_missions("paper", 6, 3, seed=0)
    planned = Planner.load(weights).plan(missions, decode="symmetry", refine="mode_dp", starts=4)
    model = np.array([p.cost for p in planned])
    solver = np.array([solve(m, "local_search", seed=0).cost for m in missions])
    best = np.minimum(model, solver)
    row = next(line for line in out.splitlines() if line.startswith(f"paper   {label}"))
    assert f"{100 * np.mean(model / best - 1):.2f} %" in row
    assert f"{int(np.sum(model <= best * (1 + 1e-9)))} / 3" in row
    assert f"mission 0 of paper, plan of {label}: cost (transit) {model[0]:.4f}" in out
    assert "one batched call" in out
    assert (
        main(["demo", "--n", str(MAX_AREAS + 1), "--missions", "2", "--solvers", "nearest"]) == 0
    )  # any size
    out = capsys.readouterr().out
    assert label in out and "no shipped model 'dense'" in out  # each regime its own model
    assert main(["demo", "--model", "dense"]) == 2
    assert "no shipped model named 'dense'" in capsys.readouterr().err
    assert main(["demo", "--png", "x.gif"]) == 2


def test_demo_pins_torch_to_one_thread_unless_told(models_dir, monkeypatch, capsys) -> None:
    from rf_sb3.cli import main

    calls: list[int] = []
    monkeypatch.setattr(th, "set_num_threads", calls.append)
    argv = ["demo", "--n", "4", "--missions", "1", "--solvers", "nearest", "--regime", "paper"]
    assert main(argv) == 0 and calls == [1]
    assert "torch threads 1" in capsys.readouterr().out
    assert main([*argv, "--threads", "3"]) == 0 and calls == [1, 3]
    assert main([*argv, "--threads", "0"]) == 0 and calls == [1, 3]  # torch's own default
    assert "torch threads default" in capsys.readouterr().out


@pytest.mark.parametrize(
    "option, value",
    [("--missions", "0"), ("--threads", "-1"), ("--n", "0"), ("--starts", "0"), ("--solvers", "nope")],
)
def test_demo_refuses_bad_input(option, value, models_dir, tmp_path, capsys) -> None:
    from rf_sb3.cli import main

    png = tmp_path / "d.png"
    assert main(["demo", option, value, "--png", str(png)]) == 2
    captured = capsys.readouterr()
    assert captured.err.startswith(f"rf-sb3 demo: error: {option}:") and len(captured.err.splitlines()) == 1
    assert captured.out == "" and not png.exists()
