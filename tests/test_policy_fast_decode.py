"""The fast greedy path (``rf_sb3.policy.fast_decode``) is bit-identical to the general decoding loop."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch as th
from _env_helpers import small_policy as make_policy

import rf_sb3.policy.player as player_module
from envs import make_missions
from rf_sb3.policy import DecodeState, EpisodePlayer
from rf_sb3.policy.attention_ops import MASKED_LOGIT, masked
from rf_sb3.policy.fast_decode import fast_decode_applies
from rf_sb3.policy.player import decode
from rf_sb3.policy_backend import load_model

ROOT = Path(__file__).resolve().parents[1]


def general(monkeypatch: pytest.MonkeyPatch) -> None:
    """Make :func:`decode` take the general loop."""
    monkeypatch.setattr(player_module, "fast_decode_applies", lambda *args: None)


def assert_same(fast, slow) -> None:
    assert th.equal(fast.actions, slow.actions)
    assert th.equal(fast.step_log_probs, slow.step_log_probs)  # bit for bit, not within a tolerance
    assert th.equal(fast.live, slow.live)
    assert th.equal(fast.costs, slow.costs)


@pytest.mark.parametrize("cost_model", ["transit", "mission"])
@pytest.mark.parametrize("batch", [1, 6])
def test_fast_greedy_equals_the_general_loop(
    monkeypatch: pytest.MonkeyPatch, cost_model: str, batch: int
) -> None:
    policy = make_policy(8, seed=batch)
    player = EpisodePlayer(policy, cost_model=cost_model)
    missions = (
        make_missions("paper", 8, batch, seed=3) if batch == 1 else make_missions("large", 8, batch, seed=3)
    )
    obs = player.observe(missions)
    with th.inference_mode():
        enc = policy.encode(obs)
        assert fast_decode_applies(policy, enc, DecodeState.from_obs(obs)) == 8
        fast = player.play(obs, deterministic=True)
        general(monkeypatch)
        slow = player.play(obs, deterministic=True)
    assert_same(fast, slow)


def test_fast_greedy_from_a_mid_episode_state_equals_the_general_loop(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    policy = make_policy(6)
    missions = make_missions("paper", 6, 4, seed=5)
    obs = EpisodePlayer(policy).observe(missions)
    with th.inference_mode():
        enc = policy.encode(obs)
        state = DecodeState.from_obs(obs)
        first = policy.decode_step(enc, state).get_actions(deterministic=True)
        state = state.advance(enc.mission, first)  # every row has started: 5 areas left
        assert fast_decode_applies(policy, enc, state) == 5
        fast = decode(policy, enc, state, deterministic=True)
        general(monkeypatch)
        slow = decode(policy, enc, state, deterministic=True)
    for a, b in zip(fast[:3], slow[:3]):
        assert th.equal(a, b)


def test_shipped_model_plans_identically_on_both_paths(monkeypatch: pytest.MonkeyPatch) -> None:
    """The paper configuration (8 attention heads, d = 128) on seeded 20-area missions, alone and batched."""
    model = load_model(ROOT / "rf_sb3" / "models" / "paper.zip")
    player = EpisodePlayer(model.policy)
    missions = make_missions("paper", 20, 4, seed=11)
    with th.inference_mode():
        fast = [player.play([m], deterministic=True) for m in missions] + [
            player.play(missions, deterministic=True)
        ]
        general(monkeypatch)
        slow = [player.play([m], deterministic=True) for m in missions] + [
            player.play(missions, deterministic=True)
        ]
    for a, b in zip(fast, slow):
        assert_same(a, b)
    for row, alone in enumerate(fast[:4]):  # a mission's plan does not depend on its batch
        assert th.equal(alone.actions[0], fast[4].actions[row])


@pytest.mark.parametrize(
    "heads",
    [
        {"solved_heads": ("start", "pattern")},
        {"solved_heads": ("pattern",)},
        {"cost_model": "tsp"},
        {"fixed_heads": {"pattern": 1}},
    ],
)
@pytest.mark.parametrize("deterministic", [True, False])
def test_fixed_and_solved_heads_take_the_fast_path_with_the_general_loops_results(
    monkeypatch: pytest.MonkeyPatch, heads: dict, deterministic: bool
) -> None:
    """A head whose mask allows one value gets probability 1 (log-probability exactly 0) there on
    both paths, so fixed and solved heads decode bit-identically without the general loop."""
    player = EpisodePlayer(make_policy(7), **heads)
    missions = make_missions("paper", 7, 3, seed=4)
    with th.inference_mode():
        obs = player.observe(missions)
        assert fast_decode_applies(player.policy, player.policy.encode(obs), DecodeState.from_obs(obs)) == 7
        th.manual_seed(0)
        fast = player.play(missions, deterministic=deterministic)
        general(monkeypatch)
        th.manual_seed(0)
        slow = player.play(missions, deterministic=deterministic)
    assert_same(fast, slow)


@pytest.mark.parametrize("deterministic", [True, False])
@pytest.mark.parametrize("heads", [{}, {"solved_heads": ("start", "pattern")}])
def test_forced_first_areas_take_the_fast_path_with_the_general_loops_results(
    monkeypatch: pytest.MonkeyPatch, deterministic: bool, heads: dict
) -> None:
    """Multi-start (``first_areas``): the fast kernel masks the first step's area head to the
    forced area as the general loop's ``action_masks`` do: bit-identical episodes."""
    import rf_sb3.policy.fast_decode as fast_module

    player = EpisodePlayer(make_policy(7, seed=2), **heads)
    obs = player.observe(make_missions("paper", 7, 4, seed=8))
    first = th.tensor([6, 0, 3, 3])
    calls = []
    kernel = fast_module.fast_decode
    monkeypatch.setattr(player_module, "fast_decode", lambda *a: calls.append(a[-1]) or kernel(*a))
    with th.inference_mode():
        th.manual_seed(5)
        fast = player.play(obs, deterministic=deterministic, first_areas=first)
        general(monkeypatch)
        th.manual_seed(5)
        slow = player.play(obs, deterministic=deterministic, first_areas=first)
    assert len(calls) == 1 and th.equal(calls[0], first)  # the fast path ran, with the forced areas
    assert th.equal(fast.actions[:, 0, 0], first)
    assert_same(fast, slow)


