"""Imitation: teacher-forced learning on solver labels, label sources (inline, background, file),
save/load/resume, warm start of REINFORCE, clear errors."""

from __future__ import annotations

import multiprocessing as mp

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

from envs import CoverageRoutingEnv, plan_cost
from envs.vec_env import CoverageRoutingVecEnv
from rf_sb3 import REINFORCE, Imitation
from rf_sb3.algos import init_policy_from
from rf_sb3.algos.labels import FileLabels, SolverLabels, generate_labels, load_labels, save_labels
from rf_sb3.cli import main
from rf_sb3.policy import to_tensors
from rf_sb3.train_config import build_model, load_config

TINY = dict(embed_dim=16, n_attention_heads=2, n_layers=2)
N = 5


def make_algo(num_envs: int = 8, **kwargs) -> Imitation:
    env = CoverageRoutingVecEnv(num_envs, n_areas=N, seed=0)
    kwargs.setdefault("n_workers", 0)
    kwargs.setdefault("val_missions", 8)
    kwargs.setdefault("eval_freq", 0)
    return Imitation("RouteFormerPolicy", env, policy_kwargs=TINY, seed=0, **kwargs)


def labels_file(tmp_path, count: int = 16, seed: int = 3):
    source = SolverLabels(n_areas=N, batch_size=8, seed=seed)
    labels = generate_labels(source, count)
    path = tmp_path / "labels.npz"
    save_labels(path, labels, sweep_width=0.01, cost_model="transit")
    return path, labels


# --------------------------------------------------------------------------- learning
def test_loss_decreases_on_a_fixed_label_set(tmp_path):
    path, labels = labels_file(tmp_path, count=16)
    algo = make_algo(label_file=str(path), learning_rate=3e-3, rotate=False)
    fixed = labels.select(np.arange(8))
    with th.no_grad():
        before = -algo.teacher_forced(fixed, 0.01)[0].mean().item()
    algo.learn(60 * 8 * N)
    with th.no_grad():
        after = -algo.teacher_forced(fixed, 0.01)[0].mean().item()
    assert algo._n_updates == 60 and algo._label_position == 60
    assert after < 0.7 * before, (before, after)


def test_teacher_forced_log_prob_equals_env_stepped_log_prob(tmp_path):
    _, labels = labels_file(tmp_path, count=4)
    algo = make_algo()
    algo.policy.set_training_mode(False)
    with th.no_grad():
        lp, costs = algo.teacher_forced(labels, 0.01)
    actions = labels.actions()
    for b, m in enumerate(labels.missions(0.01)):
        env = CoverageRoutingEnv(n_areas=N, max_areas=N)
        obs, _ = env.reset(options={"mission": m})
        total = 0.0
        for t in range(N):
            with th.no_grad():
                dist = algo.policy.get_distribution(
                    to_tensors({k: v[None] for k, v in obs.items()}), action_masks=env.action_masks()[None]
                )
                total += dist.log_prob(th.as_tensor(actions[b : b + 1, t])).item()
            obs, _, term, _, info = env.step(actions[b, t])
        assert term and total == pytest.approx(lp[b].item(), abs=1e-4)
        assert info["plan"].cost == pytest.approx(labels.costs[b], rel=1e-9)
        assert costs[b].item() == pytest.approx(labels.costs[b], rel=1e-5)


def test_rotation_keeps_the_plan_cost_and_moves_the_start(tmp_path):
    _, labels = labels_file(tmp_path, count=16)
    rot = labels.rotated(np.random.default_rng(0))
    missions = labels.missions(0.01)
    moved = 0
    for b, m in enumerate(missions):
        assert sorted(rot.order[b]) == list(range(N))
        plan = type("P", (), {"order": rot.order[b], "corners": rot.entry[b], "patterns": rot.patterns[b]})
        assert plan_cost(m, plan) == pytest.approx(labels.costs[b], rel=1e-9)
        moved += int(rot.order[b, 0] != labels.order[b, 0])
        # same cyclic sequence of (area, corner, pattern)
        s = int(np.nonzero(labels.order[b] == rot.order[b, 0])[0][0])
        assert np.array_equal(np.roll(labels.actions()[b], -s, axis=0), rot.actions()[b])
    assert moved >= 8  # 16 rows, each start moves with probability 4/5


