"""Tensors the policy reads from an observation: the static mission and the dynamic decoding state.

The observation follows ``docs/observation.md`` (joint mode). A mission's geometry and its
conditional masks do not change during an episode, so :class:`MissionTensors` is read once per
episode; :class:`DecodeState` (visited areas, first/last area, current position) changes at every
step and can be advanced in torch without the env (:meth:`DecodeState.advance`), which is what lets
REINFORCE and greedy inference decode a whole episode on one encoding.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace

import torch as th
from gymnasium import spaces

from envs.config import OBSERVATION_KEYS
from envs.heads import required_choices

OBS_KEYS: tuple[str, ...] = OBSERVATION_KEYS  # the env's joint-mode observation keys


def check_observation_space(observation_space: spaces.Space) -> tuple[int, int, int]:
    """Check that ``observation_space`` is the joint-mode contract and return ``(N, K, P)``.

    :raises ValueError: naming the missing key or the inconsistent shape
    """
    if not isinstance(observation_space, spaces.Dict):
        raise ValueError(
            f"RouteFormerPolicy needs the Dict observation of docs/observation.md, got {observation_space}"
        )
    if "head" in observation_space.spaces:
        raise ValueError(
            "observation space is the env's sequential mode (key 'head'); RouteFormerPolicy decodes the "
            "joint action: use action_mode='joint'"
        )
    missing = [k for k in OBS_KEYS if k not in observation_space.spaces]
    if missing:
        raise ValueError(
            f"observation space lacks keys {missing} (joint mode of docs/observation.md expected; "
            "sequential mode is for Discrete-action algorithms)"
        )
    if len(observation_space["corners"].shape) != 3 or len(observation_space["exits"].shape) != 4:
        raise ValueError(
            f"observation keys 'corners' (N, K, 2) and 'exits' (N, K, P, 2) have shapes "
            f"{observation_space['corners'].shape} and {observation_space['exits'].shape}"
        )
    n, k, two = observation_space["corners"].shape
    p = observation_space["exits"].shape[2]
    expected = {
        "corners": (n, k, 2),
        "centers": (n, 2),
        "exits": (n, k, p, 2),
        "lengths": (n, k, p),
        "area_mask": (n,),
        "visited": (n,),
        "current": (2,),
        "first_area": (1,),
        "last_area": (1,),
        "step": (1,),
        "corner_mask": (n, k),
        "pattern_mask": (n, k, p),
    }
    for key, shape in expected.items():
        got = tuple(observation_space[key].shape)
        if got != shape or two != 2:
            raise ValueError(
                f"observation key {key!r} has shape {got}, expected {shape} (N={n}, K={k}, P={p})"
            )
    if len(observation_space["action_mask"].shape) != 1:
        raise ValueError(
            f"observation key 'action_mask' must be flat, got shape {observation_space['action_mask'].shape}"
        )
    return n, k, p


def _rows(x: th.Tensor, rows: th.Tensor) -> th.Tensor:
    return x[rows]


@dataclass
class MissionTensors:
    """The static part of a batch of observations (float32 unless noted).

    :param corners: ``(B, N, K, 2)``
    :param centers: ``(B, N, 2)``
    :param exits: ``(B, N, K, P, 2)`` exit point of every mode
    :param lengths: ``(B, N, K, P)`` coverage length of every mode
    :param area_mask: ``(B, N)`` bool, real areas
    :param corner_mask: ``(B, N, K)`` bool, valid entry corners per area
    :param pattern_mask: ``(B, N, K, P)`` bool, valid patterns per area and corner
    :param extra: every other observation key (e.g. the mask table of a new decision head), as given
    """

    corners: th.Tensor
    centers: th.Tensor
    exits: th.Tensor
    lengths: th.Tensor
    area_mask: th.Tensor
    corner_mask: th.Tensor
    pattern_mask: th.Tensor
    extra: dict[str, th.Tensor] = field(default_factory=dict)

    @classmethod
    def from_obs(cls, obs: dict[str, th.Tensor]) -> MissionTensors:
        """Read the static tensors of a (batched, float) observation dict."""
        missing = [k for k in OBS_KEYS if k not in obs]
        if missing:
            raise KeyError(f"observation lacks keys {missing}; see docs/observation.md")
        return cls(
            corners=obs["corners"].float(),
            centers=obs["centers"].float(),
            exits=obs["exits"].float(),
            lengths=obs["lengths"].float(),
            area_mask=obs["area_mask"] > 0.5,
            corner_mask=obs["corner_mask"] > 0.5,
            pattern_mask=obs["pattern_mask"] > 0.5,
            extra={k: v for k, v in obs.items() if k not in OBS_KEYS},
        )

    @property
    def batch_size(self) -> int:
        return self.corners.shape[0]

    def index(self, rows: th.Tensor) -> MissionTensors:
        """Select (or repeat) batch rows, e.g. ``th.arange(B).repeat_interleave(r)`` for multi-start."""
        out = {f.name: _rows(getattr(self, f.name), rows) for f in fields(self) if f.name != "extra"}
        return MissionTensors(**out, extra={k: v[rows] for k, v in self.extra.items()})


@dataclass
class DecodeState:
    """The dynamic part of the observation, one row per mission.

    :param visited: ``(B, N)`` bool
    :param first: ``(B,)`` long, first visited area or ``-1``
    :param last: ``(B,)`` long, last visited area or ``-1``
    :param current: ``(B, 2)`` current position (exit of the last area; zeros at step 0)
    :param step: ``(B,)`` long, areas visited so far
    :param area_valid: ``(B, N)`` bool, areas the ``area`` head may choose (real and not visited)
    """

    visited: th.Tensor
    first: th.Tensor
    last: th.Tensor
    current: th.Tensor
    step: th.Tensor
    area_valid: th.Tensor

    @classmethod
    def from_obs(cls, obs: dict[str, th.Tensor]) -> DecodeState:
        """Read the dynamic state of a (batched, float) observation dict."""
        n = obs["visited"].shape[-1]
        return cls(
            visited=obs["visited"] > 0.5,
            first=obs["first_area"].reshape(-1).round().long(),
            last=obs["last_area"].reshape(-1).round().long(),
            current=obs["current"].float(),
            step=obs["step"].reshape(-1).round().long(),
            area_valid=obs["action_mask"][:, :n] > 0.5,
        )

    @property
    def done(self) -> th.Tensor:
        """``(B,)`` bool: no area left to choose."""
        return ~self.area_valid.any(dim=-1)

    def advance(
        self, mission: MissionTensors, actions: th.Tensor, check: bool = True, all_live: bool = False
    ) -> DecodeState:
        """The state after taking ``actions``, with the env's dynamics (rows already done stay put).

        Returns a new state; tensors are not modified in place (safe under autograd).

        :param mission: the episode's static tensors
        :param actions: ``(B, 3)`` long ``(area, corner, pattern)``
        :param check: raise if a live row's area is not valid (skip for actions the policy chose)
        :param all_live: the caller knows no row is done (skips the per-row masking)
        """
        b = th.arange(actions.shape[0], device=actions.device)
        j, k, z = required_choices(actions)
        if all_live and not check:
            hit = th.zeros_like(self.visited).scatter_(1, j[:, None], True)
            return replace(
                self,
                visited=self.visited | hit,
                first=th.where(self.first < 0, j, self.first),
                last=j,
                current=mission.exits[b, j, k, z],
                step=self.step + 1,
                area_valid=self.area_valid & ~hit,
            )
        live = ~self.done
        if check and bool((live & ~self.area_valid[b, j]).any()):
            row = int(th.nonzero(live & ~self.area_valid[b, j])[0, 0])
            raise ValueError(f"head 'area': action {int(j[row])} in batch row {row} is not a valid area")
        hit = th.zeros_like(self.visited).scatter_(1, j[:, None], live[:, None])
        visited = self.visited | hit
        exit_point = mission.exits[b, j, k, z]
        return replace(
            self,
            visited=visited,
            first=th.where(live & (self.first < 0), j, self.first),
            last=th.where(live, j, self.last),
            current=th.where(live[:, None], exit_point, self.current),
            step=self.step + live.long(),
            area_valid=self.area_valid & ~hit,
        )

    def index(self, rows: th.Tensor) -> DecodeState:
        """Select (or repeat) batch rows."""
        return DecodeState(**{f.name: _rows(getattr(self, f.name), rows) for f in fields(self)})


@dataclass
class Encoding:
    """What :meth:`RouteFormerPolicy.encode` computes once per mission per episode.

    :param nodes: ``(B, N, d)`` encoder output ``h^L`` (zero for padded areas)
    :param graph: ``(B, d)`` ``h_G``, the mean of ``h^L`` over real areas
    :param mission: the static observation tensors
    :param cache: per decoder head name, the tensors it precomputed from the encoding (batch first)
    """

    nodes: th.Tensor
    graph: th.Tensor
    mission: MissionTensors
    cache: dict[str, dict[str, th.Tensor]]
    fixed: dict[str, bool] = field(default_factory=dict)

    @property
    def batch_size(self) -> int:
        return self.nodes.shape[0]

    @property
    def rows(self) -> th.Tensor:
        """``(B,)`` ``arange`` batch-row index (cached)."""
        rows = self.__dict__.get("_rows")
        if rows is None:
            rows = self.__dict__["_rows"] = th.arange(self.batch_size, device=self.nodes.device)
        return rows

    def index(self, rows: th.Tensor) -> Encoding:
        """Select or repeat batch rows without re-encoding (e.g. several rollouts per mission).

        :param rows: ``(B',)`` long row indices
        """
        return Encoding(
            nodes=self.nodes[rows],
            graph=self.graph[rows],
            mission=self.mission.index(rows),
            cache={h: {k: v[rows] for k, v in c.items()} for h, c in self.cache.items()},
            fixed=dict(self.fixed),
        )
