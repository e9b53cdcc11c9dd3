"""REINFORCE baselines ``b(s)``: ``none``, ``exponential``, ``rollout`` (Kool et al.), ``critic``, ``shared`` (POMO).

A baseline depends only on a :class:`BaselineContext` protocol — the policy being trained, a
source of fresh missions and the :class:`~rf_sb3.policy.player.EpisodePlayer` that plays them —
given by :meth:`Baseline.setup`; ``REINFORCE`` satisfies it, and :class:`SimpleContext` builds one
from its parts, so a baseline can be built and tested without an algorithm::

    ctx = SimpleContext(policy, EpisodePlayer(policy), draw_missions)   # or a REINFORCE
    bl = make_baseline("rollout", n_eval=64); bl.setup(ctx)
    b = bl.values(missions, obs, costs)        # (E,) b(s) of each row of a played batch
    logs = bl.update(costs); logs = bl.epoch_end()

Every hook exists on the base class (the no-op ``"none"`` baseline): :meth:`Baseline.first_areas`
(forced first areas of multi-start batches, ``None``), :meth:`Baseline.values` (zeros),
:meth:`Baseline.update` (learn from the sampled costs; the critic trains there),
:meth:`Baseline.epoch_end` (the rollout baseline's significance test) and
:meth:`Baseline.reset_to_policy` (re-synchronize with the policy after its weights were replaced,
e.g. a warm start). ``state_dict``-bearing modules are listed by :meth:`Baseline.torch_modules` so
``REINFORCE.save`` stores them with ``torch.save``; everything else is in :meth:`Baseline.get_state`.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import torch as th
from torch import nn

from envs import Mission
from rf_sb3.algos.baseline_stats import ExponentialMean, rollout_should_replace
from rf_sb3.policy.encoder import GatedGCNEncoder
from rf_sb3.policy.player import EpisodePlayer
from rf_sb3.policy.routeformer_policy import RouteFormerPolicy
from rf_sb3.policy.state import MissionTensors

BASELINES: tuple[str, ...] = ("rollout", "critic", "shared", "exponential", "none")


class BaselineContext(Protocol):
    """What a baseline may use (``REINFORCE`` is one; :class:`SimpleContext` another)."""

    @property
    def policy(self) -> RouteFormerPolicy:
        """The policy being trained."""
        ...

    @property
    def player(self) -> EpisodePlayer:
        """Plays episodes of :attr:`policy` with the env's cost model and fixed heads
        (:meth:`EpisodePlayer.with_policy` plays another policy the same way)."""
        ...

    def draw_missions(self, count: int) -> list[Mission]:
        """``count`` fresh missions of the training regime and size."""
        ...


@dataclass
class SimpleContext:
    """A :class:`BaselineContext` from its three parts (tests, custom training loops).

    :param policy: the policy being trained
    :param player: the player of ``policy``
    :param draw_missions: ``count -> missions``
    """

    policy: RouteFormerPolicy
    player: EpisodePlayer
    draw_missions: Callable[[int], list[Mission]]


class Baseline:
    """No baseline: ``b(s) = 0``; also the base class with every hook as a no-op."""

    name = "none"
    #: rollouts per mission in a batch (only the shared baseline uses more than one)
    n_rollouts = 1

    def setup(self, ctx: BaselineContext) -> None:
        """Bind the baseline to its context (called once the policy exists, and again after a load)."""
        self.ctx = ctx

    def first_areas(self, n_missions: int, n_areas: int) -> np.ndarray | None:
        """Forced first area of each of the ``n_missions * n_rollouts`` rows, or ``None`` (free)."""
        return None

    def values(self, missions: list[Mission], obs: dict[str, th.Tensor], costs: th.Tensor) -> th.Tensor:
        """Baseline cost of every row of the batch.

        :param missions: the ``E`` missions of the batch, one per row
        :param obs: the reset observation of the batch, ``(E, ...)`` tensors
        :param costs: ``(E,)`` the sampled episodes' costs
        :return: ``(E,)``
        """
        return th.zeros(len(missions), device=costs.device)

    def update(self, costs: th.Tensor) -> dict[str, float]:
        """Learn from the batch's sampled costs ``(E,)``; returns values to log."""
        return {}

    def epoch_end(self) -> dict[str, float]:
        """Once per epoch; returns values to log."""
        return {}

    def reset_to_policy(self) -> None:
        """The policy's weights were replaced (warm start, load): drop what was derived from the old ones."""

    def torch_modules(self) -> dict[str, Any]:
        """Attribute name → module/optimizer saved with its ``state_dict``."""
        return {}

    def get_state(self) -> dict[str, Any]:
        return {}

    def set_state(self, state: dict[str, Any]) -> None:
        pass


