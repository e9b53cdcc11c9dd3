"""Validated configuration of the coverage-routing envs and the spaces it implies.

One :class:`EnvConfig` serves :class:`~envs.coverage_env.CoverageRoutingEnv`,
:class:`~envs.vec_env.CoverageRoutingVecEnv` and :class:`~envs.aec_env.CoverageRoutingAEC`, so the
three take the same keyword arguments and agree on the spaces.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from gymnasium import spaces

from envs.costs import check_cost_model
from envs.generators import REGIMES
from envs.geometry import N_PATTERNS
from envs.heads import DEFAULT_CYCLE, Head, Layout, resolve_cycle

MODES: tuple[str, ...] = ("joint", "sequential")
INVALID_ACTIONS: tuple[str, ...] = ("raise", "penalize")
N_CORNERS = 4  # every generator draws quadrilaterals; given missions must match


@dataclass(frozen=True)
class EnvConfig:
    """The keyword arguments shared by every coverage-routing env (see ``CoverageRoutingEnv``).

    Build it with :meth:`make`, which validates every field.
    """

    n_areas: int = 20
    max_areas: int = 20
    regime: str = "paper"
    mode: str = "joint"
    cost_model: str = "transit"
    sweep_width: float = 0.01
    invalid_action: str = "raise"
    invalid_penalty: float = 1.0
    max_steps: int | None = None
    fixed_heads: Mapping[str, int] = field(default_factory=dict)
    tsp_mode: bool = False
    heads: tuple[str, ...] = DEFAULT_CYCLE
    n_corners: int = N_CORNERS

    @classmethod
    def make(
        cls,
        n_areas: int = 20,
        max_areas: int | None = None,
        regime: str = "paper",
        mode: str = "joint",
        cost_model: str | None = None,
        sweep_width: float = 0.01,
        invalid_action: str = "raise",
        invalid_penalty: float = 1.0,
        max_steps: int | None = None,
        fixed_heads: Mapping[str, int] | None = None,
        tsp_mode: bool = False,
        heads: Sequence[str] = DEFAULT_CYCLE,
    ) -> EnvConfig:
        """Validate the env keyword arguments.

        :raises ValueError: naming the argument and the accepted values
        """
        if isinstance(n_areas, bool) or int(n_areas) != n_areas or n_areas < 1:
            raise ValueError(f"n_areas must be a positive integer, got {n_areas!r}")
        n_areas = int(n_areas)
        max_areas = n_areas if max_areas is None else max_areas
        if isinstance(max_areas, bool) or int(max_areas) != max_areas or max_areas < n_areas:
            raise ValueError(f"max_areas must be an integer >= n_areas ({n_areas}), got {max_areas!r}")
        if regime not in REGIMES:
            raise ValueError(f"unknown regime {regime!r}; choose one of {list(REGIMES)}")
        if mode not in MODES:
            raise ValueError(f"unknown mode {mode!r}; choose one of {list(MODES)}")
        if invalid_action not in INVALID_ACTIONS:
            raise ValueError(f"invalid_action must be one of {list(INVALID_ACTIONS)}, got {invalid_action!r}")
        if not np.isfinite(sweep_width) or sweep_width <= 0:
            raise ValueError(f"sweep_width must be a positive finite number, got {sweep_width!r}")
        if not np.isfinite(invalid_penalty) or invalid_penalty < 0:
            raise ValueError(f"invalid_penalty must be a finite number >= 0, got {invalid_penalty!r}")
        if cost_model is None:
            cost_model = "tsp" if tsp_mode else "transit"
        check_cost_model(cost_model)
        tsp_mode = bool(tsp_mode) or cost_model == "tsp"
        if tsp_mode and cost_model != "tsp":
            raise ValueError(f"tsp_mode=True uses cost_model 'tsp' (areas as points), got {cost_model!r}")
        layout = Layout(int(max_areas), N_CORNERS, N_PATTERNS)
        head_objs = resolve_cycle(tuple(heads), layout)
        sizes = {h.name: h.n_actions() for h in head_objs}
        fixed = dict(fixed_heads or {})
        if tsp_mode:
            for name in ("start", "pattern"):
                if fixed.get(name, 0) != 0:
                    raise ValueError(
                        f"tsp_mode fixes head {name!r} to 0, got fixed_heads[{name!r}]={fixed[name]}"
                    )
                fixed[name] = 0
        for name, value in fixed.items():
            if name not in sizes:
                raise ValueError(f"fixed_heads: unknown head {name!r}; the cycle is {list(sizes)}")
            if name == head_objs[0].name:
                raise ValueError(f"fixed_heads: head {name!r} (the first of the cycle) cannot be fixed")
            if isinstance(value, bool) or int(value) != value or not 0 <= value < sizes[name]:
                raise ValueError(
                    f"fixed_heads[{name!r}] must be an index in [0, {sizes[name]}), got {value!r}"
                )
            fixed[name] = int(value)
        if max_steps is None and invalid_action == "penalize":
            free = sum(1 for h in head_objs if h.name not in fixed) if mode == "sequential" else 1
            max_steps = 4 * int(max_areas) * free
        if max_steps is not None and (
            isinstance(max_steps, bool) or int(max_steps) != max_steps or max_steps < 1
        ):
            raise ValueError(f"max_steps must be a positive integer or None, got {max_steps!r}")
        return cls(
            n_areas=n_areas,
            max_areas=int(max_areas),
            regime=regime,
            mode=mode,
            cost_model=cost_model,
            sweep_width=float(sweep_width),
            invalid_action=invalid_action,
            invalid_penalty=float(invalid_penalty),
            max_steps=None if max_steps is None else int(max_steps),
            fixed_heads=fixed,
            tsp_mode=tsp_mode,
            heads=tuple(heads),
        )

    @property
    def layout(self) -> Layout:
        return Layout(self.max_areas, self.n_corners, N_PATTERNS)

    def make_heads(self) -> list[Head]:
        """Fresh head objects of the cycle."""
        return resolve_cycle(self.heads, self.layout)

    def kwargs(self) -> dict:
        """The keyword arguments that rebuild this configuration."""
        return {
            "n_areas": self.n_areas,
            "max_areas": self.max_areas,
            "regime": self.regime,
            "mode": self.mode,
            "cost_model": self.cost_model,
            "sweep_width": self.sweep_width,
            "invalid_action": self.invalid_action,
            "invalid_penalty": self.invalid_penalty,
            "max_steps": self.max_steps,
            "fixed_heads": dict(self.fixed_heads),
            "tsp_mode": self.tsp_mode,
            "heads": self.heads,
        }


def _box(low: float, high: float, shape: tuple[int, ...], dtype: type = np.float32) -> spaces.Box:
    return spaces.Box(low=low, high=high, shape=shape, dtype=dtype)


def table_shape(heads: Sequence[Head], h: int) -> tuple[int, ...]:
    """Shape ``(n_0, ..., n_h)`` of head ``h``'s conditional mask table (without the batch axis)."""
    return tuple(head.n_actions() for head in heads[: h + 1])


