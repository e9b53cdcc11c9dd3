"""REINFORCE baselines ``b(s)``: ``none``, ``exponential``, ``rollout`` (Kool et al.), ``critic``, ``shared`` (POMO).

A baseline depends only on a :class:`BaselineContext` protocol — the policy being trained, a
source of fresh missions and the :class:`~rf_sb3.policy.player.EpisodePlayer` that plays them —
given by :meth:`Baseline.setup`; ``REINFORCE`` satisfies it, and :class:`SimpleContext` builds one
from its parts, so a baseline can be built and tested without an algorithm::

    ctx = SimpleContext(policy, EpisodePlayer(policy), draw_missions)   # or a REINFORCE
    bl = make_baseline("rollout", n_eval=64); bl.setup(ctx)
    b = bl.values(missions, obs, costs)        # (E,) b(s) of each row of a played batch
    logs = bl.update(costs); logs = bl.epoch_end()

Every hook exists on the base class (the no-op ``"none"`` baseline): :meth:`Baseline.expand`
(the rows a batch of drawn missions is played as: one each, or the shared baseline's group of
starts × symmetries per mission), :meth:`Baseline.first_areas` (forced first areas of
multi-start batches, ``None``), :meth:`Baseline.values` (zeros),
:meth:`Baseline.update` (learn from the sampled costs; the critic trains there),
:meth:`Baseline.epoch_end` (the rollout baseline's significance test) and
:meth:`Baseline.reset_to_policy` (re-synchronize with the policy after its weights were replaced,
e.g. a warm start). ``state_dict``-bearing modules are listed by :meth:`Baseline.torch_modules` so
``REINFORCE.save`` stores them with ``torch.save``; everything else is in :meth:`Baseline.get_state`.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
import torch as th
from torch import nn

from envs import Mission
from rf_sb3.algos.baseline_base import BASELINES, Baseline, BaselineContext, SimpleContext
from rf_sb3.algos.baseline_stats import ExponentialMean, rollout_should_replace
from rf_sb3.algos.critic_baseline import CriticBaseline, CriticNetwork
from rf_sb3.symmetry import TRANSFORMS, transform_mission

__all__ = [
    "BASELINES",
    "Baseline",
    "BaselineContext",
    "CriticBaseline",
    "CriticNetwork",
    "ExponentialBaseline",
    "RolloutBaseline",
    "SharedBaseline",
    "SimpleContext",
    "make_baseline",
]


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
    mixes_sizes = False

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


class SharedBaseline(Baseline):
    """POMO's shared baseline (Kwon et al., 2020), optionally with ×8 instance augmentation.

    Every drawn mission is played ``augment`` times, once in each of the first ``augment`` square
    symmetries of :data:`rf_sb3.symmetry.TRANSFORMS` (``identity`` first; the areas keep their
    index, so a forced first area is the same area in every frame), and in each frame
    ``n_rollouts`` times, each from a different first area (areas ``0 .. n_rollouts − 1``, forced
    through the first step's mask, so that choice's log-probability is 0). The baseline of a
    row is the mean cost of all ``n_rollouts * augment`` rows of its drawn mission.

    Rows of a batch: mission-major, then symmetry, then start, so a batch of ``M`` missions has
    ``M * augment * n_rollouts`` rows.

    POMO's reference code trains without augmentation (its ``aug_factor`` is 1 in training, 8
    at inference); ``augment > 1`` also shares the baseline over the symmetric copies, which are
    the same problem in another frame (as in Sym-NCO, Kim et al. 2022).

    :param n_rollouts: starts per mission and frame (at most the mission's number of areas)
    :param augment: square symmetries per mission, ``1`` (none) to ``8`` (all of them)
    """

    name = "shared"

    def __init__(self, n_rollouts: int = 8, augment: int = 1) -> None:
        for key, value in (("n_rollouts", n_rollouts), ("augment", augment)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise ValueError(f"shared baseline: {key} must be an integer, got {value!r}")
        if not 1 <= augment <= len(TRANSFORMS):
            raise ValueError(
                f"shared baseline: augment must be 1 (none) to {len(TRANSFORMS)} square symmetries, got {augment}"
            )
        if n_rollouts < 1 or (augment == 1 and n_rollouts < 2):
            raise ValueError(
                f"shared baseline: n_rollouts must be >= 2 (or >= 1 with augment > 1), got "
                f"n_rollouts={n_rollouts} with augment={augment}: a baseline needs 2 rows per mission"
            )
        self.n_starts = int(n_rollouts)  # the multi-start count
        self.augment = int(augment)
        #: names of the symmetries each mission is played in (:data:`rf_sb3.symmetry.TRANSFORMS`)
        self.transforms: tuple[str, ...] = tuple(TRANSFORMS)[: self.augment]

    def expand(self, missions: list[Mission]) -> list[Mission]:
        """Each mission's ``augment`` symmetric images, each repeated ``n_rollouts`` times.

        :param missions: the ``M`` distinct missions of an update
        :return: ``M * augment * n_rollouts`` missions (mission-major, then symmetry, then start)
        """
        return [
            image
            for m in missions
            for image in (transform_mission(m, name) for name in self.transforms)
            for _ in range(self.n_starts)
        ]

    def first_areas(self, n_missions: int, n_areas: int) -> np.ndarray:
        """``(n_missions * augment * n_rollouts,)`` forced first area of each row (the rows of
        :meth:`expand`)."""
        if self.n_starts > n_areas:
            raise ValueError(f"shared baseline: n_rollouts={self.n_starts} exceeds the {n_areas} areas")
        return np.tile(np.arange(self.n_starts), n_missions * self.augment)

    def values(self, missions: list[Mission], obs: dict[str, th.Tensor], costs: th.Tensor) -> th.Tensor:
        """The mean cost of each row's group (its drawn mission's ``rows_per_mission`` rows).

        :param costs: ``(M * rows_per_mission,)``
        :return: ``(M * rows_per_mission,)``
        """
        if costs.shape[0] % self.rows_per_mission:
            raise ValueError(
                f"shared baseline: {costs.shape[0]} rows are not whole groups of "
                f"n_rollouts * augment = {self.rows_per_mission}"
            )
        groups = costs.detach().reshape(-1, self.rows_per_mission)
        return groups.mean(dim=1, keepdim=True).expand_as(groups).reshape(-1)

    def update(self, costs: th.Tensor) -> dict[str, float]:
        """Logs the group size and the mean standard deviation of the costs within a group."""
        groups = costs.detach().reshape(-1, self.rows_per_mission).float()
        return {
            "baseline/rows_per_mission": float(self.rows_per_mission),
            "baseline/group_cost_std": float(groups.std(dim=1).mean().item()),
        }


def make_baseline(name: str, **kwargs: Any) -> Baseline:
    """Build a baseline by name, rejecting unknown names and options.

    :param name: one of :data:`BASELINES`
    :param kwargs: the baseline's own options (e.g. ``n_eval``, ``alpha``, ``n_rollouts``, ``augment``, ``beta``)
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
