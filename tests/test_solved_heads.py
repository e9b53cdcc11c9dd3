"""Solved heads: ``start``/``pattern`` decided by the mode DP at episode end, in the env (single,
VecEnv, sequential), the episode player, REINFORCE, Imitation and the Planner; the config's errors."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from test_cost_models import turns  # noqa: F401  (the test-only cost model with a penalty)

import envs
from envs import CoverageRoutingEnv, make_missions, plan_cost
from envs.config import EnvConfig
from envs.heads import head_kind
from envs.vec_env import CoverageRoutingVecEnv
from rf_sb3 import REINFORCE, Imitation
from rf_sb3.planner import Planner
from rf_sb3.policy import EpisodePlayer, RouteFormerPolicy
from rf_sb3.solvers import solve

th.set_num_threads(1)
TINY = dict(embed_dim=16, n_attention_heads=2, n_layers=2)
BOTH = ("start", "pattern")


def play_env(env: CoverageRoutingEnv, mission: envs.Mission, order: np.ndarray, corner: int, pattern: int):
    """Step ``env`` through ``order`` (the given corner/pattern where a head is not solved)."""
    env.reset(options={"mission": mission})
    solved = env.config.solved_heads
    total, info, rewards = 0.0, {}, []
    for a in order:
        act = [a, 0 if "start" in solved else corner, 0 if "pattern" in solved else pattern]
        _, r, term, _, info = env.step(np.array(act))
        total += r
        rewards.append(r)
    assert term
    return total, info["plan"], rewards


# ----------------------------------------------------------------------------------- config
def test_config_validates_solved_heads_and_names_the_kind() -> None:
    cfg = EnvConfig.make(solved_heads=["pattern", "start"])
    assert cfg.solved_heads == BOTH  # cycle order
    assert [head_kind(cfg, h) for h in ("area", "start", "pattern")] == ["learned", "solved", "solved"]
    fixed = EnvConfig.make(fixed_heads={"start": 1}, solved_heads=("pattern",))
    assert [head_kind(fixed, h) for h in ("area", "start", "pattern")] == ["learned", "fixed", "solved"]
    assert EnvConfig.make(**cfg.kwargs()) == cfg
    with pytest.raises(ValueError, match="head 'area' \\(the first of the cycle\\) cannot be solved"):
        EnvConfig.make(solved_heads=("area",))
    with pytest.raises(ValueError, match="solved_heads: unknown head 'corner'"):
        EnvConfig.make(solved_heads=("corner",))
    with pytest.raises(ValueError, match="head 'start' is in both fixed_heads and solved_heads"):
        EnvConfig.make(solved_heads=("start",), fixed_heads={"start": 0})
    with pytest.raises(ValueError, match="sequence of head names"):
        EnvConfig.make(solved_heads="start")
    with pytest.raises(ValueError, match="must not repeat"):
        EnvConfig.make(solved_heads=("start", "start"))
    with pytest.raises(ValueError, match="head 'bogus' is not in the cycle"):
        head_kind(cfg, "bogus")
    # TSP mode fixes only the heads that are not solved
    tsp = EnvConfig.make(cost_model="tsp", solved_heads=("pattern",))
    assert tsp.fixed_heads == {"start": 0} and head_kind(tsp, "pattern") == "solved"


# -------------------------------------------------------------------------------------- env
@pytest.mark.parametrize("cost_model", ["transit", "mission", "tsp", "turns"])
def test_env_pays_the_mode_dp_plan_at_the_last_step(cost_model: str, request) -> None:
    """Every step pays 0 but the last, which pays the plan of the DP's modes: the return is
    ``-plan_cost``, and the plan's modes are the ``mode_dp`` solver's (the same kernel) for the order."""
    if cost_model == "turns":
        request.getfixturevalue("turns")  # the test-only registered model with a penalty
    mission = make_missions("paper", 6, 1, seed=4)[0]
    order = np.array([3, 0, 5, 1, 4, 2])
    env = CoverageRoutingEnv(n_areas=6, cost_model=cost_model, solved_heads=BOTH)
    total, plan, rewards = play_env(env, mission, order, 0, 0)
    assert rewards[:-1] == [0.0] * 5
    assert total == -plan.cost == -plan_cost(mission, plan, cost_model)
    dp = solve(mission, "mode_dp", order=order, cost_model=cost_model)
    assert np.array_equal(plan.order, order)
    assert np.array_equal(plan.corners, dp.corners) and np.array_equal(plan.patterns, dp.patterns)
    assert plan.cost == pytest.approx(dp.cost, rel=1e-12)
    # a learned corner: the DP solves only the pattern, given each visit's corner
    env = CoverageRoutingEnv(n_areas=6, cost_model="mission", solved_heads=("pattern",))
    total, plan, _ = play_env(env, mission, order, 2, 0)
    free = solve(mission, "mode_dp", order=order, cost_model="mission")
    assert (plan.corners == 2).all() and total == -plan.cost
    assert plan.cost >= free.cost - 1e-12
    for z in range(3):  # no pattern is better for any visit, given corner 2
        for t in range(6):
            other = plan.patterns.copy()
            other[t] = z
            alt = envs.make_plan(mission, plan.order, plan.corners, other, "mission")
            assert alt.cost >= plan.cost - 1e-12


def test_solved_heads_mask_only_the_placeholder() -> None:
    env = CoverageRoutingEnv(n_areas=4, solved_heads=BOTH)
    env.reset(seed=0)
    mask = env.action_masks()
    assert mask[:4].all() and mask[4:].tolist() == [True, False, False, False, True, False, False]
    with pytest.raises(ValueError, match="head 'start': index 2 is masked"):
        env.step(np.array([0, 2, 0]))


def test_vec_env_and_sequential_mode_agree_with_the_single_env() -> None:
    """The batched VecEnv (auto-reset) and sequential mode (solved heads skipped) give the same
    plans and returns as the single env."""
    vec = CoverageRoutingVecEnv(3, n_areas=5, seed=1, cost_model="mission", solved_heads=BOTH)
    seq = CoverageRoutingEnv(n_areas=5, cost_model="mission", solved_heads=BOTH, action_mode="sequential")
    single = CoverageRoutingEnv(n_areas=5, cost_model="mission", solved_heads=BOTH)
    vec.reset()
    returns = np.zeros(3)
    orders = [np.array([4, 2, 0, 1, 3]), np.array([0, 1, 2, 3, 4]), np.array([1, 3, 0, 4, 2])]
    for t in range(5):
        vec.step_async(np.array([[o[t], 0, 0] for o in orders]))
        _, rewards, dones, infos = vec.step_wait()
        returns += rewards
    assert dones.all()
    for b, info in enumerate(infos):
        plan, mission = info["plan"], info["mission"]
        assert returns[b] == pytest.approx(-plan.cost, rel=1e-12)
        total, ref, _ = play_env(single, mission, orders[b], 0, 0)
        assert np.array_equal(ref.corners, plan.corners) and np.array_equal(ref.patterns, plan.patterns)
        seq.reset(options={"mission": mission})
        seq_total = 0.0
        for a in orders[b]:  # one decision per area: the solved heads are skipped
            _, r, term, _, seq_info = seq.step(int(a))
            seq_total += r
        assert term and seq_total == total
        assert np.array_equal(seq_info["plan"].corners, plan.corners)


# ----------------------------------------------------------------------------------- player
def make_policy(n: int = 7, seed: int = 0, cost_model: str = "transit") -> RouteFormerPolicy:
    """A tiny policy on the env's spaces for ``cost_model`` (a penalty adds an observation key)."""
    th.manual_seed(seed)
    env = CoverageRoutingEnv(n_areas=n, cost_model=cost_model)
    return RouteFormerPolicy(env.observation_space, env.action_space, lambda _: 1e-3, **TINY)