def test_symmetry_augmentation_mirrors_missions_and_plans_at_the_same_cost(tmp_path):
    from rf_sb3.symmetry import TRANSFORMS, transform_mission

    _, labels = labels_file(tmp_path, count=16)
    aug = labels.transformed(np.random.default_rng(0))
    moved = 0
    for b, (m, m2) in enumerate(zip(labels.missions(0.01), aug.missions(0.01), strict=True)):
        images = [n for n in TRANSFORMS if np.allclose(transform_mission(m, n).corners, m2.corners)]
        assert images, f"row {b} is not a square symmetry of its mission"
        moved += int(images[0] != "identity")
        assert np.array_equal(aug.order[b], labels.order[b])
        plan = type("P", (), {"order": aug.order[b], "corners": aug.entry[b], "patterns": aug.patterns[b]})
        assert plan_cost(m2, plan) == pytest.approx(labels.costs[b], rel=1e-9)
    assert moved >= 8  # 16 rows, each moved with probability 7/8
    # the algorithm's batches: the same symmetries again for the same (seed, position)
    path = tmp_path / "labels.npz"
    a, b = make_algo(label_file=str(path), augment=True), make_algo(label_file=str(path), augment=True)
    first, again = a._next_labels(), b._next_labels()
    assert np.array_equal(first.corners, again.corners) and np.array_equal(first.entry, again.entry)
    plain = make_algo(label_file=str(path), augment=False, rotate=False)._next_labels()
    assert not np.array_equal(first.corners, plain.corners)


# --------------------------------------------------------------------------- label sources
def test_background_labels_equal_inline_labels_and_shut_down_cleanly():
    inline = SolverLabels(n_areas=N, batch_size=4, seed=11, position=2)
    expected = [inline.next_batch() for _ in range(3)]
    bg = SolverLabels(n_areas=N, batch_size=4, seed=11, n_workers=2, max_pending=2, position=2)
    got = [bg.next_batch() for _ in range(3)]
    procs = list(bg._procs)
    assert len(procs) == 2 and all(p.is_alive() for p in procs)
    bg.close()
    assert not any(p.is_alive() for p in procs) and not bg.running
    assert not mp.active_children()  # no orphan processes
    for a, b in zip(expected, got):
        for field in ("corners", "order", "entry", "patterns", "costs"):
            assert np.array_equal(getattr(a, field), getattr(b, field)), field
    assert bg.position == inline.position == 5
    # a restart after close continues the sequence inline-equal
    assert np.array_equal(bg.next_batch().order, inline.next_batch().order)
    bg.close()
    assert not mp.active_children()


