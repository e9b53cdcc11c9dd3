"""``rf-sb3 train``, the YAML configs and the rl-zoo3 registration."""

from __future__ import annotations

import sys

import pytest
from sb3_contrib import MaskablePPO

from rf_sb3 import REINFORCE
from rf_sb3.cli import main
from rf_sb3.train_config import DEFAULT_CONFIGS, build_model, load_config, parse_overrides, resolve_dotted

TINY = ["policy_kwargs:{embed_dim: 16, n_heads: 2, n_layers: 1}"]


@pytest.mark.parametrize("algo", ["reinforce", "ppo_mask"])
def test_shipped_configs_build(algo):
    config = load_config(DEFAULT_CONFIGS / f"{algo}.yml")
    config.update(n_envs=4, **parse_overrides(TINY))
    model, steps = build_model(algo, config, env_kwargs={"n_areas": 5})
    assert steps > 0
    assert isinstance(model, REINFORCE if algo == "reinforce" else MaskablePPO)
    assert model.get_env().num_envs == 4


def test_train_writes_a_loadable_model(tmp_path):
    out = tmp_path / "m.zip"
    rc = main(
        [
            "train",
            "--algo",
            "reinforce",
            "--params",
            "n_envs:8",
            "epoch_size:16",
            "baseline_kwargs:{n_eval: 8}",
            *TINY,
            "--env-kwargs",
            "n_areas:5",
            "-n",
            "200",
            "--out",
            str(out),
            "--log-dir",
            str(tmp_path / "logs"),
            "-v",
            "0",
        ]
    )
    assert rc == 0 and out.is_file()
    assert (tmp_path / "logs" / "progress.csv").is_file()
    model = REINFORCE.load(out)
    assert model.num_timesteps >= 200


def test_ppo_mask_trains(tmp_path):
    out = tmp_path / "ppo.zip"
    rc = main(
        [
            "train",
            "--algo",
            "ppo_mask",
            "--params",
            "n_envs:4",
            "n_steps:5",
            "batch_size:10",
            "n_epochs:1",
            *TINY,
            "--env-kwargs",
            "n_areas:5",
            "-n",
            "40",
            "--out",
            str(out),
            "-v",
            "0",
        ]
    )
    assert rc == 0 and MaskablePPO.load(out).num_timesteps >= 40


def test_unknown_hyperparameter_is_rejected_and_nothing_written(tmp_path, capsys):
    out = tmp_path / "m.zip"
    rc = main(["train", "--algo", "reinforce", "--params", "learning_rat:0.1", "-n", "10", "--out", str(out)])
    assert rc == 2 and not out.exists()
    assert "learning_rat" in capsys.readouterr().err


def test_bad_overrides_and_paths():
    with pytest.raises(ValueError, match="key:value"):
        parse_overrides(["novalue"])
    with pytest.raises(ValueError, match="cannot resolve"):
        resolve_dotted("torch.optim.NoSuchOptimizer")
    assert resolve_dotted("torch.optim.Adam").__name__ == "Adam"
    with pytest.raises(ValueError, match="unknown algorithm"):
        build_model("dqn_typo", {})


def test_zoo_registration(tmp_path, monkeypatch):
    import rl_zoo3

    from rf_sb3.zoo import register

    register()
    assert rl_zoo3.ALGOS["reinforce"] is REINFORCE and rl_zoo3.ALGOS["ppo_mask"] is MaskablePPO
    from rl_zoo3.train import train

    argv = [
        "train",
        "--algo",
        "reinforce",
        "--env",
        "RouteFormer/CoverageRouting-v0",
        "-conf",
        str(DEFAULT_CONFIGS / "reinforce.yml"),
        "-n",
        "100",
        "-f",
        str(tmp_path),
        "--env-kwargs",
        "n_areas:5",
        "-params",
        "n_envs:4",
        "epoch_size:8",
        "policy_kwargs:dict(embed_dim=16, n_heads=2, n_layers=1)",
        "baseline_kwargs:dict(n_eval=4)",
        "--verbose",
        "0",
    ]
    monkeypatch.setattr(sys, "argv", argv)
    train()
    assert list((tmp_path / "reinforce").glob("*/RouteFormer-CoverageRouting-v0.zip"))