@pytest.mark.parametrize("cost_model", ["mission", "tsp", "turns"])
def test_player_scores_the_order_with_the_dp_and_learns_only_the_order(cost_model: str, request) -> None:
    """Log-probabilities and entropies are those of the area head alone (as with start and pattern
    fixed to 0), the cost is the DP plan's (never above the placeholder plan's), teacher forcing
    forces the order only, and the plans are those of the env."""
    if cost_model == "turns":
        request.getfixturevalue("turns")
    missions = make_missions("paper", 7, 3, seed=2) + make_missions("paper", 4, 1, seed=3)
    policy = make_policy(cost_model=cost_model)
    solved = EpisodePlayer(policy, cost_model=cost_model, solved_heads=BOTH)
    fixed = EpisodePlayer(policy, cost_model=cost_model, fixed_heads={"start": 0, "pattern": 0})
    obs = solved.observe(missions)
    with th.no_grad():
        ep = solved.play(obs, with_entropy=True)
        ref = fixed.play(obs, actions=ep.actions, with_entropy=True)
        forced = solved.play(obs, actions=ep.solved_actions)  # the DP's modes are not forced
    assert (ep.actions[..., 1:] == 0).all()
    assert th.allclose(ep.log_prob, ref.log_prob, atol=1e-6) and th.allclose(ep.entropy, ref.entropy)
    assert th.allclose(forced.log_prob, ep.log_prob, atol=1e-6)
    assert (ep.costs <= ref.costs + 1e-6).all()
    for b, m in enumerate(missions):
        order, corners, patterns = ep.decisions(b)
        env = CoverageRoutingEnv(n_areas=m.n_areas, max_areas=7, cost_model=cost_model, solved_heads=BOTH)
        total, plan, _ = play_env(env, m, order, 0, 0)
        assert np.array_equal(plan.corners, corners) and np.array_equal(plan.patterns, patterns)
        assert float(ep.costs[b]) == pytest.approx(-total, rel=1e-5)
    with pytest.raises(ValueError, match="head 'start' is in both fixed_heads and solved_heads"):
        EpisodePlayer(policy, fixed_heads={"start": 0}, solved_heads=BOTH)


