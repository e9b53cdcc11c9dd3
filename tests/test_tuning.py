"""The ``tuning`` package and ``rf-sb3 tune``: tiny studies, outputs, pruning, bad input, the import rule."""

from __future__ import annotations

import ast
import csv
from pathlib import Path

import numpy as np
import optuna
import pytest
import torch as th
from _env_helpers import TINY_TUNE_ARGV, TINY_TUNE_OVERRIDES
from sb3_contrib import MaskablePPO

import envs
from rf_sb3 import REINFORCE
from rf_sb3.algos.baselines import make_baseline
from rf_sb3.cli import main
from rf_sb3.train_config import DEFAULT_CONFIGS, algorithm_class, build_model, load_config, split_config
from tuning import Objective, Validator, run_study
from tuning.params import deep_merge, flatten, unflatten
from tuning.samplers import make_pruner

TINY = {"policy_kwargs": {"embed_dim": 16, "n_attention_heads": 2, "n_layers": 1}}
FIXED = {
    "reinforce": {**TINY, "n_envs": 8, "baseline_kwargs": {"n_eval": 8}},
    "ppo_mask": {**TINY, "n_envs": 8},
}
SMALL = dict(n_timesteps=200, env_kwargs={"n_areas": 5}, n_evaluations=2, n_val=12, seed=0)


@pytest.fixture(autouse=True)
def _quiet_one_thread():
    n = th.get_num_threads()
    th.set_num_threads(1)
    verbosity = optuna.logging.get_verbosity()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    yield
    th.set_num_threads(n)
    optuna.logging.set_verbosity(verbosity)


def read_csv(path: Path) -> list[dict[str, str]]:
    with path.open() as fh:
        return list(csv.DictReader(fh))


class AlwaysPrune(optuna.pruners.BasePruner):
    def prune(self, study: optuna.Study, trial: optuna.trial.FrozenTrial) -> bool:
        return True


# --------------------------------------------------------------------------- studies
@pytest.mark.parametrize("algo", ["reinforce", "ppo_mask"])
def test_two_trial_study_writes_a_yaml_that_trains(tmp_path, algo):
    reference = "two_stage" if algo == "reinforce" else None
    result = run_study(
        algo, 2, params=FIXED[algo], pruner="none", reference=reference, out_dir=tmp_path, **SMALL
    )
    states = [t.state for t in result.study.trials]
    assert states == [optuna.trial.TrialState.COMPLETE] * 2
    best = result.best_trial
    assert best is not None and best.value == min(t.value for t in result.study.trials)
    assert result.yaml_path == tmp_path / f"rf_{algo}.yml"
    # pinned dimensions were not searched; the others were
    assert "policy_kwargs.embed_dim" not in best.params and "policy_kwargs.n_layers" not in best.params
    assert "learning_rate" in best.params and "policy_kwargs.norm" in best.params
    if reference:
        assert best.value == best.user_attrs["val_gap"] and best.value > -1.0
    else:
        assert best.value == best.user_attrs["val_cost"] > 0.0
    for t in result.study.trials:  # every report was at a chunk's target step, the same in all trials
        assert sorted(t.intermediate_values) == [100, 200]

    config = load_config(result.yaml_path)
    assert config == result.best_config
    assert config["policy_kwargs"]["embed_dim"] == 16 and config["env_kwargs"] == {"n_areas": 5}
    assert config["learning_rate"] == best.params["learning_rate"]
    model, steps = build_model(algo, config, seed=1)
    assert isinstance(model, REINFORCE if algo == "reinforce" else MaskablePPO)
    assert steps == 200 and model.get_env().config.n_areas == 5
    model.learn(50)

    rows = read_csv(result.csv_path)
    assert [r["state"] for r in rows] == ["COMPLETE", "COMPLETE"]
    assert float(rows[best.number]["value"]) == pytest.approx(best.value)
    assert not list(tmp_path.glob(".*tmp*"))  # no temporary files left behind


def test_always_pruned_trials_leave_a_csv_and_no_yaml(tmp_path):
    result = run_study(
        "ppo_mask",
        2,
        params=FIXED["ppo_mask"],
        pruner=AlwaysPrune(),
        reference=None,
        out_dir=tmp_path,
        **SMALL,
    )
    assert [t.state for t in result.study.trials] == [optuna.trial.TrialState.PRUNED] * 2
    assert all(list(t.intermediate_values) == [100] for t in result.study.trials)  # stopped at report 1
    assert result.best_trial is None and result.yaml_path is None
    assert not (tmp_path / "rf_ppo_mask.yml").exists()
    assert [r["state"] for r in read_csv(result.csv_path)] == ["PRUNED", "PRUNED"]


