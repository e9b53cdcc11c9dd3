"""``rf-sb3 train``, the YAML configs and the rl-zoo3 registration."""

from __future__ import annotations

import itertools
import sys

import numpy as np
import pytest
from sb3_contrib import MaskablePPO

from rf_sb3 import REINFORCE
from rf_sb3.cli import main
from rf_sb3.train_config import (
    DEFAULT_CONFIGS,
    build_model,
    deep_merge,
    load_config,
    parse_overrides,
    resolve_dotted,
)

TINY = ["policy_kwargs:{embed_dim: 16, n_attention_heads: 2, n_layers: 1}"]


@pytest.mark.parametrize("algo", ["reinforce", "ppo_mask"])
def test_shipped_configs_build(algo):
    config = load_config(DEFAULT_CONFIGS / f"{algo}.yml")
    config.update(n_envs=4, **parse_overrides(TINY))
    model, steps = build_model(algo, config, env_kwargs={"n_areas": 5})
    assert steps > 0
    assert isinstance(model, REINFORCE if algo == "reinforce" else MaskablePPO)
    assert model.get_env().num_envs == 4


@pytest.mark.parametrize("name", sorted(p.name for p in DEFAULT_CONFIGS.glob("reinforce*.yml")))
def test_every_reinforce_config_builds(name):
    """Every shipped REINFORCE config is valid: known keys, a buildable baseline, its env kwargs."""
    config = load_config(DEFAULT_CONFIGS / name)
    config.update(n_envs=64, **parse_overrides(TINY))
    model, _ = build_model("reinforce", config, env_kwargs={"n_areas": 5})
    assert isinstance(model, REINFORCE) and model.get_env().num_envs == 64
    assert model.learning_rate == config["learning_rate"]
    solved = tuple((config.get("env_kwargs") or {}).get("solved_heads", ()))
    assert tuple(model.player.solved_heads) == solved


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
        "policy_kwargs:dict(embed_dim=16, n_attention_heads=2, n_layers=1)",
        "baseline_kwargs:dict(n_eval=4)",
        "--verbose",
        "0",
    ]
    monkeypatch.setattr(sys, "argv", argv)
    train()
    assert list((tmp_path / "reinforce").glob("*/RouteFormer-CoverageRouting-v0.zip"))


# --------------------------------------------------------------------------- long runs
SMALL = [
    "--params",
    "n_envs:4",
    "epoch_size:8",
    "baseline_kwargs:{n_eval: 4}",
    *TINY,
    "--env-kwargs",
    "n_areas:5",
]
STEPS_PER_UPDATE = 4 * 5
UPDATES = 40


def train_argv(n: int, out: str, *extra: str) -> list[str]:
    """``rf-sb3 train`` of :data:`SMALL` for ``n`` steps into ``out``, then ``extra``."""
    return ["train", *SMALL, "-n", str(n), "--out", out, *extra]


def _reference_weights() -> dict:
    """The uninterrupted run, in-process, with the CLI's own model builder."""
    import torch as th

    config = deep_merge(load_config(DEFAULT_CONFIGS / "reinforce.yml"), parse_overrides(SMALL[1:5]))
    threads = th.get_num_threads()
    th.set_num_threads(1)
    try:
        model, _ = build_model("reinforce", config, env_kwargs={"n_areas": 5}, seed=0)
        model.learn(UPDATES * STEPS_PER_UPDATE)
    finally:
        th.set_num_threads(threads)
    return model.policy.state_dict()