#: observation keys that are numbers a normalizer may rescale (geometry); the others are 0/1 masks
#: (``MultiBinary``) or indices (``first_area``, ``last_area``, ``step``, ``pending_*``) that the
#: policies read as they are
NORMALIZABLE_KEYS: tuple[str, ...] = ("corners", "centers", "exits", "lengths", "current")


def normalizable_keys(observation_space: spaces.Dict) -> list[str]:
    """The keys SB3's ``VecNormalize`` may normalize: ``VecNormalize(env, norm_obs_keys=...)``.

    Masks are ``MultiBinary``, which ``VecNormalize`` refuses to normalize (it raises, naming the key,
    when no ``norm_obs_keys`` is given); index keys are ``Box`` but must stay exact.
    """
    return [k for k in NORMALIZABLE_KEYS if k in observation_space.spaces]


def _binary(shape: tuple[int, ...]) -> spaces.MultiBinary:
    return spaces.MultiBinary(list(shape))


def build_spaces(config: EnvConfig) -> tuple[spaces.Dict, spaces.Space]:
    """Observation and action spaces of one env (``docs/observation.md``).

    Masks and one-hots (``area_mask``, ``visited``, ``action_mask``, the heads' mask tables,
    ``head``) are ``MultiBinary`` (int8 0/1), so that ``VecNormalize`` leaves them alone; the rest
    is ``Box``.

    :return: ``(observation_space, action_space)``; the action space is ``MultiDiscrete([n_h ...])``
        in joint mode and ``Discrete(max n_h)`` in sequential mode
    """
    heads = config.make_heads()
    n, k, p = config.max_areas, config.n_corners, N_PATTERNS
    sizes = [h.n_actions() for h in heads]
    obs = {
        "corners": _box(0.0, 1.0, (n, k, 2)),
        "centers": _box(0.0, 1.0, (n, 2)),
        "exits": _box(0.0, 1.0, (n, k, p, 2)),
        "lengths": _box(0.0, np.inf, (n, k, p)),
        "area_mask": _binary((n,)),
        "visited": _binary((n,)),
        "current": _box(0.0, 1.0, (2,)),
        "first_area": _box(-1.0, n - 1, (1,)),
        "last_area": _box(-1.0, n - 1, (1,)),
        "step": _box(0.0, n, (1,)),
    }
    for h, head in enumerate(heads):
        if head.mask_key is not None:
            obs[head.mask_key] = _binary(table_shape(heads, h))
    if config.mode == "joint":
        obs["action_mask"] = _binary((sum(sizes),))
        action_space: spaces.Space = spaces.MultiDiscrete(np.array(sizes, dtype=np.int64))
    else:
        obs["action_mask"] = _binary((max(sizes),))
        obs["head"] = _binary((len(heads),))
        for head, size in zip(heads[:-1], sizes[:-1]):
            obs[head.pending_key] = _box(-1.0, size - 1, (1,))
        action_space = spaces.Discrete(max(sizes))
    return spaces.Dict(obs), action_space
