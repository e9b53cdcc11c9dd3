"""``benchmarks/average_checkpoints.py``: the mean policy of a run's checkpoints, the rest from the last."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import torch as th

from envs.vec_env import CoverageRoutingVecEnv
from rf_sb3 import Imitation

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import average_checkpoints as ac

TINY = dict(embed_dim=16, n_attention_heads=2, n_layers=2)


def _saved(tmp_path: Path, name: str, updates: int, embed_dim: int = 16) -> Path:
    env = CoverageRoutingVecEnv(8, n_areas=5, seed=0)
    model = Imitation(
        "RouteFormerPolicy", env, n_workers=0, val_missions=0, eval_freq=0, seed=0,
        policy_kwargs={**TINY, "embed_dim": embed_dim},
    )  # fmt: skip
    model.learn(updates * 8 * 5)
    path = tmp_path / name
    model.save(path)
    return path


def test_the_average_is_the_mean_policy_and_the_rest_is_the_last_checkpoint(tmp_path: Path) -> None:
    a, b = _saved(tmp_path, "a.zip", 1), _saved(tmp_path, "b.zip", 3)
    out = tmp_path / "avg.zip"
    assert ac.main([str(a), str(b), "--out", str(out)]) == 0
    env = CoverageRoutingVecEnv(8, n_areas=5, seed=0)
    pa, pb, avg = (Imitation.load(p, env=env) for p in (a, b, out))
    sa, sb, sm = pa.policy.state_dict(), pb.policy.state_dict(), avg.policy.state_dict()
    moved = 0
    for key, value in sm.items():
        if value.is_floating_point():
            assert th.allclose(value, (sa[key] + sb[key]) / 2, atol=1e-6), key
            moved += int(not th.equal(sa[key], sb[key]))
        else:
            assert th.equal(value, sb[key]), key  # num_batches_tracked: the last checkpoint's
    assert moved > 10  # the two checkpoints differ, so the test compares real averages
    assert avg._n_updates == 3 and avg.num_timesteps == pb.num_timesteps  # counters of the last
    avg.learn(8 * 5, reset_num_timesteps=False)  # and it resumes
    assert avg._n_updates == 4


def test_other_architectures_and_missing_files_are_clear_errors(tmp_path: Path) -> None:
    a, wide = _saved(tmp_path, "a.zip", 1), _saved(tmp_path, "w.zip", 1, embed_dim=24)
    out = tmp_path / "avg.zip"
    with pytest.raises(SystemExit, match=r"w\.zip: .* has shape"):
        ac.main([str(a), str(wide), "--out", str(out)])
    with pytest.raises(SystemExit, match=r"nope\.zip does not exist"):
        ac.main([str(a), str(tmp_path / "nope.zip"), "--out", str(out)])
    with pytest.raises(SystemExit, match="at least two"):
        ac.main([str(a), "--out", str(out)])
    assert not out.exists()


def test_weighted_mean_interpolates_and_bad_weights_are_clear_errors(tmp_path: Path) -> None:
    a, b = _saved(tmp_path, "a.zip", 1), _saved(tmp_path, "b.zip", 3)
    out = tmp_path / "wise.zip"
    assert ac.main([str(a), str(b), "--weights", "1,3", "--out", str(out)]) == 0
    env = CoverageRoutingVecEnv(8, n_areas=5, seed=0)
    sa, sb, sm = (Imitation.load(p, env=env).policy.state_dict() for p in (a, b, out))
    for key, value in sm.items():
        if value.is_floating_point():
            assert th.allclose(value, 0.25 * sa[key] + 0.75 * sb[key], atol=1e-6), key
    bad = tmp_path / "bad.zip"
    with pytest.raises(SystemExit, match="1 weights for 2 checkpoints"):
        ac.main([str(a), str(b), "--weights", "1", "--out", str(bad)])
    with pytest.raises(SystemExit, match="weights must be >= 0"):
        ac.main([str(a), str(b), "--weights", "1,-1", "--out", str(bad)])
    with pytest.raises(SystemExit):
        ac.main([str(a), str(b), "--weights", "1,x", "--out", str(bad)])
    assert not bad.exists()