class ExponentialBaseline(Baseline):
    """``b ← β b + (1 − β) mean(cost)`` over batches.

    :param beta: decay ``β``
    """

    name = "exponential"

    def __init__(self, beta: float = 0.8) -> None:
        self.mean = ExponentialMean(beta)

    def values(self, missions: list[Mission], obs: dict[str, th.Tensor], costs: th.Tensor) -> th.Tensor:
        if self.mean.value is None:  # first batch: its own mean cost
            return costs.detach().mean().expand(len(missions))
        return th.full((len(missions),), self.mean.value, device=costs.device)

    def update(self, costs: th.Tensor) -> dict[str, float]:
        self.mean.update(costs.detach().cpu().numpy())
        return {}

    def get_state(self) -> dict[str, Any]:
        return {"value": self.mean.value, "beta": self.mean.beta}

    def set_state(self, state: dict[str, Any]) -> None:
        self.mean.beta = state["beta"]
        self.mean.value = state["value"]


class RolloutBaseline(Baseline):
    """Greedy rollout of a frozen copy of the policy (Kool et al., 2019).

    During the first ``warmup_epochs`` epochs an exponential baseline (``β = warmup_beta``) is used.
    At each epoch end the current policy (candidate) and the frozen one decode the held
    evaluation missions greedily; when a paired one-sided t-test says the candidate is better
    (``p < alpha``), its weights replace the baseline's and a new evaluation set is drawn.

    :param n_eval: missions in the held evaluation set
    :param alpha: significance level of the test
    :param warmup_epochs: epochs with the exponential warm-up baseline
    :param warmup_beta: its decay
    """

    name = "rollout"

    def __init__(
        self, n_eval: int = 1024, alpha: float = 0.05, warmup_epochs: int = 1, warmup_beta: float = 0.8
    ):
        if n_eval < 2:
            raise ValueError(f"rollout baseline: n_eval must be >= 2, got {n_eval}")
        self.n_eval, self.alpha, self.warmup_epochs = n_eval, alpha, warmup_epochs
        self.warmup = ExponentialBaseline(warmup_beta)
        self.policy: nn.Module | None = None
        self.eval_missions: list[Mission] | None = None
        self.eval_costs: np.ndarray | None = None
        self.epochs_done = 0
        self.replacements = 0

    def setup(self, ctx: BaselineContext) -> None:
        """Freeze a copy of the context's policy (the evaluation set is drawn when first needed)."""
        super().setup(ctx)
        self.policy = copy.deepcopy(ctx.policy)
        self.policy.set_training_mode(False)
        for p in self.policy.parameters():
            p.requires_grad_(False)
        self.player = ctx.player.with_policy(self.policy)

    def reset_to_policy(self) -> None:
        """Copy the context policy's current weights into the frozen one; costs of the evaluation
        set are recomputed when next needed."""
        self.policy.load_state_dict(self.ctx.policy.state_dict())
        if self.eval_missions is not None:
            self.eval_costs = self.player.greedy_costs(self.eval_missions)

    def _ensure_eval_set(self) -> None:
        if self.eval_missions is None:
            self._new_eval_set()

    def _new_eval_set(self) -> None:
        self.eval_missions = self.ctx.draw_missions(self.n_eval)
        self.eval_costs = self.player.greedy_costs(self.eval_missions)

    @property
    def warming_up(self) -> bool:
        return self.epochs_done < self.warmup_epochs

    def values(self, missions: list[Mission], obs: dict[str, th.Tensor], costs: th.Tensor) -> th.Tensor:
        """The frozen policy's greedy episode on the batch's own reset observation (no re-encoding
        of anything but the frozen policy's pass; eval mode, no autograd)."""
        if self.warming_up:
            return self.warmup.values(missions, obs, costs)
        with th.inference_mode():
            greedy = self.player.play(obs, deterministic=True).costs
        return greedy.clone().to(costs.dtype)

    def update(self, costs: th.Tensor) -> dict[str, float]:
        if self.warming_up:
            self.warmup.update(costs)
        return {}

    def epoch_end(self) -> dict[str, float]:
        self.epochs_done += 1
        self._ensure_eval_set()
        candidate = self.ctx.player.greedy_costs(self.eval_missions)
        replace = rollout_should_replace(candidate, self.eval_costs, self.alpha)
        logs = {
            "baseline/candidate_eval_cost": float(candidate.mean()),
            "baseline/baseline_eval_cost": float(self.eval_costs.mean()),
            "baseline/replaced": float(replace),
        }
        if replace:
            self.policy.load_state_dict(self.ctx.policy.state_dict())
            self.replacements += 1
            self._new_eval_set()
        logs["baseline/replacements"] = float(self.replacements)
        return logs

    def torch_modules(self) -> dict[str, Any]:
        return {"policy": self.policy}

    def get_state(self) -> dict[str, Any]:
        return {
            "eval_missions": self.eval_missions,
            "eval_costs": self.eval_costs,
            "epochs_done": self.epochs_done,
            "replacements": self.replacements,
            "warmup": self.warmup.get_state(),
        }

    def set_state(self, state: dict[str, Any]) -> None:
        self.eval_missions = state["eval_missions"]
        self.eval_costs = state["eval_costs"]
        self.epochs_done = state["epochs_done"]
        self.replacements = state["replacements"]
        self.warmup.set_state(state["warmup"])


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


