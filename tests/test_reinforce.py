"""REINFORCE: learning, baselines, the rollout replacement test, save/load/continue, callbacks."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, EvalCallback

import envs
from envs.vec_env import CoverageRoutingVecEnv
from rf_sb3 import REINFORCE
from rf_sb3.algos.baseline_stats import ExponentialMean, rollout_should_replace
from rf_sb3.algos.baselines import RolloutBaseline
from rf_sb3.policy import EpisodePlayer

TINY = dict(embed_dim=32, n_attention_heads=4, n_layers=2)


def make_algo(baseline: str = "rollout", num_envs: int = 16, n_areas: int = 6, **kwargs) -> REINFORCE:
    env = CoverageRoutingVecEnv(num_envs, n_areas=n_areas, seed=0, cost_model=kwargs.pop("cost_model", None))
    kwargs.setdefault("epoch_size", 4 * (num_envs // kwargs.get("_rollouts", 1)))
    kwargs.pop("_rollouts", None)
    return REINFORCE("RouteFormerPolicy", env, baseline=baseline, policy_kwargs=TINY, seed=0, **kwargs)


# --------------------------------------------------------------------------- statistics
def test_t_test_replaces_only_when_significantly_better():
    rng = np.random.default_rng(0)
    base = rng.uniform(3.0, 4.0, size=200)
    assert rollout_should_replace(base - 0.05 + rng.normal(0, 0.01, 200), base)  # clearly better
    assert not rollout_should_replace(base + 0.05, base)  # worse
    assert not rollout_should_replace(base + rng.normal(0, 0.5, 200), base)  # noise only
    tiny = base - 0.001 + rng.normal(0, 0.5, 200)  # lower mean but not significant
    assert tiny.mean() < base.mean() and not rollout_should_replace(tiny, base)
    assert rollout_should_replace(base - 0.1, base)  # constant improvement, zero variance
    with pytest.raises(ValueError, match="equal 1-D shapes"):
        rollout_should_replace(base[:10], base)


def test_exponential_mean():
    m = ExponentialMean(0.8)
    assert m.update(np.array([10.0])) == 10.0
    assert m.update(np.array([0.0])) == pytest.approx(8.0)
    with pytest.raises(ValueError, match="beta"):
        ExponentialMean(1.0)


def test_rollout_replacement_draws_a_new_eval_set(monkeypatch):
    algo = make_algo("rollout", baseline_kwargs={"n_eval": 16, "warmup_epochs": 0})
    bl = algo.baseline
    assert isinstance(bl, RolloutBaseline)
    bl._ensure_eval_set()
    first_set = bl.eval_missions
    # Candidate no better: nothing changes.
    monkeypatch.setattr(EpisodePlayer, "greedy_costs", lambda self, missions: np.full(len(missions), 5.0))
    bl.eval_costs = np.full(16, 5.0)
    logs = bl.epoch_end()
    assert logs["baseline/replaced"] == 0.0 and bl.eval_missions is first_set
    # Candidate significantly better: the baseline copies the policy and draws a new set.
    with th.no_grad():
        for p in algo.policy.parameters():
            p.add_(0.01)
    rng = np.random.default_rng(1)
    bl.eval_costs = 5.0 + rng.uniform(0.5, 1.0, 16)
    logs = bl.epoch_end()
    assert logs["baseline/replaced"] == 1.0 and bl.replacements == 1
    assert bl.eval_missions is not first_set
    assert not all(a == b for a, b in zip(bl.eval_missions, first_set))
    for p, q in zip(bl.policy.parameters(), algo.policy.parameters()):
        assert th.equal(p, q)


# ------------------------------------------------------------------------------ learning
@pytest.mark.parametrize("baseline", ["rollout", "critic", "shared", "exponential", "none"])
def test_each_baseline_runs(baseline):
    kwargs = {"baseline_kwargs": {"n_rollouts": 4}, "_rollouts": 4} if baseline == "shared" else {}
    if baseline == "rollout":
        kwargs = {"baseline_kwargs": {"n_eval": 16}}
    algo = make_algo(baseline, **kwargs)
    before = [p.detach().clone() for p in algo.policy.parameters()]
    algo.learn(total_timesteps=6 * 16 * 5)
    assert algo.num_timesteps == 6 * 16 * 5
    assert algo._n_updates == 5
    changed = any(not th.equal(a, b) for a, b in zip(before, algo.policy.parameters()))
    assert changed
    assert np.isfinite(algo._train_logs["train/loss"])


def test_tiny_run_lowers_greedy_cost():
    """TSP mode (areas as points) on n = 6: 3,200 missions with the rollout baseline must beat the
    initial policy by 5 % on a fixed evaluation set (measured: 2.48 -> about 2.25; optimum 2.14)."""
    algo = make_algo(
        "rollout",
        num_envs=64,
        cost_model="tsp",
        learning_rate=1e-3,
        epoch_size=640,
        baseline_kwargs={"n_eval": 64},
    )
    evalset = envs.make_missions("paper", 6, 64, seed=123)
    before = algo.greedy_costs(algo.policy, evalset).mean()
    algo.learn(total_timesteps=6 * 64 * 50)
    after = algo.greedy_costs(algo.policy, evalset).mean()
    assert after < 0.95 * before, (before, after)


# ----------------------------------------------------------------------------- save/load
def test_save_load_continue_gives_the_same_update(tmp_path):
    algo = make_algo("rollout", baseline_kwargs={"n_eval": 16, "warmup_epochs": 0}, epoch_size=32)
    algo.learn(total_timesteps=6 * 16 * 2)  # one epoch: the evaluation set exists
    assert algo.baseline.eval_missions is not None
    path = tmp_path / "model.zip"
    algo.save(path)
    algo.learn(total_timesteps=6 * 16 * 1, reset_num_timesteps=False)
    expected = [p.detach().clone() for p in algo.policy.parameters()]

    env = CoverageRoutingVecEnv(16, n_areas=6, seed=0)
    loaded = REINFORCE.load(path, env=env)
    assert loaded.baseline.eval_missions is not None
    np.testing.assert_array_equal(loaded.baseline.eval_costs, algo.baseline.eval_costs)
    loaded.learn(total_timesteps=6 * 16 * 1, reset_num_timesteps=False)
    for a, b in zip(expected, loaded.policy.parameters()):
        th.testing.assert_close(a, b)


def test_load_restores_baseline_state(tmp_path):
    algo = make_algo("critic")
    algo.learn(total_timesteps=6 * 16 * 2)
    algo.save(tmp_path / "m.zip")
    loaded = REINFORCE.load(tmp_path / "m.zip", env=CoverageRoutingVecEnv(16, n_areas=6, seed=0))
    for a, b in zip(algo.baseline.critic.parameters(), loaded.baseline.critic.parameters()):
        th.testing.assert_close(a, b)
    assert loaded.baseline.optimizer.state_dict()["state"]


# ----------------------------------------------------------------------------- callbacks
class Recorder(BaseCallback):
    def __init__(self):
        super().__init__()
        self.calls: list[str] = []

    def _on_training_start(self):
        self.calls.append("training_start")

    def _on_rollout_start(self):
        self.calls.append("rollout_start")

    def _on_step(self):
        self.calls.append("step")
        return True

    def _on_rollout_end(self):
        self.calls.append("rollout_end")

    def _on_training_end(self):
        self.calls.append("training_end")


class StopAfter(BaseCallback):
    def __init__(self, n: int):
        super().__init__()
        self.n = n

    def _on_step(self):
        return self.n_calls < self.n


def test_callbacks_are_called_in_order():
    algo = make_algo("exponential")
    rec = Recorder()
    algo.learn(total_timesteps=6 * 16 * 2, callback=rec)
    episode = ["rollout_start"] + ["step"] * 6 + ["rollout_end"]
    assert rec.calls == ["training_start", *episode, *episode, "training_end"]


def test_callback_can_stop_training():
    algo = make_algo("none")
    algo.learn(total_timesteps=6 * 16 * 10, callback=CallbackList([StopAfter(9)]))
    assert algo.num_timesteps == 9 * 16
    assert algo._n_updates == 1


def test_eval_callback_gives_valid_plans():
    algo = make_algo("none")
    eval_env = CoverageRoutingVecEnv(4, n_areas=6, seed=5)
    plans: list = []

    def grab(locals_, globals_):
        for info, done in zip(locals_["infos"], locals_["dones"]):
            if done and "plan" in info:
                plans.append((info["mission"], info["plan"]))

    class EvalWithPlans(EvalCallback):
        def _on_step(self):
            if self.eval_freq > 0 and self.n_calls % self.eval_freq == 0:
                from stable_baselines3.common.evaluation import evaluate_policy

                evaluate_policy(self.model, self.eval_env, n_eval_episodes=4, callback=grab)
            return True

    algo.learn(total_timesteps=6 * 16 * 2, callback=EvalWithPlans(eval_env, eval_freq=6, verbose=0))
    assert len(plans) >= 4
    for mission, plan in plans:
        assert sorted(plan.order.tolist()) == list(range(mission.n_areas))
        assert envs.plan_cost(mission, plan) == pytest.approx(plan.cost)


# ---------------------------------------------------------------------------- SB3 hygiene
def test_conflicting_batch_size_raises():
    env = CoverageRoutingVecEnv(8, n_areas=5, seed=0)
    with pytest.raises(ValueError, match=r"batch_size=3 conflicts with the env: 8 env rows"):
        REINFORCE("RouteFormerPolicy", env, batch_size=3, policy_kwargs=TINY)
    assert REINFORCE("RouteFormerPolicy", env, batch_size=8, policy_kwargs=TINY).batch_size == 8
    assert REINFORCE("RouteFormerPolicy", env, policy_kwargs=TINY).batch_size == 8


def _capture_format():
    from stable_baselines3.common.logger import KVWriter

    class Capture(KVWriter):
        """A logger output format keeping every dumped row."""

        def __init__(self):
            self.rows: list[dict] = []

        def write(self, key_values, key_excluded, step=0):
            self.rows.append(dict(key_values))

        def close(self):
            pass

    return Capture()


def _capturing(algo: REINFORCE):
    from stable_baselines3.common.logger import Logger

    out = _capture_format()
    algo.set_logger(Logger(None, [out]))
    return out


STANDARD_KEYS = {
    "rollout/ep_rew_mean",
    "rollout/ep_len_mean",
    "time/fps",
    "time/time_elapsed",
    "time/total_timesteps",
    "train/entropy_loss",
    "train/value_loss",
    "train/learning_rate",
    "train/n_updates",
}


@pytest.mark.parametrize("baseline", ["rollout", "critic"])
def test_standard_logger_keys(baseline):
    algo = make_algo(baseline, baseline_kwargs={"n_eval": 16} if baseline == "rollout" else {})
    out = _capturing(algo)
    algo.learn(6 * 16 * 2, log_interval=1)
    assert len(out.rows) == 2
    row = out.rows[-1]
    assert STANDARD_KEYS <= set(row), STANDARD_KEYS - set(row)
    assert row["rollout/ep_len_mean"] == 6 and row["rollout/ep_rew_mean"] < 0
    assert row["train/entropy_loss"] == pytest.approx(-row["train/entropy"])
    assert row["train/n_updates"] == 2
    if baseline == "critic":
        assert "train/critic_loss" in row  # ours stay beside SB3's


def test_log_interval_and_eval_freq_count_updates_not_epochs():
    val = envs.make_missions("paper", 6, 8, seed=3)
    algo = make_algo("exponential", epoch_size=16 * 100, val_missions=val, eval_freq=3)
    out = _capturing(algo)
    algo.learn(6 * 16 * 7, log_interval=2)  # 7 updates, far from an epoch end
    steps = [row["train/n_updates"] for row in out.rows]
    assert steps == [2, 4, 6, 7]  # every 2 updates, and once at the end
    with_eval = [row["train/n_updates"] for row in out.rows if "eval/val_cost" in row]
    assert with_eval == [4, 6]  # validated at updates 3 and 6, dumped with the next rows
    with pytest.raises(ValueError, match="eval_freq"):
        make_algo("none", eval_freq=0)


def test_max_minutes_stops_after_a_whole_update():
    algo = make_algo("none")
    algo.learn(6 * 16 * 50, max_minutes=1e-9)  # spent at once: the first update still completes
    assert algo._n_updates == 1 and algo.num_timesteps == 6 * 16


def test_progress_bar_counts_every_env_step(progress_bars):
    make_algo("none").learn(6 * 16 * 2, progress_bar=True)
    assert len(progress_bars) == 1 and progress_bars[0].total == progress_bars[0].n == 6 * 16 * 2


def test_warm_start_resets_the_rollout_baseline_to_the_loaded_policy(tmp_path):
    trained = make_algo("rollout", baseline_kwargs={"n_eval": 16})
    trained.learn(6 * 16 * 2)
    trained.save(tmp_path / "trained.zip")
    weights = {k: v.clone() for k, v in trained.policy.state_dict().items()}

    warm = make_algo("rollout", baseline_kwargs={"n_eval": 16}, init_from=tmp_path / "trained.zip")
    for key, value in weights.items():
        assert th.equal(warm.policy.state_dict()[key], value)
        assert th.equal(warm.baseline.policy.state_dict()[key], value), key

    # set_parameters with policy weights only does the same on an existing model
    other = make_algo("rollout", baseline_kwargs={"n_eval": 16})
    other.set_parameters({"policy": trained.policy.state_dict()}, exact_match=False)
    for key, value in weights.items():
        assert th.equal(other.baseline.policy.state_dict()[key], value), key
    with pytest.raises(ValueError, match=r"init_from: .*nothing\.zip does not exist"):
        make_algo("none", init_from=tmp_path / "nothing.zip")


def test_saved_missions_are_arrays_not_pickled_objects(tmp_path):
    import base64
    import json
    import zipfile

    val = envs.make_missions("paper", 6, 4, seed=7)
    algo = make_algo(
        "rollout", baseline_kwargs={"n_eval": 16, "warmup_epochs": 0}, epoch_size=16, val_missions=val
    )
    algo.learn(6 * 16)  # one epoch: the rollout baseline holds its evaluation missions
    algo.save(tmp_path / "m.zip")
    with zipfile.ZipFile(tmp_path / "m.zip") as zf:
        data = json.loads(zf.read("data"))
    blobs = [v[":serialized:"] for v in data.values() if isinstance(v, dict) and ":serialized:" in v]
    assert blobs and not any(b"envs.mission" in base64.b64decode(b) for b in blobs)
    assert isinstance(algo.val_missions[0], envs.Mission)  # the live model is unchanged
    loaded = REINFORCE.load(tmp_path / "m.zip", env=CoverageRoutingVecEnv(16, n_areas=6, seed=0))
    assert loaded.val_missions == val
    assert loaded.baseline.eval_missions == algo.baseline.eval_missions


@pytest.mark.parametrize("algo", ["REINFORCE", "Imitation"])
def test_another_env_id_is_a_clear_error(algo):
    import rf_sb3

    with pytest.raises(ValueError, match=f"{algo} builds its batched env only for 'RouteFormer/"):
        getattr(rf_sb3, algo)("RouteFormerPolicy", "CartPole-v1")
