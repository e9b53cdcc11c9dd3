"""``CoverageRoutingVecEnv``: ``num_envs`` missions stepped in one batched numpy call (an SB3 ``VecEnv``)."""

from __future__ import annotations

import gc
from collections import deque
from collections.abc import Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import fields
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvStepReturn

from envs.batch import CoverageBatch
from envs.config import EnvConfig, build_spaces
from envs.mission import Mission

VEC_OPTIONS: tuple[str, ...] = ("mission", "missions")
SETTABLE: tuple[str, ...] = ("regime", "n_areas", "sweep_width", "invalid_penalty")
CONFIG_FIELDS: frozenset[str] = frozenset(f.name for f in fields(EnvConfig))


@contextmanager
def _no_gc() -> Iterator[None]:
    """Pause the cyclic garbage collector (restoring its previous state) around bulk allocations."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


class CoverageRoutingVecEnv(VecEnv):
    """``num_envs`` coverage-routing missions with the dynamics of ``CoverageRoutingEnv``.

    Every step is one set of numpy calls over the whole batch (``envs.batch.CoverageBatch``, the
    same code the single env runs with a batch of one). Finished missions are reset automatically
    from ``envs.generators.make_corners`` drawn for all of them at once; their ``infos`` carry
    ``"terminal_observation"``, ``"TimeLimit.truncated"`` and, when the mission was completed,
    ``"plan"`` (an ``envs.Plan``) and ``"mission"`` (an ``envs.Mission``).

    Observations are dicts of ``(num_envs, ...)`` arrays (``docs/observation.md``); the arrays that
    only change at reset (corners, exits, masks, ...) are shared between consecutive observations
    and replaced, never modified, at reset: treat observations as read-only. Rewards are float64.

    Options (:meth:`set_options`, used by the next :meth:`reset`): ``{"mission": m}`` (or a list of
    such dicts, one per env) plays ``m``; ``{"missions": [m0, m1, ...]}`` queues missions that the
    next resets, explicit and automatic, play in order before drawing generated ones again (to
    evaluate a fixed dataset with any ``num_envs``).

    :param num_envs: number of missions in the batch
    :param seed: seed of the mission generator (``None``: fresh entropy); :meth:`seed` reseeds it
    :param render_mode: ``None`` or ``"rgb_array"`` (:meth:`get_images` / ``render()``: the plan so far
        of every env, tiled)
    :param env_options: the env options of ``CoverageRoutingEnv``: the fields of ``envs.config.EnvConfig``
        (``n_areas``, ``max_areas``, ``regime``, ``action_mode``, ``cost_model``, ...), validated there
    """

    def __init__(
        self, num_envs: int, *, seed: int | None = None, render_mode: str | None = None, **env_options: Any
    ) -> None:
        if isinstance(num_envs, bool) or int(num_envs) != num_envs or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(
                f"render_mode must be None or 'rgb_array' (one frame per env: get_images()), got {render_mode!r}"
            )
        self.config = EnvConfig.make(**env_options)
        self.render_mode = render_mode
        self._batch = CoverageBatch(int(num_envs), self.config)
        self._rng = np.random.default_rng(seed)
        self._queue: deque[Mission] = deque()
        self._actions: np.ndarray | None = None
        self._started = False
        observation_space, action_space = build_spaces(self.config)
        super().__init__(int(num_envs), observation_space, action_space)

    # ------------------------------------------------------------------ properties
    @property
    def batch(self) -> CoverageBatch:
        """The underlying batch (state arrays in ``batch.state``)."""
        return self._batch

    @property
    def queued_missions(self) -> int:
        """Missions still queued by ``set_options({"missions": ...})``."""
        return len(self._queue)

    # ------------------------------------------------------------------ resets
    def reset(self) -> dict[str, np.ndarray]:
        """Reset every env: options first (given missions), then the queue, then the generator.

        :return: observation, key -> ``(num_envs, ...)``
        """
        seeds = [s for s in self._seeds if s is not None]
        if seeds:
            self._rng = np.random.default_rng(seeds[0])
        given: list[Mission | None] = [None] * self.num_envs
        queues = [opt["missions"] for opt in self._options if opt and "missions" in opt]
        if queues:
            if any(q is not queues[0] for q in queues):
                raise ValueError("set_options: every env must get the same 'missions' queue")
            missions = list(queues[0])
            try:
                self._batch.check_missions(missions)
            except ValueError as exc:
                raise ValueError(f"set_options: 'missions': {exc}") from None
        for i, opt in enumerate(self._options):
            if opt and opt.get("mission") is not None:
                given[i] = opt["mission"]
                try:
                    self._batch.check_missions([given[i]])
                except ValueError as exc:
                    raise ValueError(
                        f"set_options: env {i}: {str(exc).removeprefix('mission 0: ')}"
                    ) from None
        if queues:
            self._queue = deque(missions)
        self._reset_rows(np.arange(self.num_envs), given)
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        self._started = True
        return self._batch.observe()

    def _reset_rows(self, rows: np.ndarray, given: Sequence[Mission | None] | None = None) -> None:
        """Load missions into ``rows``: ``given`` ones, then queued ones, then generated ones."""
        if given is None and not self._queue:  # the hot path: one generator call
            self._batch.generate(rows, self._rng)
            return
        chosen: list[Mission | None] = list(given) if given is not None else [None] * rows.size
        for i in range(rows.size):
            if not self._queue:
                break
            if chosen[i] is None:
                chosen[i] = self._queue.popleft()
        if all(m is None for m in chosen):
            self._batch.generate(rows, self._rng)
            return
        pick = np.array([m is not None for m in chosen])
        self._batch.load_missions(rows[pick], [m for m in chosen if m is not None])
        self._batch.generate(rows[~pick], self._rng)

    def set_options(self, options: list[dict] | dict | None = None) -> None:
        """Options for the next :meth:`reset` (missions are immutable, so they are not copied).

        :param options: ``{"mission": m}``, ``{"missions": [...]}``, or one dict per env
        """
        if options is None:
            options = {}
        per_env = [options] * self.num_envs if isinstance(options, Mapping) else list(options)
        if len(per_env) != self.num_envs:
            raise ValueError(f"set_options: got {len(per_env)} option dicts for {self.num_envs} envs")
        for i, opt in enumerate(per_env):
            unknown = [k for k in (opt or {}) if k not in VEC_OPTIONS]
            if unknown:
                raise ValueError(
                    f"set_options: env {i}: unknown option {unknown[0]!r} (known: {list(VEC_OPTIONS)})"
                )
            mission = (opt or {}).get("mission")
            if mission is not None and not isinstance(mission, Mission):
                raise ValueError(
                    f"set_options: env {i}: 'mission' must be an envs.Mission, got {type(mission).__name__}"
                )
        self._options = [dict(opt or {}) for opt in per_env]

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Reseed the mission generator at the next :meth:`reset` (one generator serves the batch)."""
        return super().seed(seed)

    # ------------------------------------------------------------------ steps
    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        """Step every env; finished ones are reset (``infos[i]["terminal_observation"]``).

        :raises ValueError: for malformed actions, or, in ``"raise"`` mode, an invalid one
            (``"env 3: head 'area': index 7 is already visited"``); no env changes
        """
        if not self._started:
            raise RuntimeError("call reset() before step()")
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async()")
        actions, self._actions = self._actions, None
        batch = self._batch
        rewards, terminated, truncated, _ = batch.step(batch.as_actions(actions))
        dones = terminated | truncated
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if dones.any():
            with _no_gc():  # thousands of small objects at once: the collector would run many times
                self._finish(dones, terminated, truncated, infos)
        return batch.observe(), rewards, dones, infos

    def _finish(self, dones: np.ndarray, terminated: np.ndarray, truncated: np.ndarray, infos: list) -> None:
        """Fill the infos of the finished envs (terminal observation, plan, mission), then reset them."""
        batch = self._batch
        done_rows = np.flatnonzero(dones)
        final = batch.observe()
        keys = list(final)
        whole = done_rows.size == self.num_envs
        # one view per (env, key): iterating an array is the cheapest way to make them
        columns = [list(v) if whole else list(v[done_rows]) for v in final.values()]
        for row, tr, views in zip(done_rows.tolist(), truncated[done_rows].tolist(), zip(*columns)):
            info = infos[row]
            info["terminal_observation"] = dict(zip(keys, views))
            info["TimeLimit.truncated"] = tr
        term_rows = np.flatnonzero(terminated)
        for row, (plan, mission) in zip(term_rows.tolist(), batch.finished(term_rows)):
            infos[row]["plan"] = plan
            infos[row]["mission"] = mission
        self._reset_rows(done_rows)

    def action_masks(self) -> np.ndarray:
        """``(num_envs, sum n_h)`` (joint) or ``(num_envs, max n_h)`` (sequential) bool masks."""
        return self._batch.masks()

    def close(self) -> None:
        return None

    def get_images(self) -> Sequence[np.ndarray | None]:
        """One ``(H, W, 3)`` uint8 frame per env (``render_mode="rgb_array"``; ``envs.render``)."""
        if self.render_mode != "rgb_array":
            return [None] * self.num_envs
        if not self._started:
            raise RuntimeError("call reset() before rendering")
        from envs.render import batch_frame

        return [batch_frame(self._batch, i) for i in range(self.num_envs)]

    # ------------------------------------------------------------------ VecEnv attribute API
    def _indices(self, indices: VecEnvIndices) -> list[int]:
        out = list(self._get_indices(indices))
        for i in out:
            if not 0 <= int(i) < self.num_envs:
                raise IndexError(f"env index {i} out of range [0, {self.num_envs})")
        return [int(i) for i in out]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """Per-env values: ``"mission"`` (the current Mission of each env), or a shared attribute
        (``render_mode``, ``config``, ``action_masks``, ...) repeated per env."""
        idx = self._indices(indices)
        if attr_name == "mission":
            if not self._started:
                raise RuntimeError("call reset() before reading the missions")
            return [self._batch.mission(i) for i in idx]
        if attr_name in CONFIG_FIELDS:  # every env option of the config
            return [getattr(self.config, attr_name)] * len(idx)
        if attr_name.startswith("_") or not hasattr(self, attr_name):
            raise AttributeError(f"{type(self).__name__} has no per-env attribute {attr_name!r}")
        return [getattr(self, attr_name)] * len(idx)

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Change ``regime``, ``n_areas``, ``sweep_width`` or ``invalid_penalty`` of every env (used
        from the next reset of each env; the spaces stay the same). Per-env values are not supported:
        the batch draws its missions in one call."""
        if attr_name not in SETTABLE:
            raise AttributeError(f"set_attr: {attr_name!r} cannot be set; settable: {list(SETTABLE)}")
        if sorted(self._indices(indices)) != list(range(self.num_envs)):
            raise ValueError(f"set_attr: {attr_name!r} must be set for every env at once")
        self.config = EnvConfig.make(**{**self.config.kwargs(), attr_name: value})
        self._batch.config = self.config

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        """Per-env methods: ``"action_masks"`` (what sb3-contrib's ``get_action_masks`` calls)."""
        idx = self._indices(indices)
        if method_name == "action_masks":
            masks = self._batch.masks()
            return [masks[i] for i in idx]
        raise AttributeError(
            f"{type(self).__name__}: env_method supports 'action_masks', not {method_name!r}"
        )

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return [False] * len(self._indices(indices))

    def _get_indices(self, indices: VecEnvIndices) -> Iterable[int]:
        if isinstance(indices, (int, np.integer)):
            return [int(indices)]
        return super()._get_indices(indices)