def test_learn_with_background_workers_closes_them():
    class Boom(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps > 2 * 8 * N:
                raise RuntimeError("boom")
            return True

    algo = make_algo(n_workers=1, max_pending=2)
    algo.learn(2 * 8 * N)
    assert algo._n_updates == 2 and not algo.label_source.running
    assert not mp.active_children()
    with pytest.raises(RuntimeError, match="boom"):  # an error mid-training still stops the workers
        algo.learn(10 * 8 * N, callback=Boom(), reset_num_timesteps=False)
    assert not algo.label_source.running and not mp.active_children()


def test_file_labels_deal_every_row_once_per_pass(tmp_path):
    path, labels = labels_file(tmp_path, count=16)
    source = FileLabels(path, batch_size=8, seed=0)
    first_pass = np.concatenate([source.next_batch().costs for _ in range(2)])
    assert np.array_equal(np.sort(first_pass), np.sort(labels.costs))
    again = FileLabels(path, batch_size=8, seed=0, position=1)
    assert np.array_equal(again.next_batch().costs, first_pass[8:])


def test_label_file_command_line(tmp_path, capsys):
    from rf_sb3.algos.labels import main as labels_main

    out = tmp_path / "cli.npz"
    assert (
        labels_main(
            ["--out", str(out), "--count", "6", "--n-areas", str(N), "--batch", "4", "--workers", "0"]
        )
        == 0
    )
    labels, sweep, cost_model = load_labels(out)
    assert len(labels) == 6 and sweep == 0.01 and cost_model == "transit"
    assert "wrote 6 two_stage labels" in capsys.readouterr().out


# --------------------------------------------------------------------------- save / load
def test_save_load_resumes_the_same_run(tmp_path):
    path = tmp_path / "bc.zip"
    straight = make_algo(rotate=True)
    straight.learn(4 * 8 * N)
    first = make_algo(rotate=True)
    first.learn(2 * 8 * N)
    first.save(path)
    resumed = Imitation.load(path, env=CoverageRoutingVecEnv(8, n_areas=N, seed=0))
    assert resumed._label_position == 2 and resumed.label_source.position == 2
    assert len(resumed.policy.optimizer.state) > 0  # Adam moments came back
    resumed.learn(2 * 8 * N, reset_num_timesteps=False)
    assert resumed._n_updates == 4 and resumed.num_timesteps == 4 * 8 * N
    for (k, a), b in zip(straight.policy.state_dict().items(), resumed.policy.state_dict().values()):
        assert th.allclose(a.float(), b.float(), atol=1e-5), k


def test_logs_the_sb3_keys_and_the_validation_gap(tmp_path):
    import csv

    from stable_baselines3.common.logger import configure

    algo = make_algo(eval_freq=2, val_missions=4)
    assert algo.reference_costs.shape == (4,)  # the expert's costs on the validation missions
    algo.set_logger(configure(str(tmp_path), ["csv"]))
    algo.learn(4 * 8 * N, log_interval=100)
    rows = list(csv.DictReader((tmp_path / "progress.csv").open()))
    assert len(rows) == 2  # one dump per validation run (updates 2 and 4)
    for key in (
        "train/loss",
        "train/learning_rate",
        "train/n_updates",
        "time/fps",
        "eval/val_cost",
        "eval/val_gap",
    ):
        assert rows[-1][key] != "", key
    assert rows[-1]["train/n_updates"] == "4" and float(rows[-1]["eval/val_gap"]) > -0.5


def test_callbacks_and_max_minutes_stop_training(monkeypatch):
    class StopAfter(BaseCallback):
        def _on_step(self) -> bool:
            return self.n_calls < 2 * N  # two updates of N steps each

    algo = make_algo()
    algo.learn(100 * 8 * N, callback=StopAfter())
    assert algo._n_updates == 2
    clock = iter(range(0, 10**6, 20))  # a fake clock: every reading is 20 s after the last
    monkeypatch.setattr("rf_sb3.algos.imitation._clock", lambda: float(next(clock)))
    algo = make_algo(max_minutes=1.0)
    algo.learn(100 * 8 * N)  # start 0 s, checks at 20 s and 40 s pass, 60 s stops
    assert algo._n_updates == 2
    clock = iter(range(0, 10**6, 20))
    algo = make_algo()  # the same budget given to learn, as REINFORCE.learn takes it
    algo.learn(100 * 8 * N, max_minutes=1.0)
    assert algo._n_updates == 2
    with pytest.raises(ValueError, match="max_minutes must be positive"):
        algo.learn(8 * N, max_minutes=0)


def test_warm_start_reinforce_from_imitation(tmp_path):
    bc = make_algo()
    bc.learn(8 * N)
    bc.save(tmp_path / "bc.zip")
    rl = REINFORCE(
        "RouteFormerPolicy",
        CoverageRoutingVecEnv(8, n_areas=N, seed=0),
        policy_kwargs=TINY,
        seed=1,
        epoch_size=16,
    )
    init_policy_from(rl, tmp_path / "bc.zip")
    for k, v in bc.policy.state_dict().items():
        assert th.equal(v, rl.policy.state_dict()[k]), k
        assert th.equal(v, rl.baseline.policy.state_dict()[k]), k  # the rollout baseline starts there too
    rl.learn(2 * 8 * N)
    bigger = REINFORCE(
        "RouteFormerPolicy",
        CoverageRoutingVecEnv(8, n_areas=N, seed=0),
        policy_kwargs={**TINY, "embed_dim": 32},
        epoch_size=16,
    )
    before = {k: v.clone() for k, v in bigger.policy.state_dict().items()}
    with pytest.raises(ValueError, match="does not fit"):
        init_policy_from(bigger, bc)
    assert all(th.equal(before[k], v) for k, v in bigger.policy.state_dict().items())  # nothing copied


def test_imitation_init_from_fine_tunes_a_saved_model_and_is_not_reapplied_on_load(tmp_path):
    source = make_algo()
    source.learn(8 * N)
    source.save(tmp_path / "source.zip")
    tuned = make_algo(init_from=tmp_path / "source.zip", solver="local_search")
    for k, v in source.policy.state_dict().items():
        assert th.equal(v, tuned.policy.state_dict()[k]), k
    tuned.learn(2 * 8 * N)
    tuned.save(tmp_path / "tuned.zip")
    after = {k: v.clone() for k, v in tuned.policy.state_dict().items()}
    assert any(not th.equal(after[k], v) for k, v in source.policy.state_dict().items())
    loaded = Imitation.load(tmp_path / "tuned.zip", env=CoverageRoutingVecEnv(8, n_areas=N, seed=0))
    for k, v in after.items():  # the tuned weights, not the warm start's
        assert th.equal(v, loaded.policy.state_dict()[k]), k
    with pytest.raises(ValueError, match=r"nothing\.zip does not exist"):
        make_algo(init_from=tmp_path / "nothing.zip")


# --------------------------------------------------------------------------- errors
def test_unknown_solver_and_option_are_clear_errors():
    with pytest.raises(ValueError, match="unknown solver method 'two_stag'"):
        make_algo(solver="two_stag")
    with pytest.raises(ValueError, match=r"unknown option\(s\) \['runz'\] for solver 'two_stage'"):
        make_algo(solver_kwargs={"runz": 2})


def test_bad_label_files_are_clear_errors(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        make_algo(label_file=str(tmp_path / "none.npz"))
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip")
    with pytest.raises(ValueError, match=r"not a readable \.npz label file"):
        load_labels(junk)
    path, labels = labels_file(tmp_path, count=16)
    data = dict(np.load(path))
    bad = tmp_path / "bad.npz"
    np.savez(bad, **{k: v for k, v in data.items() if k != "patterns"})
    with pytest.raises(ValueError, match=r"missing field\(s\) \['patterns'\]"):
        load_labels(bad)
    order = data["order"].copy()
    order[3, 0] = order[3, 1]
    np.savez(bad, **{**data, "order": order})
    with pytest.raises(ValueError, match="'order' row 3 is not a permutation"):
        load_labels(bad)
    entry = data["entry"].copy()
    entry[5, 2] = 9
    np.savez(bad, **{**data, "entry": entry})
    with pytest.raises(ValueError, match=r"'entry' row 5 has values outside \[0, 4\)"):
        load_labels(bad)
    np.savez(bad, **{**data, "cost_model": np.str_("mission")})
    with pytest.raises(ValueError, match="cost model 'mission'"):
        make_algo(label_file=str(bad))
    with pytest.raises(ValueError, match="fewer than batch_size=32"):
        make_algo(num_envs=32, label_file=str(path))
    out = tmp_path / "partial.npz"
    with pytest.raises(ValueError):
        save_labels(tmp_path / "nofolder" / "x.npz", labels, 0.01, "transit")
    assert not out.exists() and not list((tmp_path).glob(".*tmp*"))


# --------------------------------------------------------------------------- config / CLI
def test_zoo_config_and_cli_train(tmp_path):
    config = load_config("zoo_configs/imitation.yml")
    model, n = build_model(
        "imitation", {**config, "n_envs": 4, "n_workers": 0, "policy_kwargs": TINY}, {"n_areas": N}
    )
    assert isinstance(model, Imitation) and model.batch_size == 4 and n > 0
    out = tmp_path / "bc.zip"
    rc = main(
        [
            "train",
            "--algo",
            "imitation",
            "--params",
            "n_envs:4",
            "n_workers:0",
            "val_missions:4",
            "policy_kwargs:{embed_dim: 16, n_attention_heads: 2, n_layers: 2}",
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
    assert rc == 0 and Imitation.load(out).num_timesteps == 40


def test_planner_loads_an_imitation_checkpoint(tmp_path):
    from envs import make_missions
    from rf_sb3 import Planner
    from rf_sb3.policy_backend import detect_algo

    path, _ = labels_file(tmp_path)
    algo = make_algo(label_file=str(path))
    algo.learn(16 * N)
    algo.save(tmp_path / "bc.zip")
    assert detect_algo(tmp_path / "bc.zip") == "imitation"
    mission = make_missions("paper", N, 1, seed=11)[0]
    plan = Planner.load(tmp_path / "bc.zip", trusted=True).plan(mission)
    assert sorted(plan.order) == list(range(N))
    assert abs(plan_cost(mission, plan) - plan.cost) < 1e-9


def test_a_resumed_run_does_not_inherit_the_first_calls_time_budget(tmp_path):
    algo = make_algo(max_minutes=1.0)
    algo.learn(8 * N)
    algo.save(tmp_path / "bc.zip")
    resumed = Imitation.load(tmp_path / "bc.zip", env=CoverageRoutingVecEnv(8, n_areas=N, seed=0))
    assert resumed.max_minutes is None  # the resuming call sets its own (rf-sb3 train --max-minutes)
