"""``CoverageRoutingEnv``: the Gymnasium env of the coverage-routing problem (``docs/problem.md``)."""

from __future__ import annotations

import warnings
from typing import Any

import gymnasium as gym
import numpy as np

from envs.batch import CoverageBatch
from envs.config import EnvConfig, build_spaces
from envs.mission import Mission

RESET_OPTIONS: tuple[str, ...] = ("mission",)


class CoverageRoutingEnv(gym.Env):
    """Plan a closed coverage mission: visit every area once, choosing its entry corner and pattern.

    ## Description

    A mission is ``n`` convex areas in the unit square (``envs.Mission``). Each step visits one area
    (joint mode) or takes one decision of the visit (sequential mode): which area (head ``area``),
    which corner to enter by (head ``start``) and which coverage pattern to fly (head ``pattern``,
    ``0 = lawnmower_v``, ``1 = lawnmower_h``, ``2 = spiral``), which fixes where the drone leaves
    the area. The heads are a registry (``envs.heads``); a head is learned, fixed (``fixed_heads``,
    ``cost_model="tsp"``) or solved (``solved_heads``: the mode DP decides it at episode end;
    ``envs.heads.head_kind``), and new ones can be added. Missions are padded to ``max_areas`` so that one policy
    serves every ``n <= max_areas``.

    ## Action Space

    Joint mode: ``MultiDiscrete([N, K, P])`` (``N = max_areas``, ``K = n_corners``, default 4, ``P = 3``), the action
    ``(area, corner, pattern)``. A fixed head keeps its dimension but its mask allows only the fixed
    value. A solved head (``solved_heads``) keeps its dimension too; during the episode its mask
    allows only action 0 (a placeholder: the observation's ``current`` is the exit of that
    placeholder mode), and at the last step the mode DP (``envs.mode_dp``) replaces it, for the
    whole order at once, with the exact best value. Sequential mode: ``Discrete(max(N, K, P))``,
    the decision of the current head (the observation's ``head`` key says which); fixed and solved
    heads are skipped. ``action_masks()`` returns the
    mask sb3-contrib expects (joint: the flat ``[area | corner | pattern]`` mask, ``(N + K + P,)``
    bool; sequential: ``(max(N, K, P),)`` bool for the current head).

    ## Observation Space

    A ``Dict`` (float32 unless noted; padded areas are zeros), exactly as in ``docs/observation.md``:
    ``corners (N, K, 2)``, ``centers (N, 2)``, ``exits (N, K, P, 2)`` and ``lengths (N, K, P)`` of
    every mode (as ``envs.mode_geometry`` gives them for the cost model), ``area_mask (N,)`` int8,
    ``visited (N,)`` int8, ``current (2,)``, ``first_area``/``last_area``/``step`` ``(1,)``,
    ``action_mask`` int8 (the flat mask above), and the per-area conditional masks
    ``corner_mask (N, K)`` and ``pattern_mask (N, K, P)`` int8. Sequential mode adds ``head (H,)``
    int8 one-hot of the head to decide, ``pending_area (1,)`` and ``pending_corner (1,)``
    (``-1`` until chosen). A registered cost model with a per-mode penalty adds
    ``mode_penalty (N, K, P)`` (``envs.costs``).

    ## Rewards

    Minus the transit leg from the current position to the chosen entry corner (none at the first
    area), minus the chosen mode's cost in the cost model (``envs.mode_costs``: its coverage length
    in ``"mission"``, nothing in ``"transit"`` and ``"tsp"``), and at the last area minus the closing leg back to the first entry: the episode return is ``-plan_cost``. In
    sequential mode the visit is paid at the step that completes it (0 before). With solved
    heads every step pays 0 and the last step pays minus the cost of the finished plan (its order
    with the DP's modes), so the return is again ``-plan_cost`` of ``info["plan"]``: the agent is
    scored on the cost its order really gets. With ``invalid_action="penalize"``, an invalid action
    costs ``invalid_penalty`` and changes nothing; ``info["invalid_action"]`` says why and
    ``info["invalid_actions"]`` (every step of that mode) counts them in the episode so far.

    ## Registration and masking

    ``gym.make("RouteFormer/CoverageRouting-v0")`` builds this env with ``invalid_action="penalize"``
    (``envs.REGISTERED_KWARGS``), so that ``check_env`` and algorithms without masks (PPO, A2C, DQN
    in sequential mode) run on it as it is; the class itself defaults to ``"raise"``. MaskablePPO
    masks exactly in either mode: it reads ``action_masks()`` (through ``make_vec_env`` wrappers
    too), so no invalid action is ever taken; pass ``invalid_action="raise"`` to have any that slips
    through a mask fail loudly.

    ## Starting State

    A mission from ``envs.generators.make_corners(regime, n_areas, 1, self.np_random)``, or the one
    passed as ``reset(options={"mission": m})``; nothing visited, ``current = (0, 0)``.

    ## Episode End

    Terminates when every real area is visited; ``info["plan"]`` (an ``envs.Plan`` whose cost is
    recomputed from the geometry; with solved heads it holds the DP's corners and patterns) and ``info["mission"]`` come with the last step. Truncates after
    ``max_steps`` steps (default: none in ``"raise"`` mode, ``4 * max_areas`` decisions per area
    decision in ``"penalize"`` mode, so that episodes of an agent without masks end).

    ## Arguments

    The options are the fields of ``envs.config.EnvConfig`` (validated there, one validator each),
    passed as keyword arguments:

    :param n_areas: areas of the generated missions
    :param max_areas: padded size ``N`` of the observation and action spaces (default ``n_areas``)
    :param regime: mission generator: ``"paper"``, ``"large"``, ``"dense"`` or ``"polygons"``
    :param action_mode: ``"joint"`` (one area per step) or ``"sequential"`` (one head per step)
    :param cost_model: ``"transit"`` (default), ``"mission"`` (transit + coverage), ``"tsp"``
        (areas as points; fixes ``start`` and ``pattern`` to 0 unless they are solved) or another
        cost model registered with ``envs.costs.register_cost_model``
    :param sweep_width: sensor footprint ``w`` of the generated missions
    :param invalid_action: ``"raise"`` (the class default: a ``ValueError`` naming the head and the
        index; the state is unchanged) or ``"penalize"`` (the registered id's default)
    :param invalid_penalty: cost of an invalid action in ``"penalize"`` mode
    :param max_steps: truncation limit in env steps (``None``: the default above)
    :param fixed_heads: head name -> fixed action, e.g. ``{"pattern": 0}`` (the paper without Network III)
    :param solved_heads: heads decided exactly by the mode DP at episode end for the order chosen,
        e.g. ``("start", "pattern")`` (only these two can be; not the first head, not a fixed one;
        with a learned or fixed ``start``, ``("pattern",)`` solves the pattern given each corner)
    :param heads: the decision cycle (registered head names; must contain area, start, pattern in order)
    :param render_mode: ``None``, ``"rgb_array"`` (:meth:`render` returns an ``(H, W, 3)`` uint8 frame
        of the plan so far: the areas, the visits made, the drone's position) or ``"human"`` (the
        frame is shown in a matplotlib window at every step; ``envs.render``)
    """

    metadata: dict[str, Any] = {"render_modes": ["human", "rgb_array"], "render_fps": 4}

    def __init__(self, *, render_mode: str | None = None, **env_options: Any) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}"
            )
        self.config = EnvConfig.make(**env_options)
        self.render_mode = render_mode
        self._window = None
        self.observation_space, self.action_space = build_spaces(self.config)
        self._batch = CoverageBatch(1, self.config)
        self._row = np.zeros(1, dtype=np.int64)
        self._started = False
        self._over = False
        self._invalid = 0

    # ------------------------------------------------------------------ configuration
    @property
    def n_areas(self) -> int:
        """Areas of the generated missions (the loaded mission may have fewer: see ``mission``)."""
        return self.config.n_areas

    @property
    def max_areas(self) -> int:
        return self.config.max_areas

    @property
    def cost_model(self) -> str:
        return self.config.cost_model

    @property
    def mission(self) -> Mission:
        """The mission of the current episode."""
        self._require_reset()
        return self._batch.mission(0)

    @property
    def batch(self) -> CoverageBatch:
        """The underlying batch of one (the same dynamics as ``CoverageRoutingVecEnv``)."""
        return self._batch

    # ------------------------------------------------------------------ API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Start an episode.

        :param seed: seeds ``self.np_random`` (the mission generator)
        :param options: ``{"mission": envs.Mission}`` plays that mission (``n <= max_areas``, areas of
            at most ``n_corners`` corners; fewer are padded and masked)
        :return: observation and an empty info dict
        """
        super().reset(seed=seed)
        options = dict(options or {})
        for key in options:
            if key not in RESET_OPTIONS:
                warnings.warn(
                    f"reset: ignoring unknown option {key!r} (known: {list(RESET_OPTIONS)})", stacklevel=2
                )
        mission = options.get("mission")
        if mission is not None:
            self._batch.load_missions(self._row, [mission])
        else:
            self._batch.generate(self._row, self.np_random)
        self._started = True
        self._over = False
        self._invalid = 0
        if self.render_mode == "human":
            self.render()
        return self._observation(), {}

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """Take one decision (joint: a whole visit).

        :param action: joint ``(3,)`` ints ``(area, corner, pattern)``; sequential one int
        :raises ValueError: for a malformed action, or an invalid one in ``"raise"`` mode
            (e.g. ``"head 'area': index 7 is already visited"``); the state is unchanged
        """
        self._require_reset()
        if self._over:
            raise RuntimeError("the episode has ended; call reset() before step()")
        batch = self._batch
        a = np.asarray(action)
        if batch.joint and a.shape != (len(batch.names),):
            raise ValueError(
                f"action must have shape ({len(batch.names)},) {list(batch.names)}, got {a.shape}"
            )
        if not batch.joint and a.shape not in ((), (1,)):
            raise ValueError(f"action must be one integer (the current head's choice), got shape {a.shape}")
        act = batch.as_actions(a.reshape(1, -1) if batch.joint else a.reshape(1))
        rewards, terminated, truncated, fail = batch.step(act)
        info: dict[str, Any] = {}
        if fail[0] >= 0:  # penalized: nothing changed, so the reason can still be read off the state
            info["invalid_action"] = batch.describe(0, act, int(fail[0]))
            self._invalid += 1
        if self.config.invalid_action == "penalize":
            info["invalid_actions"] = self._invalid
        term, trunc = bool(terminated[0]), bool(truncated[0])
        if term:
            info["plan"], info["mission"] = batch.finished(self._row)[0]
        self._over = term or trunc
        if self.render_mode == "human":
            self.render()
        return self._observation(), float(rewards[0]), term, trunc, info

    def action_masks(self) -> np.ndarray:
        """Valid actions now: joint ``(N + K + P,)`` flat mask, sequential ``(max(N, K, P),)``; bool."""
        self._require_reset()
        return self._batch.masks()[0]

    def render(self) -> np.ndarray | None:
        """The frame of the plan so far (``"rgb_array"``: returned; ``"human"``: shown); ``None`` without
        a render mode."""
        if self.render_mode is None:
            return None
        from envs.render import HumanWindow, batch_frame

        self._require_reset()
        frame = batch_frame(self._batch, 0)
        if self.render_mode == "rgb_array":
            return frame
        if self._window is None:
            self._window = HumanWindow(fps=self.metadata["render_fps"])
        self._window.show(frame)
        return None

    def close(self) -> None:
        if self._window is not None:
            self._window.close()
            self._window = None

    # ------------------------------------------------------------------ helpers
    def _require_reset(self) -> None:
        if not self._started:
            raise RuntimeError("call reset() before using the env")

    def _observation(self) -> dict[str, np.ndarray]:
        return {k: v[0].copy() for k, v in self._batch.observe().items()}