def _start_training(log_dir, out):
    import os
    import subprocess
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    env = {**os.environ, "PYTHONPATH": str(root), "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "rf_sb3", "train", *SMALL, "-n", str(UPDATES * STEPS_PER_UPDATE)]
    cmd += ["--log-dir", str(log_dir), "--checkpoint-freq", "1", "--out", str(out), "-v", "0"]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def _wait_for_checkpoint(proc, folder):
    import time

    for _ in range(6000):  # up to ~10 minutes on a loaded machine; ends as soon as one exists
        if folder.is_dir() and any(p.name.endswith("_steps.zip") for p in folder.iterdir()):
            return
        assert proc.poll() is None, f"training ended before its first checkpoint: {proc.stderr.read()}"
        time.sleep(0.1)
    raise AssertionError("no checkpoint appeared")


@pytest.mark.slow
def test_killed_runs_resume_with_the_identical_next_updates(tmp_path):
    """A real ``rf-sb3 train`` subprocess is killed (SIGKILL) and stopped (SIGTERM) mid-run;
    ``--resume latest`` (skipping a truncated newer checkpoint) ends with the weights of the
    uninterrupted run, so every resumed update equals the one the first run would have made."""
    import signal

    import torch as th

    runs = {
        sig: (tmp_path / sig.name / "logs", tmp_path / sig.name / "m.zip")
        for sig in (signal.SIGKILL, signal.SIGTERM)
    }
    # one run at a time, each signalled as soon as its first checkpoint exists: run side by side,
    # the second run went on while the first was awaited and could be past `learn` (its default
    # signal handlers back) when its signal came (a flaky -15 in CI)
    procs, codes = {}, {}
    try:
        for sig, (log_dir, out) in runs.items():
            proc = procs[sig] = _start_training(log_dir, out)
            _wait_for_checkpoint(proc, log_dir / "checkpoints")
            assert proc.poll() is None, "the run finished before it could be interrupted"
            proc.send_signal(sig)
            codes[sig] = proc.wait(timeout=600)
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()
    assert codes[signal.SIGKILL] == -signal.SIGKILL
    term_err = procs[signal.SIGTERM].stderr.read()
    assert codes[signal.SIGTERM] == 128 + signal.SIGTERM, term_err
    assert "SIGTERM: stopped at" in term_err and "--resume latest" in term_err
    reference = _reference_weights()
    for sig, (log_dir, out) in runs.items():
        folder = log_dir / "checkpoints"
        steps = max(int(p.name.split("_")[1]) for p in folder.glob("reinforce_*_steps.zip"))
        assert 0 < steps < UPDATES * STEPS_PER_UPDATE and steps % STEPS_PER_UPDATE == 0
        assert not out.exists()  # an interrupted run does not write the final model
        if sig == signal.SIGKILL:  # a newer but truncated checkpoint must be skipped
            good = folder / f"reinforce_{steps}_steps.zip"
            (folder / "reinforce_99980_steps.zip").write_bytes(good.read_bytes()[: good.stat().st_size // 2])
        argv = ["train", *SMALL, "-n", str(UPDATES * STEPS_PER_UPDATE), "--log-dir", str(log_dir)]
        argv += ["--checkpoint-freq", "1", "--out", str(out), "--resume", "latest", "-v", "0"]
        threads = th.get_num_threads()
        th.set_num_threads(1)
        try:
            if sig == signal.SIGKILL:
                with pytest.warns(UserWarning, match="skipping unreadable checkpoint .*reinforce_99980"):
                    assert main(argv) == 0
            else:
                assert main(argv) == 0
        finally:
            th.set_num_threads(threads)
        resumed = REINFORCE.load(out)
        assert resumed.num_timesteps == UPDATES * STEPS_PER_UPDATE
        assert (log_dir / f"progress_from_{steps}.csv").is_file()  # the first part's log is kept
        for key, value in reference.items():
            assert th.equal(value, resumed.policy.state_dict()[key]), (sig.name, key)


def test_resume_a_saved_model_to_a_total(tmp_path, capsys):
    out = tmp_path / "m.zip"
    base = ["train", *SMALL, "--out", str(out), "-v", "1"]
    assert main([*base, "-n", "40"]) == 0
    assert main([*base, "-n", "100", "--resume", str(out)]) == 0
    text = capsys.readouterr().out
    assert f"resuming {out} at 40 env steps" in text
    assert REINFORCE.load(out).num_timesteps == 100
    assert main([*base, "-n", "60", "--resume", str(out)]) == 0  # already past the total
    assert "nothing to train" in capsys.readouterr().out


def test_rounding_to_whole_updates_is_reported(tmp_path, capsys):
    out = tmp_path / "m.zip"
    assert main(["train", *SMALL, "-n", "50", "--out", str(out), "-v", "1"]) == 0
    text = capsys.readouterr().out
    assert "-n 50 is not a whole number of updates (20 env steps each): training to 60 env steps" in text
    assert "after 60 env steps" in text


@pytest.mark.parametrize(
    ("flag", "message"),
    [
        (["--tensorboard"], "--tensorboard needs --log-dir"),
        (["--checkpoint-freq", "5"], "--checkpoint-freq needs --log-dir"),
        (["--checkpoint-minutes", "1"], "--checkpoint-minutes needs --log-dir"),
        (["--resume", "nowhere.zip"], "--resume: nowhere.zip does not exist"),
        (["--max-minutes", "0"], "--max-minutes must be positive"),
    ],
)
def test_dependent_options_are_rejected(tmp_path, capsys, flag, message):
    out = tmp_path / "m.zip"
    assert main(["train", *SMALL, "-n", "20", "--out", str(out), *flag]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_missing_tensorboard_is_one_line(tmp_path, capsys, monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "tensorboard" else real(name, *a)
    )
    rc = main(train_argv(20, str(tmp_path / "m.zip"), "--log-dir", str(tmp_path), "--tensorboard"))
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1
    assert "pip install 'rf-sb3[tensorboard]'" in err


def test_resume_latest_without_checkpoints_says_where_it_looked(tmp_path, capsys):
    rc = main(["train", *SMALL, "-n", "20", "--log-dir", str(tmp_path / "logs"), "--resume", "latest"])
    assert rc == 2 and "checkpoint folder" in capsys.readouterr().err


def test_sigterm_without_log_dir_saves_next_to_out(tmp_path, monkeypatch):
    """In-process: SIGTERM during training writes ``<out stem>_<steps>_steps.zip`` beside ``--out``
    and returns 143; the previous SIGTERM handler is back afterwards."""
    import os
    import signal

    import stable_baselines3.common.callbacks as sb3_callbacks

    class KillAtFirstStep(sb3_callbacks.BaseCallback):
        def _on_step(self):
            if self.n_calls == 1:
                os.kill(os.getpid(), signal.SIGTERM)
            return True

    before = signal.getsignal(signal.SIGTERM)
    out = tmp_path / "m.zip"
    original = REINFORCE.learn

    def learn(self, *args, callback=None, **kwargs):
        return original(self, *args, callback=[*callback, KillAtFirstStep()], **kwargs)

    monkeypatch.setattr(REINFORCE, "learn", learn)
    rc = main(["train", *SMALL, "-n", "400", "--out", str(out), "-v", "0"])
    assert rc == 128 + signal.SIGTERM
    assert signal.getsignal(signal.SIGTERM) is before
    assert not out.exists()
    saved = tmp_path / "m_20_steps.zip"  # the update in progress was finished, then saved
    assert saved.is_file() and REINFORCE.load(saved).num_timesteps == 20


@pytest.mark.parametrize("umask", [0o022, 0o027])
def test_written_files_follow_the_umask(tmp_path, umask):
    import os

    old = os.umask(umask)
    try:
        out = tmp_path / "m.zip"
        assert (
            main(
                train_argv(
                    20, str(out), "--log-dir", str(tmp_path / "l"), "--checkpoint-freq", "1", "-v", "0"
                )
            )
            == 0
        )
    finally:
        os.umask(old)
    for path in (out, tmp_path / "l" / "checkpoints" / "reinforce_20_steps.zip"):
        assert path.stat().st_mode & 0o777 == 0o666 & ~umask, path


def test_params_merge_deeply_in_train_and_tune():
    import tuning.params
    from rf_sb3.train_config import deep_merge as train_merge

    assert tuning.params.deep_merge is train_merge  # one rule for both commands
    base = load_config(DEFAULT_CONFIGS / "reinforce.yml")
    merged = deep_merge(base, parse_overrides(["policy_kwargs:{embed_dim: 64}", "baseline_kwargs.alpha:0.1"]))
    assert merged["policy_kwargs"] == {**base["policy_kwargs"], "embed_dim": 64}
    assert merged["baseline_kwargs"] == {**base["baseline_kwargs"], "alpha": 0.1}
    assert parse_overrides(["a.b:1", "a.c:[2, 3]", "a:{d: x}"]) == {"a": {"b": 1, "c": [2, 3], "d": "x"}}
    with pytest.raises(ValueError, match=r"a\.\.b:1"):
        parse_overrides(["a..b:1"])


def test_exponent_floats_without_a_dot_are_floats(tmp_path):
    """``learning_rate:3e-6`` is a float (YAML 1.2), in overrides and in config files; YAML 1.1's
    loader read it as the string '3e-6', which SB3 rejected as a learning-rate schedule."""
    got = parse_overrides(
        ["learning_rate:3e-6", "a:1E+3", "b:-2.5e-1", "c:7", "d:.5", "e:1e3x", "f:'1e-3'", "g:1.5e5"]
    )
    assert got == {
        "learning_rate": 3e-6,
        "a": 1000.0,
        "b": -0.25,
        "c": 7,
        "d": 0.5,
        "e": "1e3x",
        "f": "1e-3",
        "g": 150000.0,
    }
    assert isinstance(got["learning_rate"], float) and isinstance(got["c"], int)
    path = tmp_path / "conf.yml"
    path.write_text("RouteFormer/CoverageRouting-v0:\n  learning_rate: 1e-4\n  n_envs: 4\n")
    assert load_config(path) == {"learning_rate": 1e-4, "n_envs": 4}


def test_train_params_keep_the_other_policy_kwargs(tmp_path):
    out = tmp_path / "m.zip"
    assert (
        main(
            [
                "train",
                *SMALL[:-2],
                "policy_kwargs:{embed_dim: 8}",
                *SMALL[-2:],
                "-n",
                "20",
                "--out",
                str(out),
                "-v",
                "0",
            ]
        )
        == 0
    )
    kwargs = REINFORCE.load(out).policy_kwargs
    assert kwargs["embed_dim"] == 8 and kwargs["n_attention_heads"] == 2 and kwargs["n_layers"] == 1
    assert kwargs["tanh_clip"] == 10.0  # from the YAML, not dropped by the override


def test_ppo_mask_logs_episode_statistics(tmp_path):
    import csv

    args = ["train", "--algo", "ppo_mask", "--params", "n_envs:4", "n_steps:5", "batch_size:10", "n_epochs:1"]
    args += [*TINY, "--env-kwargs", "n_areas:5", "-n", "40", "--out", str(tmp_path / "p.zip")]
    assert main([*args, "--log-dir", str(tmp_path / "logs"), "-v", "0"]) == 0
    with open(tmp_path / "logs" / "progress.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert rows and float(rows[-1]["rollout/ep_len_mean"]) == 5.0
    assert float(rows[-1]["rollout/ep_rew_mean"]) < 0.0


def test_progress_flag_shows_sb3_progress_bar(tmp_path, progress_bars):
    assert main(["train", *SMALL, "-n", "40", "--out", str(tmp_path / "m.zip"), "--progress", "-v", "0"]) == 0
    assert len(progress_bars) == 1 and progress_bars[0].total == 40 and progress_bars[0].n == 40


def test_progress_bar_total_is_the_rounded_number_of_steps(tmp_path, progress_bars):
    """-n 30 trains to 40 (two updates of 20): the bar ended at 40/30 before."""
    assert main(["train", *SMALL, "-n", "30", "--out", str(tmp_path / "m.zip"), "--progress", "-v", "0"]) == 0
    assert len(progress_bars) == 1 and progress_bars[0].total == 40 and progress_bars[0].n == 40


def test_checkpoints_are_pruned_by_default_across_calls(tmp_path):
    logs = tmp_path / "logs"
    out = str(tmp_path / "m.zip")
    every = ["--log-dir", str(logs), "--checkpoint-freq", "1", "-v", "0"]
    assert main(train_argv(4 * STEPS_PER_UPDATE, out, *every)) == 0
    steps = lambda: sorted(int(p.name.split("_")[1]) for p in (logs / "checkpoints").glob("*.zip"))  # noqa: E731
    assert steps() == [20, 40, 60, 80]
    assert main(train_argv(7 * STEPS_PER_UPDATE, out, *every, "--resume", "latest")) == 0
    assert steps() == [60, 80, 100, 120, 140]  # the newest 5 (the default), the first call's included
    assert (
        main(train_argv(8 * STEPS_PER_UPDATE, out, *every, "--resume", "latest", "--keep-checkpoints", "0"))
        == 0
    )
    assert steps() == [60, 80, 100, 120, 140, 160]  # 0: keep all


def test_help_shows_the_defaults(capsys):
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "n_timesteps, reinforce: 256,000,000" in text
    assert "(default: models/routeformer.zip)" in text and "(default: 0)" in text


def test_ppo_mask_resumes_to_a_total(tmp_path, capsys):
    out = tmp_path / "p.zip"
    args = ["train", "--algo", "ppo_mask", "--params", "n_envs:4", "n_steps:5", "batch_size:10", "n_epochs:1"]
    args += [*TINY, "--env-kwargs", "n_areas:5", "--out", str(out), "-v", "1"]
    assert main([*args, "-n", "20"]) == 0
    assert main([*args, "-n", "50", "--resume", str(out)]) == 0
    assert (
        "-n 50 is not a whole number of updates (20 env steps each): training to 60"
        in capsys.readouterr().out
    )
    assert MaskablePPO.load(out).num_timesteps == 60


def test_max_minutes_ends_with_a_saved_model(tmp_path, capsys):
    out = tmp_path / "m.zip"
    assert main(["train", *SMALL, "-n", "100000", "--max-minutes", "1e-9", "--out", str(out), "-v", "1"]) == 0
    assert "after 20 env steps (time budget of 1e-09 min reached)" in capsys.readouterr().out
    assert REINFORCE.load(out).num_timesteps == 20  # the first update completes, then it stops


def test_warm_start_from_the_command_line(tmp_path):
    first = tmp_path / "a.zip"
    assert main(["train", *SMALL, "-n", "40", "--out", str(first), "-v", "0"]) == 0
    second = tmp_path / "b.zip"
    argv = [
        "train",
        *SMALL[:-2],
        f"init_from:{first}",
        *SMALL[-2:],
        "-n",
        "20",
        "--out",
        str(second),
        "-v",
        "0",
    ]
    assert main(argv) == 0
    import torch as th

    warm, source = REINFORCE.load(second), REINFORCE.load(first)
    assert warm.num_timesteps == 20
    frozen = warm.baseline.policy.state_dict()  # no epoch end yet: still the loaded weights
    assert all(th.equal(frozen[k], v) for k, v in source.policy.state_dict().items())


def test_resume_of_another_algorithm_or_env_is_one_clear_error(tmp_path, capsys):
    out = tmp_path / "m.zip"
    assert main(["train", *SMALL, "-n", "20", "--out", str(out), "-v", "0"]) == 0
    ppo = [
        "train",
        "--algo",
        "ppo_mask",
        "--params",
        "n_envs:4",
        "n_steps:5",
        *TINY,
        "--env-kwargs",
        "n_areas:5",
    ]
    assert main([*ppo, "-n", "40", "--resume", str(out), "--out", str(tmp_path / "p.zip")]) == 2
    err = capsys.readouterr().err
    assert f"cannot load {out} as a MaskablePPO model" in err
    assert "saved by another algorithm (REINFORCE" in err and "invalid object name" not in err
    bigger = [
        "train",
        *SMALL[:-1],
        "n_areas:6",
        "-n",
        "40",
        "--resume",
        str(out),
        "--out",
        str(tmp_path / "q.zip"),
    ]
    assert main(bigger) == 2
    err = capsys.readouterr().err
    assert f"cannot load {out} as a REINFORCE model" in err
    # one short line naming what differs, not SB3's dump of both observation spaces
    assert len(err.strip().splitlines()) == 1 and len(err) < 500
    assert "area_mask (5,) there, (6,) here" in err and "Dict(" not in err


def test_tensorboard_logs_when_installed(tmp_path):
    pytest.importorskip("tensorboard")
    logs = tmp_path / "logs"
    assert (
        main(train_argv(20, str(tmp_path / "m.zip"), "--log-dir", str(logs), "--tensorboard", "-v", "0")) == 0
    )
    assert list(logs.glob("events.out.tfevents.*"))


def test_a_checkpoint_saved_before_multibinary_masks_resumes(tmp_path):
    """Checkpoints of the previous version declared the 0/1 keys as int8 boxes; they still resume."""
    from gymnasium import spaces

    config = {**load_config(None, algo="reinforce"), **parse_overrides(["n_envs:4", *TINY])}
    model, _ = build_model("reinforce", config, env_kwargs={"n_areas": 5})
    legacy = {
        k: spaces.Box(0, 1, v.shape, np.int8) if isinstance(v, spaces.MultiBinary) else v
        for k, v in model.observation_space.spaces.items()
    }
    assert any(isinstance(v, spaces.MultiBinary) for v in model.observation_space.spaces.values())
    model.observation_space = spaces.Dict(legacy)
    old = tmp_path / "old.zip"
    model.save(old)
    with pytest.raises(ValueError, match="Observation spaces do not match"):
        REINFORCE.load(old, env=build_model("reinforce", config, env_kwargs={"n_areas": 5})[0].get_env())
    resumed, _ = build_model("reinforce", config, env_kwargs={"n_areas": 5}, load_path=old)
    assert isinstance(resumed.observation_space["area_mask"], spaces.MultiBinary)


def test_linear_schedule_strings_decay_the_learning_rate(tmp_path, capsys):
    """rl-zoo's ``lin_<float>``: the learning rate falls linearly to 0 over ``-n`` steps, is logged
    as it falls, and the saved model loads with the schedule; a malformed schedule names its key."""
    import csv

    from stable_baselines3.common.utils import LinearSchedule

    from rf_sb3.train_config import algorithm_class, split_config

    _, kwargs = split_config(
        algorithm_class("ppo_mask"), {"learning_rate": "lin_4e-4", "clip_range": "lin_0.2"}
    )
    schedule = kwargs["learning_rate"]
    assert isinstance(schedule, LinearSchedule) and isinstance(kwargs["clip_range"], LinearSchedule)
    assert schedule(1.0) == pytest.approx(4e-4) and schedule(0.25) == pytest.approx(1e-4)
    assert kwargs["clip_range"](0.5) == pytest.approx(0.1)
    assert split_config(algorithm_class("imitation"), {"learning_rate": 3e-4})[1] == {"learning_rate": 3e-4}
    for bad in ("lin_", "lin_abc", "lin_-1e-3", "lin_nan", "exp_1e-3"):
        with pytest.raises(ValueError, match=rf"learning_rate: '{bad}' is not a schedule"):
            split_config(algorithm_class("reinforce"), {"learning_rate": bad})
    out = tmp_path / "m.zip"
    argv = ["train", *SMALL[:1], "learning_rate:lin_1e-3", *SMALL[1:], "-n", "1000", "--out", str(out)]
    assert main([*argv, "--log-dir", str(tmp_path / "logs"), "-v", "0"]) == 0
    with open(tmp_path / "logs" / "progress.csv") as f:
        rates = [float(row["train/learning_rate"]) for row in csv.DictReader(f) if row["train/learning_rate"]]
    assert len(rates) >= 2 and rates[0] <= 1e-3 and all(b < a for a, b in itertools.pairwise(rates))
    assert REINFORCE.load(out).lr_schedule(0.5) == pytest.approx(5e-4)