def test_a_failing_config_fails_every_trial_with_its_message(tmp_path):
    fixed = {**FIXED["reinforce"], "baseline": "shared", "baseline_kwargs": {"n_rollouts": 1}}
    with pytest.raises(ValueError, match=r"all 2 trials .* failed.*n_rollouts must be >= 2"):
        run_study("reinforce", 2, params=fixed, reference=None, out_dir=tmp_path, **SMALL)
    assert [r["state"] for r in read_csv(tmp_path / "rf_reinforce_trials.csv")] == ["FAIL", "FAIL"]
    assert not (tmp_path / "rf_reinforce.yml").exists()


# --------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(algo="dqn"), "no search space for algorithm 'dqn'"),
        (dict(n_trials=0), "n_trials must be an integer >= 1"),
        (dict(timeout=0), "timeout must be positive"),
        (dict(n_evaluations=0), "n_evaluations"),
        (dict(sampler="grid"), "unknown sampler 'grid'"),
        (dict(pruner="always"), "unknown pruner 'always'"),
        (dict(reference="magic"), "unknown solver method 'magic'"),
        (dict(study_name="a/b"), "study name 'a/b'"),
        (dict(params={"learning_rat": 1e-3}), r"unknown hyper-parameter\(s\) \['learning_rat'\]"),
        (dict(env_kwargs={"n_area": 5}), "n_area"),
        (dict(n_val=0), "at least 1 mission"),
    ],
)
def test_bad_input_is_a_clear_error_before_any_output(tmp_path, kwargs, match):
    args = {"algo": "reinforce", "n_trials": 1, **SMALL, "out_dir": tmp_path / "out", "reference": None}
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        run_study(**args)
    assert not (tmp_path / "out").exists()


def test_pruner_names():
    assert isinstance(make_pruner("median", 300), optuna.pruners.MedianPruner)
    assert isinstance(make_pruner("halving", 300), optuna.pruners.SuccessiveHalvingPruner)
    assert isinstance(make_pruner("none", 300), optuna.pruners.NopPruner)


# --------------------------------------------------------------------------- search spaces
@pytest.mark.parametrize("algo", ["reinforce", "ppo_mask"])
def test_sampled_configs_are_valid_for_the_env(algo):
    base = load_config(DEFAULT_CONFIGS / f"{algo}.yml")
    validator = Validator(envs.make_missions("paper", 5, 1, seed=0), {"n_areas": 5})
    objective = Objective(algo, base, {}, {"n_areas": 5}, 400, 2, validator)
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=3))
    seen = set()
    for _ in range(40):
        trial = study.ask()
        config, notes = objective.trial_config(trial)
        study.tell(trial, 0.0)
        split_config(algorithm_class(algo), config)  # every key is known
        assert config["env_kwargs"] == {"n_areas": 5} and config["n_timesteps"] == 400
        if algo == "reinforce":
            seen.add(config["baseline"])
            make_baseline(config["baseline"], **config["baseline_kwargs"])  # options fit the baseline
            assert config["epoch_size"] >= config["n_envs"]
            if config["baseline"] == "shared":
                assert config["baseline_kwargs"]["n_rollouts"] <= 5
        else:
            assert config["batch_size"] <= config["n_steps"] * config["n_envs"]
            if trial.params["batch_size"] != config["batch_size"]:
                assert any(n.startswith("batch_size") for n in notes)
    if algo == "reinforce":
        assert seen == {"rollout", "critic", "shared", "exponential"}


def test_fixed_values_pin_their_dimensions():
    base = load_config(DEFAULT_CONFIGS / "reinforce.yml")
    fixed = {"learning_rate": 3e-4, "baseline": "critic", "policy_kwargs": {"embed_dim": 16}}
    validator = Validator(envs.make_missions("paper", 5, 1, seed=0), {"n_areas": 5})
    objective = Objective("reinforce", base, fixed, {"n_areas": 5}, 400, 2, validator)
    trial = optuna.create_study().ask()
    config, notes = objective.trial_config(trial)
    assert config["learning_rate"] == 3e-4 and config["baseline"] == "critic"
    assert config["policy_kwargs"]["embed_dim"] == 16 and config["policy_kwargs"]["n_attention_heads"] == 8
    assert set(config["baseline_kwargs"]) == {"learning_rate"}  # the YAML's rollout options dropped
    assert any("dropped" in n for n in notes)
    assert {"learning_rate", "baseline", "policy_kwargs.embed_dim"}.isdisjoint(trial.params)
    assert "baseline_kwargs.learning_rate" in trial.params and "n_envs" in trial.params