def test_the_general_loop_is_used_where_the_fast_path_does_not_apply() -> None:
    policy = make_policy(7)
    mixed = make_missions("paper", 5, 2, seed=2) + make_missions("paper", 7, 1, seed=2)
    with th.inference_mode():
        obs = EpisodePlayer(policy).observe(mixed)
        assert (
            fast_decode_applies(policy, policy.encode(obs), DecodeState.from_obs(obs)) is None
        )  # sizes differ
    obs = EpisodePlayer(policy).observe(make_missions("paper", 7, 2, seed=2))
    enc = policy.encode(obs)
    assert fast_decode_applies(policy, enc, DecodeState.from_obs(obs)) is None  # autograd on


def test_masked_equals_where_with_the_scalar_values_and_gradients() -> None:
    x = th.randn(3, 5, requires_grad=True)
    mask = th.rand(3, 5) > 0.4
    out = masked(mask, x)
    ref = th.where(mask, x, MASKED_LOGIT)
    assert out.dtype == x.dtype and th.equal(out, ref)
    (g,) = th.autograd.grad(out.exp().sum(), x)
    (g_ref,) = th.autograd.grad(ref.exp().sum(), x)
    assert th.equal(g, g_ref)
    with th.inference_mode():
        assert th.equal(masked(mask, x.detach().double()), th.where(mask, x.detach().double(), MASKED_LOGIT))


@pytest.mark.parametrize("batch", [1, 5])
def test_fast_sampling_equals_the_general_loop_for_the_same_rng_state(
    monkeypatch: pytest.MonkeyPatch, batch: int
) -> None:
    policy = make_policy(8, seed=4)
    player = EpisodePlayer(policy)
    obs = player.observe(make_missions("paper", 8, batch, seed=9))
    with th.no_grad():
        th.manual_seed(123)
        fast = player.play(obs)
        after_fast = th.rand(1)
        general(monkeypatch)
        th.manual_seed(123)
        slow = player.play(obs)
        after_slow = th.rand(1)
    assert_same(fast, slow)
    assert th.equal(after_fast, after_slow)  # the same number of draws from the global RNG


