"""``Planner.load`` on a real (tiny, untrained) MaskablePPO + RouteFormerPolicy zip, through the env."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from _env_helpers import save_tiny_maskable_ppo

from envs import CoverageRoutingEnv, make_missions, plan_cost
from rf_sb3.planner import Planner

MAX_AREAS = 10


@pytest.fixture(scope="module")
def model_zip(tmp_path_factory) -> Path:
    return save_tiny_maskable_ppo(tmp_path_factory.mktemp("model") / "tiny.zip", 8, MAX_AREAS)


@pytest.fixture(scope="module")
def missions():
    # different sizes in one batch, all within the model's max_areas
    return make_missions("paper", 6, 2, seed=0) + make_missions("large", MAX_AREAS, 1, seed=1)


def test_load_detects_maskable_ppo(model_zip: Path) -> None:
    from sb3_contrib import MaskablePPO

    from rf_sb3.models.checkpoints import detect_algo

    assert detect_algo(model_zip) == "maskable_ppo"
    planner = Planner.load(model_zip, trusted=True)
    assert planner.max_areas is None and planner.backend.trained_areas == MAX_AREAS
    assert isinstance(planner.backend.model, MaskablePPO)


def env_greedy_decisions(model, missions) -> list[np.ndarray]:
    """The reference: each mission in its own ``CoverageRoutingEnv``, stepped with
    ``model.predict(obs, deterministic=True, action_masks=...)`` (what the planner did before the
    episode player)."""
    out = []
    for m in missions:
        env = CoverageRoutingEnv(n_areas=m.n_areas, max_areas=MAX_AREAS, sweep_width=m.sweep_width)
        obs, _ = env.reset(options={"mission": m})
        steps, done = [], False
        while not done:
            action, _ = model.predict(obs, deterministic=True, action_masks=env.action_masks())
            obs, _, done, _, _ = env.step(action)
            steps.append(np.asarray(action).reshape(-1)[:3])
        out.append(np.stack(steps))
    return out


def test_greedy_matches_the_env_stepped_model(model_zip: Path, missions) -> None:
    """Planner greedy plans = the env stepped with ``model.predict`` (the plans of before), for
    missions of different sizes in one batch."""
    from sb3_contrib import MaskablePPO

    planner = Planner.load(model_zip, cost_model="mission", trusted=True)
    plans = planner.plan(missions)
    reference = env_greedy_decisions(MaskablePPO.load(model_zip, device="cpu"), missions)
    for m, p, a in zip(missions, plans, reference):
        assert np.array_equal(p.order, a[:, 0])
        assert np.array_equal(p.corners, a[:, 1])
        assert np.array_equal(p.patterns, a[:, 2])
        assert p.cost == pytest.approx(plan_cost(m, p, "mission"), rel=1e-12)
        assert p.info["method"] == "policy" and p.info["waypoints"].shape[1] == 2
    assert [p.cost for p in planner.plan(missions)] == [p.cost for p in plans]  # deterministic
    alone = [planner.plan(m) for m in missions]  # batch of one: the same plans
    assert [p.order.tolist() for p in alone] == [p.order.tolist() for p in plans]


def test_sample_and_symmetry_decoding(model_zip: Path, missions) -> None:
    planner = Planner.load(model_zip, seed=3, trusted=True)
    greedy = planner.plan(missions)
    sampled = planner.plan(missions, decode="sample", samples=4)
    again = Planner.load(model_zip, seed=3, trusted=True).plan(missions, decode="sample", samples=4)
    assert [p.cost for p in sampled] == [p.cost for p in again]  # seeded
    sym = planner.plan(missions, decode="symmetry")
    for m, g, s in zip(missions, greedy, sym):
        assert s.info["candidates"] == 8
        assert s.cost <= g.cost + 1e-9  # the identity transform is one of the eight
        assert s.cost == pytest.approx(plan_cost(m, s, "transit"), rel=1e-12)
    refined = planner.plan(missions, refine="local_search")
    assert all(r.cost <= g.cost + 1e-12 for r, g in zip(refined, greedy))


def test_missions_beyond_the_built_size_plan_and_a_cap_refuses_them(model_zip: Path) -> None:
    mission = make_missions("paper", 12, 1, seed=0)[0]
    plan = Planner.load(model_zip, trusted=True).plan(mission)
    assert sorted(plan.order.tolist()) == list(range(12))
    with pytest.raises(ValueError, match=f"has 12 areas; this planner is capped at {MAX_AREAS}"):
        Planner.load(model_zip, max_areas=MAX_AREAS, trusted=True).plan(mission)


def test_cli_plans_with_a_model(model_zip: Path, tmp_path: Path, capsys) -> None:
    import json

    from rf_sb3.cli import main
    from rf_sb3.io import qgc_waypoints

    fields = Path(__file__).parent / "data" / "fields_zurich.geojson"
    out = tmp_path / "m.plan"
    rc = main(
        [
            "plan",
            str(fields),
            "--model",
            str(model_zip),
            "--trust-checkpoint",
            "--decode",
            "symmetry",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    assert "with policy" in capsys.readouterr().out
    assert len(qgc_waypoints(json.loads(out.read_text()))) > 16
    bad = [
        "plan",
        str(fields),
        "--model",
        str(model_zip),
        "--method",
        "exact",
        "--out",
        str(tmp_path / "x.plan"),
    ]
    assert main(bad) == 2
    assert "cannot be combined with --method exact" in capsys.readouterr().err
    assert not (tmp_path / "x.plan").exists()


def test_reinforce_zip_plans_like_its_own_greedy_decoder(tmp_path: Path) -> None:
    from envs.vec_env import CoverageRoutingVecEnv
    from rf_sb3 import REINFORCE
    from rf_sb3.models.checkpoints import detect_algo

    env = CoverageRoutingVecEnv(4, n_areas=8, max_areas=MAX_AREAS, seed=0)
    model = REINFORCE(
        "RouteFormerPolicy",
        env,
        batch_size=4,
        epoch_size=8,
        baseline="exponential",
        policy_kwargs={"embed_dim": 16, "n_layers": 1, "n_attention_heads": 2, "mode_dim": 8},
        seed=0,
        device="cpu",
    )
    model.learn(16)
    path = tmp_path / "reinforce.zip"
    model.save(path)
    assert detect_algo(path) == "reinforce"
    planner = Planner.load(path, trusted=True)
    assert isinstance(planner.backend.model, REINFORCE)
    missions = make_missions("paper", 7, 4, seed=5)  # REINFORCE plays equal-size missions in lock step
    plans = planner.plan(missions)
    own = model.greedy_costs(model.policy, missions)  # REINFORCE's own whole-episode greedy decoding
    assert np.allclose([p.cost for p in plans], own, rtol=1e-5)