# ------------------------------------------------------------------- REINFORCE / Imitation / Planner
def test_reinforce_trains_with_solved_heads_and_the_planner_plans_exact_modes(tmp_path) -> None:
    env = CoverageRoutingVecEnv(8, n_areas=5, seed=0, solved_heads=BOTH)
    algo = REINFORCE(
        "RouteFormerPolicy", env, baseline="exponential", policy_kwargs=TINY, seed=0, epoch_size=32
    )
    before = [p.detach().clone() for p in algo.policy.parameters()]
    algo.learn(total_timesteps=3 * 8 * 5)
    assert algo.episode_kwargs["solved_heads"] == BOTH
    assert any(not th.equal(a, b) for a, b in zip(before, algo.policy.parameters()))
    costs, log_prob, _, _ = algo.play(algo.policy, algo.draw_missions(4), deterministic=False)
    assert log_prob.requires_grad and costs.shape == (4,)
    algo.save(tmp_path / "solved.zip")

    planner = Planner.load(tmp_path / "solved.zip", trusted=True)  # the solved heads come with the checkpoint
    assert planner.backend.solved_heads == BOTH
    missions = make_missions("paper", 5, 3, seed=9)
    for decode in ("greedy", "sample", "symmetry"):
        plans = planner.plan(missions, decode=decode, samples=2)
        refined = planner.plan(missions, decode=decode, samples=2, refine="mode_dp")
        for m, p, q in zip(missions, plans, refined):
            dp = solve(m, "mode_dp", order=p.order)
            assert np.array_equal(p.corners, dp.corners) and np.array_equal(p.patterns, dp.patterns)
            assert p.cost == q.cost and np.array_equal(p.order, q.order)  # mode_dp: nothing to do
    searched = planner.plan(missions, refine="local_search")
    assert all(s.cost <= p.cost + 1e-12 for s, p in zip(searched, planner.plan(missions)))

    # a weights-only export keeps the solved heads in its metadata (the planner must solve them too)
    from rf_sb3.models.registry import ModelInfo
    from rf_sb3.models.weights import export_checkpoint

    weights = export_checkpoint(
        tmp_path / "solved.zip", tmp_path / "w.zip", ModelInfo(name="w"), trusted=True
    )
    shipped = Planner.load(weights)
    assert shipped.backend.solved_heads == BOTH
    assert [p.cost for p in shipped.plan(missions)] == [p.cost for p in planner.plan(missions)]


def test_imitation_forces_the_order_only() -> None:
    env = CoverageRoutingVecEnv(4, n_areas=5, seed=0, solved_heads=BOTH)
    algo = Imitation(
        "RouteFormerPolicy", env, policy_kwargs=TINY, seed=0, n_workers=0, val_missions=4, eval_freq=0
    )
    assert algo.player.solved_heads == BOTH
    algo.learn(total_timesteps=2 * 8 * 5)
    labels = algo._next_labels()
    log_prob, costs = algo.teacher_forced(labels, 0.01)
    assert th.isfinite(log_prob).all() and costs.shape == log_prob.shape
