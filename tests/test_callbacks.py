"""Long-run callbacks: atomic checkpoints by updates and minutes, save-and-stop on signals, the
time budget, picking the newest readable checkpoint; the atomic writer's file mode."""

from __future__ import annotations

import os
import signal
import time

import pytest
from sb3_contrib import MaskablePPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecMonitor

import envs
from envs.vec_env import CoverageRoutingVecEnv
from rf_sb3 import REINFORCE, RouteFormerPolicy
from rf_sb3.callbacks import (
    CheckpointCallback,
    TimeBudgetCallback,
    checkpoint_problem,
    checkpoint_steps,
    latest_checkpoint,
)
from rf_sb3.io.atomic import save_model_atomic, write_text_atomic

TINY = dict(embed_dim=16, n_attention_heads=2, n_layers=1)
STEPS = 4 * 5  # env steps per REINFORCE update (4 rows, 5 areas)


def make_algo() -> REINFORCE:
    env = CoverageRoutingVecEnv(4, n_areas=5, seed=0)
    return REINFORCE(
        "RouteFormerPolicy", env, baseline="exponential", epoch_size=8, policy_kwargs=TINY, seed=0
    )


def make_ppo() -> MaskablePPO:
    env = VecMonitor(CoverageRoutingVecEnv(2, n_areas=5, seed=0))
    return MaskablePPO(
        RouteFormerPolicy, env, n_steps=5, batch_size=10, n_epochs=1, policy_kwargs=TINY, seed=0
    )


class SignalAt(BaseCallback):
    """Sends ``signum`` to this process at env step(s) ``at``."""

    def __init__(self, signum: int, at: tuple[int, ...]):
        super().__init__()
        self.signum, self.at = signum, at

    def _on_step(self) -> bool:
        if self.n_calls in self.at:
            os.kill(os.getpid(), self.signum)
        return True


def _names(folder):
    return sorted(p.name for p in folder.iterdir())


def test_checkpoints_every_n_updates_are_complete_models(tmp_path):
    algo = make_algo()
    cb = CheckpointCallback(tmp_path, name_prefix="rf", save_freq=2)
    algo.learn(STEPS * 5, callback=cb)
    assert _names(tmp_path) == ["rf_40_steps.zip", "rf_80_steps.zip"]
    assert cb.n_updates == 5 and cb.received_signal is None
    loaded = REINFORCE.load(tmp_path / "rf_80_steps.zip")
    assert loaded.num_timesteps == 80 and loaded._n_updates == 4


def test_checkpoints_by_minutes_and_keep_last(tmp_path, monkeypatch):
    clock = [1000.0]
    monkeypatch.setattr(time, "monotonic", lambda: clock[0])

    class Tick(BaseCallback):  # every env step takes 10 s of fake time: 50 s per update
        def _on_step(self):
            clock[0] += 10.0
            return True

    cb = CheckpointCallback(tmp_path, name_prefix="rf", save_minutes=1.5, keep_last=2)
    make_algo().learn(STEPS * 8, callback=[Tick(), cb])
    # saves when >= 90 s passed since the last save: after updates 2, 4, 6, 8; the last two kept
    assert [p.name for p in cb.saved] == ["rf_120_steps.zip", "rf_160_steps.zip"]
    assert _names(tmp_path) == ["rf_120_steps.zip", "rf_160_steps.zip"]


@pytest.fixture(autouse=True)
def _python_sigint_handler():
    """A job started in the background by a non-interactive shell has SIGINT ignored, which the
    callback rightly keeps; these tests need Python's own handler, whatever started pytest."""
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, old)


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_signal_finishes_the_update_saves_and_stops(tmp_path, signum):
    before = signal.getsignal(signum)
    algo = make_algo()
    cb = CheckpointCallback(tmp_path, name_prefix="rf")
    algo.learn(STEPS * 50, callback=[SignalAt(signum, (7,)), cb])  # step 7 lies in the second update
    assert cb.received_signal == signum
    assert algo._n_updates == 2 and algo.num_timesteps == 2 * STEPS
    assert _names(tmp_path) == ["rf_40_steps.zip"]
    assert signal.getsignal(signum) is before  # handlers restored at training end


def test_a_second_signal_aborts_at_once(tmp_path):
    before = signal.getsignal(signal.SIGINT)
    algo = make_algo()
    cb = CheckpointCallback(tmp_path, name_prefix="rf")
    with pytest.raises(KeyboardInterrupt, match="second signal"):
        algo.learn(STEPS * 50, callback=[SignalAt(signal.SIGINT, (2, 3)), cb])
    assert not any(tmp_path.iterdir())
    assert signal.getsignal(signal.SIGINT) is before


def test_ppo_checkpoints_at_rollout_boundaries_and_on_signal(tmp_path):
    model = make_ppo()
    cb = CheckpointCallback(tmp_path / "a", name_prefix="ppo", save_freq=1)
    model.learn(30, callback=cb)  # 3 rollouts of 10 steps: boundaries before rollouts 2 and 3
    assert _names(tmp_path / "a") == ["ppo_10_steps.zip", "ppo_20_steps.zip"]
    cb = CheckpointCallback(tmp_path / "b", name_prefix="ppo")
    model.learn(1000, callback=[SignalAt(signal.SIGTERM, (3,)), cb])
    assert cb.received_signal == signal.SIGTERM and model.num_timesteps < 60
    assert len(cb.saved) == 1 and MaskablePPO.load(cb.saved[0]).num_timesteps == model.num_timesteps


