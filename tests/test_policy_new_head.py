"""A new decision head plugs in: one env head class plus one decoder module registered by name."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from _env_helpers import DirectionHead
from sb3_contrib import MaskablePPO

from envs import CoverageRoutingEnv
from envs.heads import HEADS, register_head
from rf_sb3.policy import DECODERS, HeadDecoder, RouteFormerPolicy, register_decoder
from rf_sb3.policy.attention_ops import gather_rows

th.set_num_threads(1)
CYCLE = ("area", "start", "pattern", "direction")
SMALL = {"embed_dim": 16, "n_layers": 1, "n_attention_heads": 2, "mode_dim": 8}


class _DirectionDecoder(HeadDecoder):
    """Toy decoder: logits from the chosen area's embedding; mask from ``direction_mask``."""

    def __init__(self, cfg):
        super().__init__(cfg)
        self.out = th.nn.Linear(cfg.embed_dim, 2)

    @property
    def n_choices(self) -> int:
        return 2

    def mask(self, enc, state, prefix):
        table = enc.mission.extra["direction_mask"] > 0.5  # (B, N, K, P, 2)
        b = th.arange(table.shape[0]).view(-1, *([1] * (prefix[0].dim() - 1)))
        return table[b, prefix[0], prefix[1], prefix[2]]

    def logits(self, enc, state, prefix):
        return self.out(gather_rows(enc.nodes, prefix[0]))


@pytest.fixture
def direction_head():
    register_head(DirectionHead)
    register_decoder("direction")(_DirectionDecoder)
    yield
    HEADS.pop("direction")
    DECODERS.pop("direction")


def test_new_head_trains_and_respects_its_mask(direction_head) -> None:
    env = CoverageRoutingEnv(n_areas=4, heads=CYCLE)
    model = MaskablePPO(
        RouteFormerPolicy, env, policy_kwargs={**SMALL, "heads": CYCLE}, n_steps=16, batch_size=16, seed=0
    )
    model.learn(32)
    obs, _, done = env.reset(seed=1)[0], 0.0, False
    while not done:
        tobs = model.policy.obs_to_tensor(obs)[0]
        with th.no_grad():
            dist = model.policy.get_distribution(tobs)
            action = dist.sample()
            j, k = action[:, 0], action[:, 1]
            for z, both in ((0, False), (1, False), (2, True)):
                p = dist.head_log_probs(3, (j, k, th.full_like(j, z))).exp()[0]
                assert p.sum().item() == pytest.approx(1.0, abs=1e-6)
                assert (p[1].item() > 0) == both  # only the spiral may turn clockwise
            assert np.isfinite(dist.entropy().item())
        assert action[0, 3] == 0 or action[0, 2] == 2
        obs, _, done, _, _ = env.step(action[0].numpy())


def test_a_head_without_decoder_is_named(direction_head) -> None:
    env = CoverageRoutingEnv(n_areas=4, heads=CYCLE)
    DECODERS.pop("direction")
    with pytest.raises(ValueError, match="no decoder module registered for head 'direction'"):
        RouteFormerPolicy(env.observation_space, env.action_space, lambda _: 1e-3, heads=CYCLE)
    DECODERS["direction"] = _DirectionDecoder
