"""``CoverageRoutingAEC``: the PettingZoo AEC view, one agent per (non-fixed) decision head."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import AECEnv

from envs.coverage_env import CoverageRoutingEnv


class CoverageRoutingAEC(AECEnv):
    """The coverage-routing env as an agent-environment cycle: the heads take turns.

    Agents are the names of the heads that are not fixed, in cycle order (``["area", "start",
    "pattern"]`` by default, ``["area"]`` with ``cost_model="tsp"``). Each agent observes
    ``{"observation": ..., "action_mask": ...}``: ``"observation"`` is the sequential-mode
    observation of ``CoverageRoutingEnv`` without its ``"action_mask"``, and ``"action_mask"``
    ``(n_actions,)`` int8 is the agent's own mask (all zeros when it is not its turn). The reward is
    shared: when a visit completes, every agent gets minus its cost, so each agent's return is
    ``-plan_cost``. The episode ends for every agent at once; ``infos[agent]["plan"]`` then holds the
    plan. Dynamics are those of ``CoverageRoutingEnv(action_mode="sequential")`` (the same batch code).

    :param action_mode: must be ``"sequential"`` (the AEC view takes one head per turn)
    :param kwargs: the other keyword arguments of ``CoverageRoutingEnv`` (``render_mode`` as there)
    """

    metadata: dict[str, Any] = {
        "render_modes": ["human", "rgb_array"],
        "name": "coverage_routing_v0",
        "is_parallelizable": False,
        "render_fps": 4,
    }

    def __init__(self, action_mode: str = "sequential", **kwargs: Any) -> None:
        super().__init__()
        if action_mode != "sequential":
            raise ValueError(
                f"the AEC view takes one head per turn: action_mode must be 'sequential', got {action_mode!r}"
            )
        self.env = CoverageRoutingEnv(action_mode="sequential", **kwargs)
        batch = self.env.batch
        self._heads = {batch.names[h]: h for h in batch.free}
        self.possible_agents = list(self._heads)
        inner = {k: v for k, v in self.env.observation_space.spaces.items() if k != "action_mask"}
        self._obs_spaces = {
            a: spaces.Dict(
                {
                    "observation": spaces.Dict(inner),
                    "action_mask": spaces.MultiBinary(int(batch.sizes[h])),
                }
            )
            for a, h in self._heads.items()
        }
        self._act_spaces = {a: spaces.Discrete(int(batch.sizes[h])) for a, h in self._heads.items()}
        self.render_mode = self.env.render_mode
        self._obs: dict[str, np.ndarray] | None = None

    def observation_space(self, agent: str) -> spaces.Space:
        return self._obs_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space:
        return self._act_spaces[agent]

    def reset(self, seed: int | None = None, options: dict | None = None) -> None:
        """Start an episode (``options={"mission": m}`` plays ``m``; other keys: ignored, with a warning)."""
        self._obs, _ = self.env.reset(seed=seed, options=options)
        self.agents = list(self.possible_agents)
        self.rewards = {a: 0.0 for a in self.agents}
        self._cumulative_rewards = {a: 0.0 for a in self.agents}
        self.terminations = {a: False for a in self.agents}
        self.truncations = {a: False for a in self.agents}
        self.infos: dict[str, dict] = {a: {} for a in self.agents}
        self.agent_selection = self._current()

    def _current(self) -> str:
        return self.env.batch.names[int(self.env.batch.state.pos[0])]

    def observe(self, agent: str) -> dict[str, Any]:
        obs = self._obs
        inner = {k: v for k, v in obs.items() if k != "action_mask"}
        n = self._act_spaces[agent].n
        live = agent == self.agent_selection and not (
            self.terminations.get(agent) or self.truncations.get(agent)
        )
        mask = obs["action_mask"][:n].copy() if live else np.zeros(n, dtype=np.int8)
        return {"observation": inner, "action_mask": mask}

    def step(self, action: Any) -> None:
        """The selected agent (head) decides; ``None`` for an agent whose episode has ended.

        :raises ValueError: for an invalid action in ``invalid_action="raise"`` mode (state unchanged)
        """
        agent = self.agent_selection
        if self.terminations[agent] or self.truncations[agent]:
            self._was_dead_step(action)
            return
        self._obs, reward, term, trunc, info = self.env.step(action)
        self._cumulative_rewards[agent] = 0.0
        for a in self.agents:
            self.rewards[a] = float(reward)
            self.infos[a] = dict(info) if (term or trunc) else {}
        if "invalid_action" in info:
            self.infos[agent] = {"invalid_action": info["invalid_action"]}
        if term or trunc:
            for a in self.agents:
                self.terminations[a] = term
                self.truncations[a] = trunc
            order = self.agents
            self.agent_selection = order[(order.index(agent) + 1) % len(order)]
        else:
            self.agent_selection = self._current()
        self._accumulate_rewards()

    def render(self) -> np.ndarray | None:
        """The inner env's frame (``render_mode`` ``"rgb_array"`` or ``"human"``, as ``CoverageRoutingEnv``)."""
        return self.env.render()

    def close(self) -> None:
        self.env.close()


#: PettingZoo's naming: ``raw_env`` is the env class, :func:`env` the env with the standard wrappers
raw_env = CoverageRoutingAEC


def env(**kwargs: Any) -> AECEnv:
    """``CoverageRoutingAEC(**kwargs)`` in PettingZoo's standard wrappers (``OrderEnforcingWrapper``:
    ``reset`` before ``step``/``observe``; ``AssertOutOfBoundsWrapper``: an action outside the agent's
    ``Discrete`` space fails), as PettingZoo's own environments' ``env()`` returns them.

    :param kwargs: the keyword arguments of :class:`CoverageRoutingAEC`
    """
    from pettingzoo.utils import wrappers

    return wrappers.OrderEnforcingWrapper(wrappers.AssertOutOfBoundsWrapper(CoverageRoutingAEC(**kwargs)))
