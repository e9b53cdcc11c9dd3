"""Validated configuration of the coverage-routing envs and the spaces it implies.

One :class:`EnvConfig` serves :class:`~envs.coverage_env.CoverageRoutingEnv`,
:class:`~envs.vec_env.CoverageRoutingVecEnv` and :class:`~envs.aec_env.CoverageRoutingAEC`, so the
three take the same keyword arguments and agree on the spaces.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np
from gymnasium import spaces

from envs.costs import PENALTY_KEY, get_cost_model
from envs.generators import REGIMES
from envs.geometry import N_PATTERNS
from envs.heads import DEFAULT_CYCLE, SOLVABLE_HEADS, Head, Layout, resolve_cycle

#: the keys of the joint-mode observation (``docs/observation.md``; a cost model with per-mode
#: costs adds :data:`envs.costs.PENALTY_KEY`, a registered head its ``<name>_mask``)
OBSERVATION_KEYS: tuple[str, ...] = (
    "corners",
    "centers",
    "exits",
    "lengths",
    "area_mask",
    "visited",
    "current",
    "first_area",
    "last_area",
    "step",
    "action_mask",
    "corner_mask",
    "pattern_mask",
)
MODES: tuple[str, ...] = ("joint", "sequential")
INVALID_ACTIONS: tuple[str, ...] = ("raise", "penalize")
N_CORNERS = 4  # every generator draws quadrilaterals; the default corner slots per area


def _positive_int(name: str, value: object, floor: int = 1, what: str = "a positive integer") -> int:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be {what}, got {value!r}")
    if not np.isfinite(value) or int(value) != value or value < floor:
        raise ValueError(f"{name} must be {what}, got {value!r}")
    return int(value)


def _choice(name: str, value: object, choices: Sequence[str], message: str) -> str:
    if not isinstance(value, str) or value not in choices:
        raise ValueError(message.format(name=name, value=value, choices=list(choices)))
    return value


def _finite(name: str, value: object, floor: float, strict: bool, what: str) -> float:
    try:
        x = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be {what}, got {value!r}") from None
    if isinstance(value, bool) or not np.isfinite(x) or x < floor or (strict and x == floor):
        raise ValueError(f"{name} must be {what}, got {value!r}")
    return x


@dataclass(frozen=True)
class EnvConfig:
    """The options of every coverage-routing env, validated (see ``CoverageRoutingEnv`` for each).

    ``CoverageRoutingEnv``, ``CoverageRoutingVecEnv`` and ``CoverageRoutingAEC`` take exactly these
    keyword arguments (plus their own ``render_mode``, and ``num_envs``/``seed`` for the VecEnv) and
    pass them here. Every field has one validator, ``_valid_<field>``, run in field order at
    construction; it raises ``ValueError`` naming the argument and the accepted values, and returns
    the value to store (defaults filled in: ``max_areas=None`` is ``n_areas``, ``cost_model=None``
    is ``"transit"``, ``max_steps=None`` in ``"penalize"`` mode is ``4 * max_areas`` per free
    decision, a cost model of areas as points (``"tsp"``) fixes ``start`` and ``pattern`` to 0
    unless they are solved).

    A head is of one of three kinds (:func:`envs.heads.head_kind`): *learned* (the agent picks it),
    *fixed* (``fixed_heads``: a constant) or *solved* (``solved_heads``: decided exactly by the mode
    DP, :mod:`envs.mode_dp`, for the whole order at episode end; during the episode its mask allows
    only action 0, like a head fixed to 0). ``solved_heads`` is validated before ``fixed_heads``,
    which then refuses a head that is both.

    ``action_mode`` is how an action is taken (``"joint"``: one area per step, ``"sequential"``: one
    head per step), not a coverage mode (an area's ``(corner, pattern)``).
    """

    n_areas: int = 20
    max_areas: int | None = None
    n_corners: int = N_CORNERS
    regime: str = "paper"
    action_mode: str = "joint"
    invalid_action: str = "raise"
    sweep_width: float = 0.01
    invalid_penalty: float = 1.0
    cost_model: str | None = None
    heads: Sequence[str] = DEFAULT_CYCLE
    solved_heads: Sequence[str] | None = ()
    fixed_heads: Mapping[str, int] | None = field(default_factory=dict)
    max_steps: int | None = None

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.init:
                object.__setattr__(self, f.name, getattr(self, f"_valid_{f.name}")(getattr(self, f.name)))

    @classmethod
    def make(cls, **options: Any) -> EnvConfig:
        """Validate the env keyword arguments (the same as ``EnvConfig(**options)``).

        :raises TypeError: naming an unknown keyword and listing the known ones
        :raises ValueError: naming the argument and the accepted values
        """
        unknown = [k for k in options if k not in OPTION_NAMES]
        if unknown:
            raise TypeError(f"unknown env option {unknown[0]!r}; the options are {list(OPTION_NAMES)}")
        return cls(**options)

    # ------------------------------------------------------------------ one validator per field
    def _valid_n_areas(self, value: object) -> int:
        return _positive_int("n_areas", value)

    def _valid_max_areas(self, value: object) -> int:
        if value is None:
            return self.n_areas
        return _positive_int("max_areas", value, self.n_areas, f"an integer >= n_areas ({self.n_areas})")

    def _valid_n_corners(self, value: object) -> int:
        return _positive_int("n_corners", value, 3, "an integer >= 3 (corner slots per area)")

    def _valid_regime(self, value: object) -> str:
        return _choice("regime", value, list(REGIMES), "unknown {name} {value!r}; choose one of {choices}")

    def _valid_action_mode(self, value: object) -> str:
        return _choice("action_mode", value, MODES, "unknown {name} {value!r}; choose one of {choices}")

    def _valid_invalid_action(self, value: object) -> str:
        return _choice(
            "invalid_action", value, INVALID_ACTIONS, "{name} must be one of {choices}, got {value!r}"
        )

    def _valid_sweep_width(self, value: object) -> float:
        return _finite("sweep_width", value, 0.0, True, "a positive finite number")

    def _valid_invalid_penalty(self, value: object) -> float:
        return _finite("invalid_penalty", value, 0.0, False, "a finite number >= 0")

    def _valid_cost_model(self, value: object) -> str:
        if value is None:
            return "transit"
        return get_cost_model(value).name  # type: ignore[arg-type]

    def _valid_heads(self, value: object) -> tuple[str, ...]:
        heads = tuple(value)  # type: ignore[call-overload]
        resolve_cycle(heads, self.layout)
        return heads

    def _valid_solved_heads(self, value: object) -> tuple[str, ...]:
        if value is None:
            return ()
        if isinstance(value, str) or not isinstance(value, Sequence):
            raise ValueError(
                f"solved_heads must be a sequence of head names, e.g. ('start', 'pattern'), got {value!r}"
            )
        solved = tuple(value)
        for name in solved:
            if not isinstance(name, str) or name not in self.heads:
                raise ValueError(f"solved_heads: unknown head {name!r}; the cycle is {list(self.heads)}")
            if name == self.heads[0]:
                raise ValueError(f"solved_heads: head {name!r} (the first of the cycle) cannot be solved")
            if name not in SOLVABLE_HEADS:
                raise ValueError(
                    f"solved_heads: head {name!r} cannot be solved; the mode DP decides only an area's "
                    f"mode, heads {list(SOLVABLE_HEADS)}"
                )
        if len(set(solved)) != len(solved):
            raise ValueError(f"solved_heads must not repeat a head, got {list(solved)}")
        return tuple(h for h in self.heads if h in solved)  # cycle order

    def _valid_fixed_heads(self, value: object) -> dict[str, int]:
        sizes = {h.name: h.n_actions() for h in self.make_heads()}
        fixed = dict(value or {})  # type: ignore[call-overload]
        for name in fixed:
            if name in self.solved_heads:
                raise ValueError(f"head {name!r} is in both fixed_heads and solved_heads; give it one kind")
        if get_cost_model(self.cost_model).points:  # areas as points: every mode costs the same
            for name in ("start", "pattern"):
                if name in self.solved_heads:
                    continue  # the mode DP picks mode 0 where every mode costs the same
                if fixed.get(name, 0) != 0:
                    raise ValueError(
                        f"cost_model {self.cost_model!r} (areas as points) fixes head {name!r} to 0, "
                        f"got fixed_heads[{name!r}]={fixed[name]}"
                    )
                fixed[name] = 0
        for name, v in fixed.items():
            if name not in sizes:
                raise ValueError(f"fixed_heads: unknown head {name!r}; the cycle is {list(sizes)}")
            if name == self.heads[0]:
                raise ValueError(f"fixed_heads: head {name!r} (the first of the cycle) cannot be fixed")
            if isinstance(v, bool) or int(v) != v or not 0 <= v < sizes[name]:
                raise ValueError(f"fixed_heads[{name!r}] must be an index in [0, {sizes[name]}), got {v!r}")
            fixed[name] = int(v)
        return fixed

    def _valid_max_steps(self, value: object) -> int | None:
        if value is None and self.invalid_action == "penalize":
            free = (
                sum(1 for h in self.heads if h not in self.fixed_heads and h not in self.solved_heads)
                if self.action_mode == "sequential"
                else 1
            )
            return 4 * self.max_areas * free
        if value is None:
            return None
        return _positive_int("max_steps", value, what="a positive integer or None")

    # ------------------------------------------------------------------ derived
    @property
    def layout(self) -> Layout:
        return Layout(self.max_areas, self.n_corners, N_PATTERNS)  # type: ignore[arg-type]

    def make_heads(self) -> list[Head]:
        """Fresh head objects of the cycle."""
        return resolve_cycle(self.heads, self.layout)  # type: ignore[arg-type]

    def kwargs(self) -> dict:
        """The keyword arguments that rebuild this configuration."""
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.init}
        out["fixed_heads"] = dict(self.fixed_heads)  # type: ignore[arg-type]
        out["solved_heads"] = tuple(self.solved_heads)  # type: ignore[arg-type]
        return out


#: the keyword arguments of :class:`EnvConfig` (the env options)
OPTION_NAMES: tuple[str, ...] = tuple(f.name for f in fields(EnvConfig) if f.init)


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
    if get_cost_model(config.cost_model).penalty is not None:
        obs[PENALTY_KEY] = _box(-np.inf, np.inf, (n, k, p))
    for h, head in enumerate(heads):
        if head.mask_key is not None:
            obs[head.mask_key] = _binary(table_shape(heads, h))
    if config.action_mode == "joint":
        obs["action_mask"] = _binary((sum(sizes),))
        action_space: spaces.Space = spaces.MultiDiscrete(np.array(sizes, dtype=np.int64))
    else:
        obs["action_mask"] = _binary((max(sizes),))
        obs["head"] = _binary((len(heads),))
        for head, size in zip(heads[:-1], sizes[:-1]):
            obs[head.pending_key] = _box(-1.0, size - 1, (1,))
        action_space = spaces.Discrete(max(sizes))
    return spaces.Dict(obs), action_space