def test_time_budget_for_other_algorithms():
    model = make_ppo()
    budget = TimeBudgetCallback(1e-9)
    model.learn(1000, callback=budget)
    assert budget.stopped and model.num_timesteps == 2  # stopped at the first env step
    with pytest.raises(ValueError, match="max_minutes"):
        TimeBudgetCallback(0)


def test_latest_checkpoint_skips_unreadable_and_hidden_files(tmp_path):
    algo = make_algo()
    algo.learn(STEPS)
    save_model_atomic(algo, tmp_path / "rf_20_steps.zip")
    save_model_atomic(algo, tmp_path / "other_500_steps.zip")
    good = (tmp_path / "rf_20_steps.zip").read_bytes()
    (tmp_path / "rf_40_steps.zip").write_bytes(good[: len(good) // 3])  # truncated by a kill
    (tmp_path / ".rf_60_steps.zip.abc.tmp.zip").write_bytes(good)  # a writer's temporary file
    with pytest.warns(UserWarning, match=r"skipping unreadable checkpoint .*rf_40_steps\.zip"):
        assert latest_checkpoint(tmp_path, "rf") == tmp_path / "rf_20_steps.zip"
    assert latest_checkpoint(tmp_path) == tmp_path / "other_500_steps.zip"
    assert checkpoint_problem(tmp_path / "rf_40_steps.zip") is not None
    assert checkpoint_problem(tmp_path / "rf_20_steps.zip") is None
    assert checkpoint_steps("a_b_120_steps.zip") == 120 and checkpoint_steps("m.zip") is None
    with pytest.warns(UserWarning), pytest.raises(ValueError, match="no readable checkpoint 'rf_"):
        (tmp_path / "rf_20_steps.zip").write_bytes(b"not a zip")
        latest_checkpoint(tmp_path, "rf")
    with pytest.raises(ValueError, match="does not exist"):
        latest_checkpoint(tmp_path / "nowhere")


@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002])
def test_atomic_files_get_the_umask_mode(tmp_path, umask):
    old = os.umask(umask)
    try:
        write_text_atomic(tmp_path / "a.txt", "x")
        envs.save_missions(tmp_path / "d.npz", envs.make_missions("paper", 3, 2, seed=0))
        plain = tmp_path / "plain.txt"
        plain.write_text("x")
    finally:
        os.umask(old)
    for path in (tmp_path / "a.txt", tmp_path / "d.npz", plain):
        assert path.stat().st_mode & 0o777 == 0o666 & ~umask, path


def test_an_ignored_signal_stays_ignored(tmp_path):
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        algo = make_algo()
        cb = CheckpointCallback(tmp_path, name_prefix="rf")
        algo.learn(STEPS * 3, callback=[SignalAt(signal.SIGINT, (2,)), cb])
        assert cb.received_signal is None and algo._n_updates == 3
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, old)


class RecordLocals(BaseCallback):
    """Keeps what each ``on_step`` saw: the locals' names, ``num_timesteps``, ``dones``, ``infos``."""

    def __init__(self) -> None:
        super().__init__()
        self.seen: list[tuple] = []

    def _on_training_start(self) -> None:
        self.learn_locals = set(self.locals) - {"self", "callback"}

    def _on_step(self) -> bool:
        loc = self.locals
        names = tuple(name for name in loc if name not in self.learn_locals)  # learn's: SB3's too
        self.seen.append((names, self.num_timesteps, loc["n_steps"], loc["dones"].tolist(), loc["infos"]))
        return True


def test_played_episodes_give_each_decoder_step_its_explicit_locals():
    """REINFORCE and Imitation call ``on_step`` once per decoder step with exactly
    ``STEP_LOCALS`` (beside ``learn``'s, as SB3's): ``dones`` at the step each episode ends, its
    ``"episode"`` record last; nothing of the player's internals."""
    from rf_sb3 import Imitation
    from rf_sb3.algos.step_callbacks import STEP_LOCALS

    algo, record = make_algo(), RecordLocals()
    algo.learn(STEPS, callback=record)
    assert [s[:3] for s in record.seen] == [(STEP_LOCALS, 4 * t, t) for t in range(1, 6)]
    assert [s[3] for s in record.seen] == [[False] * 4] * 4 + [[True] * 4]
    assert all(info == {} for s in record.seen[:-1] for info in s[4])
    assert [sorted(info["episode"]) for info in record.seen[-1][4]] == [["l", "r"]] * 4
    assert all(info["episode"]["l"] == 5 and info["episode"]["r"] < 0 for info in record.seen[-1][4])
    imitation = Imitation(
        "RouteFormerPolicy", CoverageRoutingVecEnv(4, n_areas=5, seed=0), policy_kwargs=TINY,
        n_workers=0, val_missions=0, seed=0,
    )  # fmt: skip
    record = RecordLocals()
    imitation.learn(STEPS, callback=record)
    assert [s[:4] for s in record.seen] == [(STEP_LOCALS, 4 * t, t, [t == 5] * 4) for t in range(1, 6)]
