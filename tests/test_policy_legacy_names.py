"""``n_attention_heads`` and its old name ``n_heads``: users are warned, saved models load silently."""

from __future__ import annotations

import warnings
from pathlib import Path

import pytest
import torch as th
import yaml
from sb3_contrib import MaskablePPO

from envs import CoverageRoutingEnv
from envs.vec_env import CoverageRoutingVecEnv
from rf_sb3 import REINFORCE
from rf_sb3.algos.imitation import Imitation
from rf_sb3.policy import RouteFormerPolicy
from rf_sb3.policy.legacy_names import saved_policy_kwargs, translate_policy_kwargs
from rf_sb3.policy.observation import action_space, observation_space
from rf_sb3.policy_backend import load_model
from rf_sb3.train_config import load_config, parse_overrides

ROOT = Path(__file__).resolve().parents[1]
TINY = {"embed_dim": 16, "n_layers": 1, "mode_dim": 8}


def _policy(**kwargs) -> RouteFormerPolicy:
    th.manual_seed(0)
    return RouteFormerPolicy(observation_space(5), action_space(5), lambda _: 1e-3, **TINY, **kwargs)


def test_old_keyword_warns_and_builds_the_same_policy() -> None:
    with pytest.warns(DeprecationWarning, match="'n_heads' is deprecated; use 'n_attention_heads'"):
        old = _policy(n_heads=2)
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        new = _policy(n_attention_heads=2)
    assert old.n_attention_heads == new.n_attention_heads == 2
    assert old.decoders["area"].cfg.n_attention_heads == 2
    assert old.state_dict().keys() == new.state_dict().keys()
    for key, value in new.state_dict().items():
        assert th.equal(old.state_dict()[key], value), key
    assert old._get_constructor_parameters()["n_attention_heads"] == 2
    assert "n_heads" not in old._get_constructor_parameters()
    with pytest.warns(DeprecationWarning):
        assert old.n_heads == 2


def test_conflicting_old_and_new_keyword_is_rejected() -> None:
    with pytest.raises(ValueError, match=r"both 'n_heads'=2 .* and 'n_attention_heads'=4"):
        translate_policy_kwargs({"n_heads": 2, "n_attention_heads": 4})
    with pytest.raises(ValueError, match="give 'n_attention_heads' only"):
        _policy(n_heads=2, n_attention_heads=4)
    assert translate_policy_kwargs({"n_heads": 4, "n_attention_heads": 4}) == {"n_attention_heads": 4}
    assert translate_policy_kwargs(None) == {}


def test_algorithm_warns_its_user_once_and_saves_the_new_name(tmp_path: Path) -> None:
    env = CoverageRoutingVecEnv(4, n_areas=5, seed=0)
    with pytest.warns(DeprecationWarning) as record:
        model = REINFORCE(
            "RouteFormerPolicy", env, baseline="exponential", epoch_size=8, seed=0,
            policy_kwargs={**TINY, "n_heads": 2},
        )  # fmt: skip
    assert len([w for w in record if issubclass(w.category, DeprecationWarning)]) == 1
    assert record[0].filename == __file__  # attributed to the caller's line
    assert model.policy_kwargs["n_attention_heads"] == 2 and "n_heads" not in model.policy_kwargs
    model.save(tmp_path / "m.zip")
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        loaded = REINFORCE.load(tmp_path / "m.zip")
    assert loaded.policy.n_attention_heads == 2


def _old_maskable_ppo_zip(path: Path) -> MaskablePPO:
    """A MaskablePPO zip whose policy_kwargs say ``n_heads`` (as saved before the rename)."""
    with saved_policy_kwargs():
        model = MaskablePPO(
            RouteFormerPolicy, CoverageRoutingEnv(n_areas=5), policy_kwargs={**TINY, "n_heads": 2}, n_steps=8
        )
    assert "n_heads" in model.policy_kwargs
    model.save(path)
    return model


def test_saved_models_with_the_old_name_load_silently_with_identical_weights(tmp_path: Path) -> None:
    original = _old_maskable_ppo_zip(tmp_path / "ppo.zip")
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        loaded = load_model(tmp_path / "ppo.zip", algo="maskable_ppo", trusted=True)
        shipped = load_model(ROOT / "rf_sb3" / "models" / "paper.zip")  # weights-only zip: n_heads: 8
        checkpoint = Imitation.load(ROOT / "training_checkpoints" / "paper.zip", device="cpu")
    assert loaded.policy.n_attention_heads == 2
    for key, value in original.policy.state_dict().items():
        assert th.equal(loaded.policy.state_dict()[key], value), key
    assert shipped.policy.n_attention_heads == 8 and checkpoint.policy.n_attention_heads == 8
    assert checkpoint.policy_kwargs["n_attention_heads"] == 8 and "n_heads" not in checkpoint.policy_kwargs
    from stable_baselines3.common.save_util import load_from_zip_file

    for path, model in (
        (ROOT / "rf_sb3" / "models" / "paper.zip", shipped),
        (ROOT / "training_checkpoints" / "paper.zip", checkpoint),
    ):
        _, stored, _ = load_from_zip_file(path, device="cpu", print_system_info=False)
        for key, value in stored["policy"].items():  # the weights as stored, unchanged by the translation
            assert th.equal(model.policy.state_dict()[key].cpu(), value.cpu()), (path.name, key)


def test_configs_with_the_old_name_are_translated_silently(tmp_path: Path) -> None:
    conf = tmp_path / "old.yml"
    conf.write_text(
        yaml.safe_dump({"RouteFormer/CoverageRouting-v0": {"policy_kwargs": {"n_heads": 4, "embed_dim": 32}}})
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        assert load_config(conf)["policy_kwargs"] == {"n_attention_heads": 4, "embed_dim": 32}
        assert parse_overrides(["policy_kwargs.n_heads:2"]) == {"policy_kwargs": {"n_attention_heads": 2}}
    for algo in ("reinforce", "imitation", "ppo_mask"):
        kwargs = load_config(None, algo=algo)["policy_kwargs"]
        assert kwargs["n_attention_heads"] == 8 and "n_heads" not in kwargs
