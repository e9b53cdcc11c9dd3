"""The RouteFormer policy: Gated-GCN encoder, one attention decoder per decision head, critic.

Under ``MaskablePPO`` the policy is used through the SB3 interface (every call encodes its
observation). Whole-episode algorithms encode once and decode on the encoding
(``rollout``: :func:`rf_sb3.policy.player.rollout`)::

    obs = to_tensors(reset_observation(missions), policy.device)   # or policy.obs_to_tensor(vec_obs)[0]
    enc = policy.encode(obs)                      # once per mission per episode (with gradients)
    roll = rollout(policy, obs, encoding=enc)     # sample a whole episode: roll.actions (B, T, 3)
    cost = tour_cost(enc.mission, roll.actions, roll.live)          # (B,), = envs.plan_cost
    loss = ((cost - baseline) * roll.log_prob).mean()               # roll.log_prob (B,) = Σ_t log p

    # or, with missions of any sizes and the cost: rf_sb3.policy.player.EpisodePlayer
    player = EpisodePlayer(policy, cost_model="transit")
    ep = player.play(player.observe(missions))    # ep.costs (B,), ep.log_prob (B,)

    # step by step instead (e.g. alongside an env): state = DecodeState.from_obs(obs)
    dist = policy.decode_step(enc, state)         # joint distribution of one step
    a = dist.sample(); lp = dist.log_prob(a)      # (B, 3), (B,)
    state = state.advance(enc.mission, a)

    # log-probabilities of stored episodes, from the stored encoding (teacher forcing)
    lp = rollout(policy, obs, actions=roll.actions, encoding=enc).log_prob

``enc.index(rows)`` repeats missions without re-encoding (several rollouts per mission).
"""

from __future__ import annotations

from rf_sb3.policy.decoder_base import DecoderConfig, HeadDecoder
from rf_sb3.policy.decoders import DECODERS, register_decoder
from rf_sb3.policy.distribution import RouteFormerDistribution
from rf_sb3.policy.encoder import GatedGCNEncoder
from rf_sb3.policy.norm import NORMS
from rf_sb3.policy.observation import reset_observation, to_tensors
from rf_sb3.policy.player import EpisodePlayer
from rf_sb3.policy.rollout import Rollout, tour_cost
from rf_sb3.policy.routeformer_policy import RouteFormerPolicy
from rf_sb3.policy.state import DecodeState, Encoding, MissionTensors

__all__ = [
    "DECODERS",
    "NORMS",
    "DecodeState",
    "DecoderConfig",
    "Encoding",
    "EpisodePlayer",
    "GatedGCNEncoder",
    "HeadDecoder",
    "MissionTensors",
    "Rollout",
    "RouteFormerDistribution",
    "RouteFormerPolicy",
    "register_decoder",
    "reset_observation",
    "to_tensors",
    "tour_cost",
]
