"""rl-baselines3-zoo, the whole loop: ``python -m rf_sb3.zoo train|enjoy|optimize`` with tiny budgets."""

from __future__ import annotations

import csv

import matplotlib
import pytest
import torch
import yaml

pytest.importorskip("rl_zoo3")

from rf_sb3.zoo import convert_params, main, register

matplotlib.use("Agg")  # enjoy renders with render_mode="human": drawn, not shown
torch.set_num_threads(1)
ENV = "RouteFormer/CoverageRouting-v0"
TINY_POLICY = {"embed_dim": 16, "n_attention_heads": 2, "n_layers": 1}


def _yaml(path, **entry) -> str:
    path.write_text(yaml.safe_dump({ENV: entry}))
    return str(path)


def test_registration_adds_algorithms_and_samplers():
    import rl_zoo3
    from rl_zoo3.hyperparams_opt import HYPERPARAMS_CONVERTER, HYPERPARAMS_SAMPLER

    register()
    assert {"reinforce", "ppo_mask"} <= set(rl_zoo3.ALGOS)
    assert {"reinforce", "ppo_mask"} <= set(HYPERPARAMS_SAMPLER) & set(HYPERPARAMS_CONVERTER)
    assert convert_params({"policy_kwargs.embed_dim": 32, "n_envs": 8, "learning_rate": 1e-3}) == {
        "policy_kwargs": {"embed_dim": 32},
        "learning_rate": 1e-3,
    }


def test_train_with_yaml_env_kwargs_and_eval_freq_then_enjoy_with_rendering(tmp_path, capsys):
    # REINFORCE_ENTRY has n_areas 5 != the env's default 20: the eval env must get it too
    conf = _yaml(tmp_path / "r.yml", **REINFORCE_ENTRY)
    logs = tmp_path / "logs"
    argv = ["--algo", "reinforce", "--env", ENV, "-f", str(logs), "--verbose", "0", "--seed", "0"]
    main(["train", *argv, "-conf", conf, "--eval-freq", "50", "--eval-episodes", "2"])
    run = logs / "reinforce" / "RouteFormer-CoverageRouting-v0_1"
    assert (run / "RouteFormer-CoverageRouting-v0.zip").is_file()
    assert (run / "evaluations.npz").is_file()  # the eval callback ran on a 5-area eval env
    capsys.readouterr()
    main(["enjoy", *argv[:-4], "-n", "12", "--verbose", "1"])  # renders (no --no-render)
    out = capsys.readouterr().out
    assert "Episode Reward" in out and "Episode Length 5" in out


REINFORCE_ENTRY = dict(
    n_envs=4,
    n_timesteps=100,
    policy="RouteFormerPolicy",
    epoch_size=8,
    baseline="rollout",
    baseline_kwargs={"n_eval": 4},
    env_kwargs={"n_areas": 5},
    policy_kwargs=TINY_POLICY,
)
PPO_MASK_ENTRY = dict(
    n_envs=4,
    n_timesteps=100,
    policy="RouteFormerPolicy",
    n_steps=5,
    batch_size=20,
    n_epochs=1,
    normalize=True,  # masks are MultiBinary: VecNormalize gets norm_obs_keys, masks stay exact
    env_kwargs={"n_areas": 5},
    policy_kwargs=TINY_POLICY,
)


@pytest.mark.parametrize(
    ("algo", "entry", "n_trials"),
    [("ppo_mask", PPO_MASK_ENTRY, 2), ("reinforce", REINFORCE_ENTRY, 4)],  # seed 1 draws a shared baseline
    ids=["ppo_mask-normalize", "reinforce"],
)
def test_optimize(tmp_path, algo, entry, n_trials):
    conf = _yaml(tmp_path / "c.yml", **entry)
    logs = tmp_path / "logs"
    main(
        [
            "optimize",
            *["--algo", algo, "--env", ENV, "-conf", conf, "-f", str(logs), "-n", "100"],
            *["--n-trials", str(n_trials), "--n-evaluations", "1", "--sampler", "random", "--pruner", "none"],
            *["--eval-episodes", "2", "--verbose", "0", "--seed", "1"],
        ]
    )
    (report,) = (logs / algo).glob("report_*.csv")
    rows = list(csv.DictReader(report.open()))
    assert len(rows) == n_trials and all(r["state"] == "COMPLETE" for r in rows)
    assert all(float(r["value"]) < 0 for r in rows)  # mean episode reward = -plan_cost
    if algo == "reinforce":  # its n_rollouts was fitted to n_envs=4 (rl-zoo does not multiply the envs)
        assert "shared" in {r["params_baseline"] for r in rows}
