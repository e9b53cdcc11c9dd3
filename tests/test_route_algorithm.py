"""What REINFORCE and Imitation share (``rf_sb3.algos.route_algorithm``): ``load`` leaves the
caller's global RNG states alone, a loaded model continues its own torch random stream when it
learns, a model saved again before learning keeps the state it was loaded with, and signals and
time budgets stop training between two updates (one checkpoint, whole updates counted), and
``predict`` takes ``action_masks`` like ``MaskablePPO.predict``."""

from __future__ import annotations

import os
import random
import signal

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

from envs.vec_env import CoverageRoutingVecEnv
from rf_sb3 import REINFORCE, Imitation
from rf_sb3.callbacks import CheckpointCallback, TimeBudgetCallback

TINY = dict(embed_dim=16, n_attention_heads=2, n_layers=2)
N, ROWS = 5, 8


def _make(algo: str):
    env = CoverageRoutingVecEnv(ROWS, n_areas=N, seed=0)
    if algo == "reinforce":
        return REINFORCE(
            "RouteFormerPolicy", env, baseline="exponential", epoch_size=4 * ROWS, policy_kwargs=TINY, seed=0
        )
    return Imitation(
        "RouteFormerPolicy", env, n_workers=0, val_missions=0, eval_freq=0, policy_kwargs=TINY, seed=0
    )


def _seed_globals(seed: int) -> None:
    th.manual_seed(seed)
    np.random.seed(seed)  # noqa: NPY002 (the global state is what is checked)
    random.seed(seed)


def _draw_globals() -> tuple:
    return th.rand(3), np.random.rand(3), random.random()  # noqa: NPY002


@pytest.mark.parametrize("algo", ["reinforce", "imitation"])
def test_load_leaves_the_global_rng_alone_and_learn_applies_the_saved_one(tmp_path, algo):
    cls = REINFORCE if algo == "reinforce" else Imitation
    model = _make(algo)
    model.learn(2 * ROWS * N)
    model.save(tmp_path / "m.zip")
    saved_stream = th.rand(4)  # what the global torch stream gave right after the save
    _seed_globals(123)
    expected = _draw_globals()
    _seed_globals(123)
    loaded = cls.load(tmp_path / "m.zip", env=CoverageRoutingVecEnv(ROWS, n_areas=N, seed=0))
    got = _draw_globals()
    assert th.equal(expected[0], got[0]) and np.array_equal(expected[1], got[1]) and expected[2] == got[2]

    loaded.save(tmp_path / "again.zip")  # not trained since the load: the file keeps the loaded state
    again = cls.load(tmp_path / "again.zip", env=CoverageRoutingVecEnv(ROWS, n_areas=N, seed=0))
    again.learn(0, reset_num_timesteps=False)  # learning starts from the saved stream
    assert th.equal(th.rand(4), saved_stream)


class _SignalAt(BaseCallback):
    """Sends the process SIGTERM at its ``at``-th env step (mid-update for REINFORCE and Imitation)."""

    def __init__(self, at: int) -> None:
        super().__init__()
        self.at = at

    def _on_step(self) -> bool:
        if self.n_calls == self.at:
            os.kill(os.getpid(), signal.SIGTERM)
        return True


@pytest.mark.parametrize("algo", ["reinforce", "imitation"])
def test_signal_and_time_budget_stop_between_two_updates(tmp_path, algo, monkeypatch):
    per_update = ROWS * N  # env steps of one update (one decision per area and row)
    model = _make(algo)
    checkpoints = CheckpointCallback(tmp_path / "ck", name_prefix=algo)
    model.learn(50 * per_update, callback=[checkpoints, _SignalAt(2 * N + 2)])  # mid third update
    assert checkpoints.received_signal == signal.SIGTERM
    assert model._n_updates == 3 and model.num_timesteps == 3 * per_update  # the update finished
    assert [p.name for p in checkpoints.saved] == [f"{algo}_{3 * per_update}_steps.zip"]  # saved once

    ticks = iter(range(0, 10**6, 20))  # every reading of the budget's clock is 20 s after the last
    monkeypatch.setattr("rf_sb3.callbacks.time.monotonic", lambda: float(next(ticks)))
    model = _make(algo)
    budget = TimeBudgetCallback(1.0)  # start 0 s, update ends at 20 and 40 s pass, 60 s stops
    model.learn(50 * per_update, callback=budget)
    assert budget.stopped and model.num_timesteps == 3 * per_update


@pytest.mark.parametrize("algo", ["reinforce", "imitation"])
def test_predict_accepts_action_masks(algo):
    model = _make(algo)
    obs = CoverageRoutingVecEnv(ROWS, n_areas=N, seed=1).reset()
    masks = obs["action_mask"].astype(bool)
    masks[:, :N] = False
    masks[:, 3] = True  # only area 3 may be chosen
    actions, state = model.predict(obs, deterministic=True, action_masks=masks)
    assert state is None and actions.shape == (ROWS, 3) and (actions[:, 0] == 3).all()
    free, _ = model.predict(obs, deterministic=True)
    assert free.shape == (ROWS, 3)
