"""The critic baseline: a learned ``b(s)``, the paper's critic network trained on the sampled costs
(MSE), beside the policy. Built by name with :func:`rf_sb3.algos.baselines.make_baseline`.
"""

from __future__ import annotations

from typing import Any

import torch as th
from torch import nn

from envs import Mission
from rf_sb3.algos.baseline_base import Baseline, BaselineContext
from rf_sb3.policy.encoder import GatedGCNEncoder
from rf_sb3.policy.state import MissionTensors


class CriticNetwork(nn.Module):
    """The paper's critic: linear projection, the Gated-GCN encoder, then two linear layers.

    :param n_corners: ``K``
    :param embed_dim: ``d``
    :param n_layers: encoder layers
    :param norm: encoder normalization
    :param aggregation: encoder aggregation
    """

    def __init__(self, n_corners: int, embed_dim: int, n_layers: int, norm: str, aggregation: str) -> None:
        super().__init__()
        self.encoder = GatedGCNEncoder(n_corners, embed_dim, n_layers, norm=norm, aggregation=aggregation)
        self.head = nn.Sequential(nn.Linear(embed_dim, embed_dim), nn.ReLU(), nn.Linear(embed_dim, 1))

    def forward(self, obs: dict[str, th.Tensor]) -> th.Tensor:
        """:return: ``(B,)`` predicted episode cost of each mission."""
        m = MissionTensors.from_obs(obs)
        h = self.encoder(m.corners, m.centers, m.area_mask)
        real = m.area_mask.to(h.dtype)
        graph = h.sum(1) / real.sum(1, keepdim=True).clamp_min(1.0)
        return self.head(graph).squeeze(-1)


class CriticBaseline(Baseline):
    """A learned value ``b(s) = v(s; w)`` of the reset observation, trained by MSE on the costs.

    :param learning_rate: Adam learning rate of the critic
    :param max_grad_norm: gradient-norm clipping of the critic
    """

    name = "critic"

    def __init__(self, learning_rate: float = 1e-4, max_grad_norm: float = 1.0) -> None:
        self.learning_rate = learning_rate
        self.max_grad_norm = max_grad_norm
        self.critic: CriticNetwork | None = None
        self.optimizer: th.optim.Optimizer | None = None
        self._pred: th.Tensor | None = None

    def setup(self, ctx: BaselineContext) -> None:
        super().setup(ctx)
        pol = ctx.policy
        k = pol.observation_space["corners"].shape[1]
        self.critic = CriticNetwork(k, pol.embed_dim, pol.n_layers, pol.norm, pol.aggregation).to(pol.device)
        self.optimizer = th.optim.Adam(self.critic.parameters(), lr=self.learning_rate)

    def values(self, missions: list[Mission], obs: dict[str, th.Tensor], costs: th.Tensor) -> th.Tensor:
        self._pred = self.critic(obs)
        return self._pred.detach()

    def update(self, costs: th.Tensor) -> dict[str, float]:
        if self._pred is None:
            raise RuntimeError("critic baseline: update() needs the values() of the same batch first")
        loss = nn.functional.mse_loss(self._pred, costs.detach().float())
        self.optimizer.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_(self.critic.parameters(), self.max_grad_norm)
        self.optimizer.step()
        self._pred = None
        return {"train/critic_loss": float(loss.item())}

    def torch_modules(self) -> dict[str, Any]:
        return {"critic": self.critic, "optimizer": self.optimizer}
