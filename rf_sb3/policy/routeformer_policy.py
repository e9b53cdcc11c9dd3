"""``RouteFormerPolicy``: the RouteFormer network as an sb3-contrib ``MaskableActorCriticPolicy``.

Under ``MaskablePPO`` every call (``forward``, ``evaluate_actions``, ``get_distribution``,
``predict_values``) encodes the observation it is given. Algorithms that decode whole episodes
(REINFORCE, greedy planning) call :meth:`RouteFormerPolicy.encode` once and then
:meth:`RouteFormerPolicy.decode_step` on that encoding (whole episodes: :mod:`rf_sb3.policy.player`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from sb3_contrib.common.maskable.policies import MaskableActorCriticPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from torch import nn

from rf_sb3.policy.decoder_base import DecoderConfig
from rf_sb3.policy.decoders import make_decoder
from rf_sb3.policy.distribution import RouteFormerDistribution
from rf_sb3.policy.encoder import GatedGCNEncoder
from rf_sb3.policy.state import DecodeState, Encoding, MissionTensors, check_observation_space

DEFAULT_HEADS: tuple[str, ...] = ("area", "start", "pattern")
DEFAULT_NORM = "batch"


class _ObservationPassthrough(BaseFeaturesExtractor):
    """Placeholder features extractor: the policy reads the observation dict itself."""

    def __init__(self, observation_space: spaces.Space, features_dim: int = 1):
        super().__init__(observation_space, features_dim)

    def forward(self, observations: PyTorchObs) -> PyTorchObs:  # type: ignore[override]
        return observations


class RouteFormerCritic(nn.Module):
    """State value from the encoding and the decoding state (two linear layers).

    Input: ``[h_G, mean of the unvisited areas' h, h_first, h_last, fraction visited]`` (zeros for
    ``h_first``/``h_last`` before the first step).

    :param embed_dim: ``d``
    """

    def __init__(self, embed_dim: int):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(4 * embed_dim + 1, embed_dim), nn.ReLU(), nn.Linear(embed_dim, 1))

    def forward(self, enc: Encoding, state: DecodeState) -> th.Tensor:
        """:return: ``(B, 1)``"""
        b = th.arange(enc.batch_size, device=enc.nodes.device)
        left = state.area_valid.to(enc.nodes.dtype)
        unvisited = (enc.nodes * left[..., None]).sum(1) / left.sum(1, keepdim=True).clamp_min(1.0)
        started = (state.first >= 0)[:, None].to(enc.nodes.dtype)
        first = enc.nodes[b, state.first.clamp_min(0)] * started
        last = enc.nodes[b, state.last.clamp_min(0)] * started
        n_real = enc.mission.area_mask.sum(1, keepdim=True).clamp_min(1).to(enc.nodes.dtype)
        frac = state.step[:, None].to(enc.nodes.dtype) / n_real
        return self.net(th.cat([enc.graph, unvisited, first, last, frac], dim=-1))


class RouteFormerPolicy(MaskableActorCriticPolicy):
    """Gated-GCN encoder, one attention decoder per decision head, and a critic.

    :param observation_space: the env's Dict observation (``docs/observation.md``, joint mode)
    :param action_space: ``MultiDiscrete([N, K, P])`` (one dimension per head)
    :param lr_schedule: learning-rate schedule
    :param n_layers: encoder layers ``L``
    :param embed_dim: encoder embedding ``d1`` (and Network I's)
    :param n_attention_heads: attention heads of Network I (Networks II and III use 1)
    :param norm: encoder normalization: ``"batch"`` (default: masked BatchNorm, running statistics in
        eval mode, so batch-independent at inference; chosen by the measurement in ``docs/benchmarks.md``
        ``### Normalization``), ``"batch_stats"`` (batch statistics always), ``"layer"``, ``"none"``
    :param aggregation: ``"mean"``, ``"max"`` or ``"sum"``
    :param knn: ``None`` (all areas are neighbours) or ``k`` nearest areas
    :param edge_features: the encoder's edge features: ``"center"`` (default: the center distance,
        the paper's) or ``"corners"`` (the center distance and the ``K × K`` corner-to-corner
        distances, computed from the observation's corners; see
        :mod:`rf_sb3.policy.encoder`). A ``"corners"`` policy can be warm-started exactly from a
        ``"center"`` one (:func:`rf_sb3.algos.warm_start.init_policy_from`)
    :param distance_bias: ``α`` of the area head's bias ``-α · log2(n) · d`` (the shortest leg from
        the current position into each area; :mod:`rf_sb3.policy.distance_bias`); ``0``: none,
        the paper's form. With a bias the policy decodes through the general step loop
    :param learn_distance_bias: learn ``α`` (initialized at ``distance_bias``) instead of fixing it
    :param candidate_areas: ``None`` (the paper's: the area head chooses among every unvisited
        area) or ``k``: from the second step on it sees and scores only the ``k`` unvisited areas
        with the shortest leg from the current position (:mod:`rf_sb3.policy.candidate_view`)
    :param tanh_clip: ``M`` of the ``M · tanh`` logit clipping
    :param mode_dim: embedding ``d2 = d3`` of Networks II and III
    :param head_context: add the chosen area's encoder embedding to the queries of Networks II/III
    :param heads: decision-head names in action order; each must have a registered decoder
    :param compile_encoder: run the encoder's layers through ``torch.compile`` (see
        :class:`~rf_sb3.policy.encoder.GatedGCNEncoder` ``compile_layers``: off by default, equal
        to eager mode only to float rounding, falls back to eager mode where compiling fails)
    :param optimizer_class: optimizer
    :param optimizer_kwargs: optimizer keyword arguments (Adam default: ``eps=1e-5``, as SB3)
    :param normalize_images: unused (no images); kept for SB3's constructor contract
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        n_layers: int = 3,
        embed_dim: int = 128,
        n_attention_heads: int = 8,
        norm: str = DEFAULT_NORM,
        aggregation: str = "mean",
        knn: int | None = None,
        tanh_clip: float = 10.0,
        mode_dim: int = 32,
        head_context: bool = True,
        heads: Sequence[str] = DEFAULT_HEADS,
        compile_encoder: bool = False,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = False,
        edge_features: str = "center",
        distance_bias: float = 0.0,
        learn_distance_bias: bool = False,
        candidate_areas: int | None = None,
    ):
        n, k, p = check_observation_space(observation_space)
        if not isinstance(action_space, spaces.MultiDiscrete):
            raise ValueError(
                f"RouteFormerPolicy needs a MultiDiscrete joint action space, got {action_space}"
            )
        heads = tuple(heads)
        nvec = [int(x) for x in np.asarray(action_space.nvec).reshape(-1)]
        if observation_space["action_mask"].shape[0] != sum(nvec):
            raise ValueError(
                f"observation key 'action_mask' has {observation_space['action_mask'].shape[0]} entries but the "
                f"action space {nvec} needs {sum(nvec)} (one per choice of every head)"
            )
        if len(nvec) != len(heads):
            raise ValueError(
                f"action space has {len(nvec)} dimensions but {len(heads)} heads {heads} were given"
            )
        self.n_layers, self.embed_dim, self.n_attention_heads = n_layers, embed_dim, n_attention_heads
        self.norm, self.aggregation, self.knn, self.tanh_clip = norm, aggregation, knn, tanh_clip
        self.mode_dim, self.head_context, self.heads = mode_dim, head_context, heads
        self.compile_encoder = compile_encoder
        self.edge_features = edge_features
        if isinstance(distance_bias, bool) or not isinstance(distance_bias, (int, float)):
            raise ValueError(f"distance_bias must be a number (alpha; 0: off), got {distance_bias!r}")
        if not np.isfinite(distance_bias):
            raise ValueError(f"distance_bias must be finite, got {distance_bias!r}")
        if learn_distance_bias and distance_bias == 0:
            raise ValueError("learn_distance_bias needs a nonzero distance_bias to start from")
        self.distance_bias, self.learn_distance_bias = float(distance_bias), bool(learn_distance_bias)
        if candidate_areas is not None and (
            isinstance(candidate_areas, bool)
            or not isinstance(candidate_areas, (int, np.integer))
            or candidate_areas < 1
        ):
            raise ValueError(
                f"candidate_areas must be None or a positive integer (k areas in view), got {candidate_areas!r}"
            )
        self.candidate_areas = None if candidate_areas is None else int(candidate_areas)
        self._sizes = (n, k, p)
        self._nvec = nvec
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            net_arch=[],
            activation_fn=nn.ReLU,
            ortho_init=False,
            features_extractor_class=_ObservationPassthrough,
            features_extractor_kwargs=None,
            share_features_extractor=True,
            normalize_images=normalize_images,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
        )

    # ------------------------------------------------------------- building
    def _build(self, lr_schedule: Schedule) -> None:
        n, k, p = self._sizes
        self.encoder = GatedGCNEncoder(
            n_corners=k,
            embed_dim=self.embed_dim,
            n_layers=self.n_layers,
            norm=self.norm,
            aggregation=self.aggregation,
            knn=self.knn,
            compile_layers=self.compile_encoder,
            edge_features=self.edge_features,
        )
        cfg = DecoderConfig(
            embed_dim=self.embed_dim,
            n_attention_heads=self.n_attention_heads,
            mode_dim=self.mode_dim,
            tanh_clip=self.tanh_clip,
            head_context=self.head_context,
            n_areas=n,
            n_corners=k,
            n_patterns=p,
        )
        self.decoders = nn.ModuleDict({name: make_decoder(name, cfg) for name in self.heads})
        if self.candidate_areas is not None and "area" in self.decoders:
            from rf_sb3.policy.candidate_view import CandidateAreaDecoder

            self.decoders["area"] = CandidateAreaDecoder(
                cfg, self.candidate_areas, self.distance_bias, self.learn_distance_bias
            )
        elif self.distance_bias != 0 and "area" in self.decoders:
            from rf_sb3.policy.distance_bias import DistanceBiasedAreaDecoder

            self.decoders["area"] = DistanceBiasedAreaDecoder(
                cfg, self.distance_bias, self.learn_distance_bias
            )
        sizes = [d.n_choices for d in self.decoders.values()]
        if sizes != self._nvec:
            raise ValueError(f"heads {self.heads} have sizes {sizes} but the action space is {self._nvec}")
        self.critic = RouteFormerCritic(self.embed_dim)
        self.optimizer = self.optimizer_class(self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super(MaskableActorCriticPolicy, self)._get_constructor_parameters()
        data.update(
            dict(
                lr_schedule=self._dummy_schedule,
                n_layers=self.n_layers,
                embed_dim=self.embed_dim,
                n_attention_heads=self.n_attention_heads,
                norm=self.norm,
                aggregation=self.aggregation,
                knn=self.knn,
                tanh_clip=self.tanh_clip,
                mode_dim=self.mode_dim,
                head_context=self.head_context,
                heads=self.heads,
                compile_encoder=self.compile_encoder,
                edge_features=self.edge_features,
                distance_bias=self.distance_bias,
                learn_distance_bias=self.learn_distance_bias,
                candidate_areas=self.candidate_areas,
                optimizer_class=self.optimizer_class,
                optimizer_kwargs=self.optimizer_kwargs,
            )
        )
        return data

    def with_max_areas(self, max_areas: int, share_parameters: bool = False) -> RouteFormerPolicy:
        """A policy with this one's weights, device and mode for missions of up to ``max_areas`` areas.

        No parameter depends on ``N``, so a policy trained at one size evaluates at any other.

        :param max_areas: the new policy's ``N``
        :param share_parameters: the new policy holds *this* policy's parameter and buffer
            tensors (a view for another size: what one trains, the other sees, and gradients
            of either land on the same tensors; its ``optimizer`` is this policy's) instead of
            copies of them. Mixed-size training plays each size with such a view.
        """
        from envs.config import EnvConfig, build_spaces

        obs_space, act_space = build_spaces(
            EnvConfig.make(n_areas=max_areas, max_areas=max_areas, heads=self.heads)
        )
        data = self._get_constructor_parameters()
        data.update(observation_space=obs_space, action_space=act_space)
        new = type(self)(**data)
        if share_parameters:
            own = dict(self.named_modules())
            for name, module in new.named_modules():
                source = own[name]
                for key in module._parameters:
                    module._parameters[key] = source._parameters[key]
                for key in module._buffers:
                    module._buffers[key] = source._buffers[key]
            new.optimizer = self.optimizer
        else:
            new.load_state_dict(self.state_dict())
            new.to(self.device)
        new.set_training_mode(self.training)
        return new

    # -------------------------------------------------- encode / decode API
    def encode(self, obs: PyTorchObs, precompute: bool = True) -> Encoding:
        """Encode a batch of observations (any step of the episode: only static keys are read).

        :param obs: dict of ``(B, ...)`` tensors as in ``docs/observation.md``
        :param precompute: also compute the decoders' static tensors (not needed for values only)
        """
        if not isinstance(obs, dict):
            raise TypeError(f"RouteFormerPolicy expects a dict observation, got {type(obs).__name__}")
        mission = MissionTensors.from_obs(obs)
        nodes = self.encoder(mission.corners, mission.centers, mission.area_mask)
        real = mission.area_mask.to(nodes.dtype)
        graph = nodes.sum(1) / real.sum(1, keepdim=True).clamp_min(1.0)
        enc = Encoding(nodes=nodes, graph=graph, mission=mission, cache={})
        for name, dec in self.decoders.items():
            enc.fixed[name] = dec.is_fixed(enc)
            if precompute and not enc.fixed[name]:
                enc.cache[name] = dec.precompute(enc)
        return enc

    def decode_step(
        self,
        encoding: Encoding,
        state: DecodeState,
        action_masks: np.ndarray | th.Tensor | None = None,
        allow_empty: bool = False,
    ) -> RouteFormerDistribution:
        """The joint distribution of one step, reusing ``encoding``.

        :param encoding: from :meth:`encode`
        :param state: this step's :class:`DecodeState`
        :param action_masks: optional flat ``(B, N + K + P)`` mask (AND with the observation's)
        :param allow_empty: finished rows decode to a point mass instead of raising
        """
        return RouteFormerDistribution(
            list(self.decoders.values()), encoding, state, action_masks=action_masks, allow_empty=allow_empty
        )

    # ------------------------------------------------------- SB3 interface
    def _distribution_and_state(
        self, obs: PyTorchObs, action_masks: np.ndarray | th.Tensor | None
    ) -> tuple[RouteFormerDistribution, Encoding, DecodeState]:
        enc = self.encode(obs)
        state = DecodeState.from_obs(obs)
        return self.decode_step(enc, state, action_masks), enc, state

    def forward(  # type: ignore[override]
        self, obs: PyTorchObs, deterministic: bool = False, action_masks: np.ndarray | None = None
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """Sample (or pick greedily) actions.

        :return: actions ``(B, H)``, values ``(B, 1)``, joint log-probabilities ``(B,)``
        """
        dist, enc, state = self._distribution_and_state(obs, action_masks)
        actions = dist.get_actions(deterministic=deterministic)
        log_prob = dist.log_prob(actions)
        return actions, self.critic(enc, state), log_prob

    def evaluate_actions(  # type: ignore[override]
        self, obs: PyTorchObs, actions: th.Tensor, action_masks: th.Tensor | None = None
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """Values ``(B, 1)``, teacher-forced joint log-probabilities ``(B,)`` and exact per-step
        joint entropies ``(B,)`` of the given ``(B, H)`` actions."""
        dist, enc, state = self._distribution_and_state(obs, action_masks)
        return self.critic(enc, state), dist.log_prob(actions), dist.entropy()

    def get_distribution(  # type: ignore[override]
        self, obs: PyTorchObs, action_masks: np.ndarray | None = None
    ) -> RouteFormerDistribution:
        """The joint action distribution of the observations."""
        return self._distribution_and_state(obs, action_masks)[0]

    def _predict(  # type: ignore[override]
        self, observation: PyTorchObs, deterministic: bool = False, action_masks: np.ndarray | None = None
    ) -> th.Tensor:
        return self.get_distribution(observation, action_masks).get_actions(deterministic=deterministic)

    def predict_values(self, obs: PyTorchObs) -> th.Tensor:  # type: ignore[override]
        """Critic values ``(B, 1)``."""
        return self.critic(self.encode(obs, precompute=False), DecodeState.from_obs(obs))