class SharedBaseline(Baseline):
    """POMO's shared baseline: ``n_rollouts`` rollouts per mission, each from a different first
    area (forced through the first step's mask, so its log-probability is 0); the baseline of a
    rollout is the mean cost of its mission's rollouts.

    :param n_rollouts: rollouts per mission (at most the mission's number of areas)
    """

    name = "shared"

    def __init__(self, n_rollouts: int = 8) -> None:
        if n_rollouts < 2:
            raise ValueError(f"shared baseline: n_rollouts must be >= 2, got {n_rollouts}")
        self.n_rollouts = n_rollouts

    def first_areas(self, n_missions: int, n_areas: int) -> np.ndarray:
        """``(n_missions * n_rollouts,)`` forced first area of each row (rows grouped by mission)."""
        if self.n_rollouts > n_areas:
            raise ValueError(f"shared baseline: n_rollouts={self.n_rollouts} exceeds the {n_areas} areas")
        return np.tile(np.arange(self.n_rollouts), n_missions)

    def values(self, missions: list[Mission], obs: dict[str, th.Tensor], costs: th.Tensor) -> th.Tensor:
        groups = costs.detach().reshape(-1, self.n_rollouts)
        return groups.mean(dim=1, keepdim=True).expand_as(groups).reshape(-1)


def make_baseline(name: str, **kwargs: Any) -> Baseline:
    """Build a baseline by name, rejecting unknown names and options.

    :param name: one of :data:`BASELINES`
    :param kwargs: the baseline's own options (e.g. ``n_eval``, ``alpha``, ``n_rollouts``, ``beta``)
    """
    classes: dict[str, type[Baseline]] = {
        "none": Baseline,
        "exponential": ExponentialBaseline,
        "rollout": RolloutBaseline,
        "critic": CriticBaseline,
        "shared": SharedBaseline,
    }
    if name not in classes:
        raise ValueError(f"unknown baseline {name!r}; choose one of {list(BASELINES)}")
    try:
        baseline = classes[name](**kwargs)
    except TypeError as exc:
        raise ValueError(f"baseline {name!r}: bad baseline_kwargs {sorted(kwargs)} ({exc})") from exc
    baseline.kwargs = dict(kwargs)
    return baseline