def test_nested_key_helpers():
    nested = {"a": {"b": 1, "c": {"d": 2}}, "e": 3}
    assert flatten(nested) == {"a.b": 1, "a.c.d": 2, "e": 3}
    assert unflatten(flatten(nested)) == nested
    assert deep_merge(nested, {"a": {"c": {"d": 5}}, "f": 0}) == {
        "a": {"b": 1, "c": {"d": 5}},
        "e": 3,
        "f": 0,
    }
    assert nested["a"]["c"]["d"] == 2  # inputs untouched
    with pytest.raises(ValueError, match="already a value"):
        unflatten({"a": 1, "a.b": 2})


# --------------------------------------------------------------------------- evaluation
def _env_greedy_costs(model, missions) -> np.ndarray:
    """Reference: step a CoverageRoutingVecEnv with ``model.predict(deterministic=True)``."""
    from envs.vec_env import CoverageRoutingVecEnv

    env = CoverageRoutingVecEnv(len(missions), n_areas=5)
    env.set_options([{"mission": m} for m in missions])
    obs = env.reset()
    costs, done = np.zeros(len(missions)), np.zeros(len(missions), dtype=bool)
    while not done.all():
        actions, _ = model.predict(obs, deterministic=True)
        obs, rewards, dones, _ = env.step(actions)
        costs[~done] -= rewards[~done]
        done |= dones
    return costs


def test_validator_costs_equal_the_env_stepped_model():
    config = deep_merge(load_config(DEFAULT_CONFIGS / "reinforce.yml"), FIXED["reinforce"])
    config["policy_kwargs"]["norm"] = "layer"  # batch-independent outputs
    model, _ = build_model("reinforce", config, env_kwargs={"n_areas": 5}, seed=0)
    model.learn(80)
    missions = envs.make_missions("paper", 5, 10, seed=7)
    validator = Validator(missions, {"n_areas": 5}, batch_size=4)  # 3 batches, the last one short
    greedy = validator.costs(model)
    assert greedy.shape == (10,) and np.all(greedy > 0)
    np.testing.assert_allclose(_env_greedy_costs(model, missions), greedy, rtol=1e-5)
    assert len(set(np.round(greedy, 6))) > 1  # different missions, different costs (no row mix-up)


# --------------------------------------------------------------------------- CLI
def test_cli_tune_resumes_a_stored_study_and_its_yaml_trains(tmp_path, capsys):
    out = tmp_path / "res"
    argv = [
        *TINY_TUNE_ARGV,
        "--reference",
        "two_stage",
        *TINY_TUNE_OVERRIDES,
        "--study-name",
        "s",
        "--storage",
        f"sqlite:///{tmp_path / 'x.db'}",
        "--out",
        str(out),
        "-v",
        "0",
    ]
    assert main(argv) == 0
    assert main(argv) == 0  # the stored study goes on
    assert [r["number"] for r in read_csv(out / "s_trials.csv")] == ["0", "1"]
    printed = capsys.readouterr().out
    assert "best: trial" in printed and str(out / "s.yml") in printed
    assert main([*argv, "--reference", "none"]) == 2  # another metric is not mixed into the study
    assert "has metric 'mean gap to two_stage', not 'mean cost'" in capsys.readouterr().err
    model_zip = tmp_path / "m.zip"
    rc = main(
        [
            "train",
            "--algo",
            "reinforce",
            "--conf",
            str(out / "s.yml"),
            "-n",
            "40",
            "--out",
            str(model_zip),
            "-v",
            "0",
        ]
    )
    assert rc == 0 and REINFORCE.load(model_zip).num_timesteps >= 40


def test_cli_tune_rejects_bad_input(tmp_path, capsys):
    assert main(["tune", "--algo", "dqn", "--out", str(tmp_path / "o")]) == 2
    assert "no search space for algorithm 'dqn'" in capsys.readouterr().err
    assert main(["tune", "--n-trials", "0", "--out", str(tmp_path / "o")]) == 2
    assert "n_trials must be an integer >= 1" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


# --------------------------------------------------------------------------- layering
def test_rf_sb3_imports_tuning_only_inside_the_tune_command_and_the_zoo_samplers():
    root = Path(__file__).resolve().parent.parent / "rf_sb3"
    offenders = []
    for path in root.rglob("*.py"):
        tree = ast.parse(path.read_text(), filename=str(path))
        top_level = {id(node) for node in tree.body}
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names = [node.module or ""]
            if any(n == "tuning" or n.startswith("tuning.") for n in names):
                front_door = path.relative_to(root).as_posix() in ("cli/tune.py", "zoo.py")
                allowed = front_door and id(node) not in top_level
                if not allowed:
                    offenders.append(f"{path.relative_to(root)}:{node.lineno}")
    assert not offenders, f"rf_sb3 imports tuning at {offenders}"