def test_the_fast_path_runs_its_step_loop_under_torchscript_with_the_eager_results(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """``decode_kernel`` is the TorchScript of ``decode_steps``; the eager function (the fallback
    where TorchScript is unavailable) gives bit-identical actions and log-probabilities."""
    import rf_sb3.policy.fast_decode as fast_module

    assert isinstance(fast_module.decode_kernel(), th.jit.ScriptFunction)
    policy = make_policy(8, seed=6)
    obs = EpisodePlayer(policy).observe(make_missions("paper", 8, 3, seed=4))
    with th.inference_mode():
        enc, state = policy.encode(obs), DecodeState.from_obs(obs)
        scripted = decode(policy, enc, state, deterministic=True)
        monkeypatch.setattr(fast_module, "decode_kernel", lambda: fast_module.decode_steps)
        eager = decode(policy, enc, state, deterministic=True)
    for a, b in zip(scripted[:3], eager[:3]):
        assert th.equal(a, b)


def test_mixed_started_rows_take_the_general_loop() -> None:
    policy = make_policy(6)
    obs = EpisodePlayer(policy).observe(make_missions("paper", 6, 2, seed=5))
    with th.inference_mode():
        enc = policy.encode(obs)
        state = DecodeState.from_obs(obs)
        step = policy.decode_step(enc, state).get_actions(deterministic=True)
        moved = state.advance(enc.mission, step)
        mixed = DecodeState(
            *(
                th.stack([a[0], b[1]])
                for a, b in zip(
                    (moved.visited, moved.first, moved.last, moved.current, moved.step, moved.area_valid),
                    (state.visited, state.first, state.last, state.current, state.step, state.area_valid),
                )
            )
        )
        mixed.area_valid[1, int(step[0, 0])] = False  # the same number of areas left in both rows
        assert fast_decode_applies(policy, enc, mixed) is None


PINNED = ROOT / "tests" / "data" / "paper_model_greedy_plans.json"
PINNED_FILES = {"shipped": ROOT / "rf_sb3" / "models" / "paper.zip"}


def _pinned_policies() -> dict:
    return {"shipped": load_model(PINNED_FILES["shipped"]).policy}


def _sha256(path: Path) -> str:
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest()


def _greedy(policy, missions, fast: bool):
    policy.set_training_mode(False)
    saved = player_module.fast_decode_applies
    if not fast:
        player_module.fast_decode_applies = lambda *args: None  # the general step loop
    try:
        with th.inference_mode():
            return EpisodePlayer(policy).play(missions, deterministic=True)
    finally:
        player_module.fast_decode_applies = saved


def test_shipped_model_plans_as_before() -> None:
    """Greedy plans of the shipped weights on seeded missions equal the ones pinned for exactly
    that file (``tests/data/paper_model_greedy_plans.json``, written
    by ``python tests/test_policy_fast_decode.py --pin`` through the general step loop when the
    files change): a code change that alters what the shipped planner does fails here."""
    import json

    ref = json.loads(PINNED.read_text())
    missions = make_missions("paper", 20, 6, seed=2027)
    for name, policy in _pinned_policies().items():
        pinned = ref[name]
        assert _sha256(PINNED_FILES[name]) == pinned["sha256"], (
            f"{PINNED_FILES[name].name} changed since its plans were pinned: re-pin with "
            "`python tests/test_policy_fast_decode.py --pin` (after checking the new weights)"
        )
        ep = _greedy(policy, missions, fast=True)
        assert ep.actions.tolist() == pinned["actions"], name
        assert th.allclose(ep.log_prob.double(), th.tensor(pinned["log_prob"], dtype=th.float64), atol=1e-5)


def _pin() -> None:
    """Write the pinned greedy plans of the current shipped model (general loop)."""
    import json

    th.set_num_threads(1)
    missions = make_missions("paper", 20, 6, seed=2027)
    out = {
        "_about": "greedy actions and log-probabilities of 6 paper missions (n = 20, seed 2027), general step loop"
    }
    for name, policy in _pinned_policies().items():
        ep = _greedy(policy, missions, fast=False)
        out[name] = {
            "sha256": _sha256(PINNED_FILES[name]),
            "actions": ep.actions.tolist(),
            "log_prob": ep.log_prob.double().tolist(),
        }
    tmp = PINNED.with_suffix(".tmp")
    tmp.write_text(json.dumps(out) + "\n")
    tmp.replace(PINNED)


if __name__ == "__main__":
    import sys

    if sys.argv[1:] != ["--pin"]:
        raise SystemExit("usage: python tests/test_policy_fast_decode.py --pin")
    _pin()
