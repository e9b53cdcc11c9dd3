"""Planning with a trained model: play a loaded SB3 model's policy on missions.

:class:`PolicyBackend` is the interface the :class:`~rf_sb3.planner.Planner` (and the re-decoding
of :mod:`rf_sb3.redecode`, the cluster decoding of :mod:`rf_sb3.decompose`) needs from a learned
planner: its limits and checks, and the three kinds of rollout (free, multi-start, with forced
first visits). :class:`SB3PolicyBackend` implements it for any SB3 ``BaseAlgorithm`` whose policy
is a ``RouteFormerPolicy`` (``MaskablePPO``, this project's ``REINFORCE``) with the
:class:`~rf_sb3.policy.player.EpisodePlayer`: the missions of a call (any sizes: no parameter of
the policy depends on the number of areas, so a batch larger than the trained size is played by a
copy of the policy rebuilt for it, same weights) are padded into one batch, encoded once and
decoded in torch with the env's dynamics — the same plans as stepping ``envs.CoverageRoutingEnv``
with ``model.predict`` (``tests/test_planner_model.py`` checks it), without re-encoding at every
step. Loading a model zip is :mod:`rf_sb3.models.loading`.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from envs import Mission
from envs.heads import required_choices
from rf_sb3.models.checkpoints import ALGOS, detect_algo
from rf_sb3.models.loading import SHIPPED_MODEL, check_max_areas, load_model, with_max_areas
from rf_sb3.models.registry import ModelNotFoundError
from rf_sb3.planner_memory import check_planner_memory

# the loading names are re-exported for the callers that import them from here (they live in
# rf_sb3.models: loading and checkpoints)
__all__ = [
    "ALGOS",
    "SHIPPED_MODEL",
    "Decisions",
    "ModelNotFoundError",
    "PolicyBackend",
    "SB3PolicyBackend",
    "detect_algo",
    "load_model",
    "with_max_areas",
]


@dataclass(frozen=True)
class Decisions:
    """One rollout's decisions, in visiting order.

    :param order: ``(n,)`` areas in visiting order
    :param corners: ``(n,)`` entry corner of each visit
    :param patterns: ``(n,)`` pattern of each visit
    :param cost: the rollout's cost as the backend scored it (its episodes' cost model, in the frame
        it decoded; with solved heads that of the mode DP's plan), ``None`` when not known
    """

    order: np.ndarray
    corners: np.ndarray
    patterns: np.ndarray
    cost: float | None = None


class PolicyBackend(Protocol):
    """What the planner needs from a learned policy (every member is used)."""

    #: the largest mission it plans (``None``: any size)
    max_areas: int | None
    #: corners per area its encoder reads (missions with fewer are padded)
    n_corners: int
    #: decision heads the mode DP decides for each decoded order (``()``: all learned)
    solved_heads: tuple[str, ...]

    def check_fits(self, missions: Sequence[Mission]) -> None:
        """Raise ``ValueError`` naming the first mission it cannot plan."""
        ...

    def check_memory(self, missions: Sequence[Mission], n_rollouts: int) -> None:
        """Raise ``PlannerMemoryError`` if ``n_rollouts`` rollouts of ``missions`` (the largest
        sets the size) would exceed the memory limit (:mod:`rf_sb3.planner_memory`)."""
        ...

    def rollout(self, missions: Sequence[Mission], deterministic: bool) -> list[Decisions]:
        """One episode per mission: greedy (``deterministic``) or sampled decisions."""
        ...

    def rollout_multistart(self, missions: Sequence[Mission], n_starts: int) -> list[list[Decisions]]:
        """Greedy multi-start decoding: per mission its greedy episode, then up to ``n_starts - 1``
        greedy episodes with forced first areas (:meth:`SB3PolicyBackend.rollout_multistart`)."""
        ...

    def forced_orders(self, missions: Sequence[Mission], n_forced: int) -> list[np.ndarray]:
        """Greedy orders of missions whose first ``n_forced`` visits are their areas
        ``0 … n_forced - 1``: per mission the ``(n - n_forced,)`` free areas in visiting order."""
        ...

    def next_areas(self, missions: Sequence[Mission], n_forced: int) -> np.ndarray:
        """The first free area of each order :meth:`forced_orders` would return, ``(len(missions),)``."""
        ...


class SB3PolicyBackend:
    """Play a loaded SB3 model's ``RouteFormerPolicy`` with the :class:`EpisodePlayer`.

    :param model: an SB3 algorithm with a ``Dict`` observation space as in ``docs/observation.md``
        and a ``RouteFormerPolicy``
    :param env_kwargs: keyword arguments of the env the model was trained with that change the
        episode (``cost_model``, ``fixed_heads``, ``solved_heads``); others are accepted
        and unused
    :param batch_size: missions decoded together
    :param max_areas: refuse missions of more areas (a memory cap); ``None``: any size. Batches up
        to the size the policy was built for (:attr:`trained_areas`) are played by the model's own
        policy, unless their largest mission has at most half its areas; other batches by a copy
        rebuilt for their largest mission (same weights, cached)
    """

    #: rebuilt policies kept per padded size (the most recently used)
    CACHED_SIZES = 4

    def __init__(
        self, model: Any, env_kwargs: dict | None = None, batch_size: int = 1024, max_areas: int | None = None
    ) -> None:
        from envs.config import EnvConfig
        from rf_sb3.policy import EpisodePlayer, RouteFormerPolicy

        space = getattr(model, "observation_space", None)
        spaces = getattr(space, "spaces", None)
        if not spaces or "area_mask" not in spaces or "corners" not in spaces:
            raise ValueError(
                "model's observation space is not the coverage-routing Dict observation "
                "(docs/observation.md): it needs 'area_mask' and 'corners'"
            )
        if "head" in spaces:
            raise ValueError(
                "model was trained in the env's sequential mode; the planner needs a joint-mode model"
            )
        policy = getattr(model, "policy", None)
        if not isinstance(policy, RouteFormerPolicy):
            raise ValueError(
                f"the planner plays RouteFormerPolicy models; this model's policy is {type(policy).__name__}"
            )
        if max_areas is not None:
            check_max_areas(max_areas)
        self.model = model
        #: ``N`` of the model's own policy (the size it was built and usually trained for)
        self.trained_areas = int(spaces["area_mask"].shape[0])
        self.max_areas: int | None = None if max_areas is None else int(max_areas)
        self.n_corners = int(spaces["corners"].shape[1])
        self.env_kwargs = dict(env_kwargs or {})
        kept = ("cost_model", "fixed_heads", "solved_heads")
        keep = {k: v for k, v in self.env_kwargs.items() if k in kept}
        try:
            cfg = EnvConfig.make(
                n_areas=self.trained_areas, max_areas=self.trained_areas, action_mode="joint", **keep
            )
        except TypeError as exc:
            raise ValueError(f"bad env_kwargs {sorted(self.env_kwargs)}: {exc}") from exc
        self.player = EpisodePlayer.for_env_config(policy, cfg, batch_size=batch_size)
        #: heads the mode DP decides for each decoded order (the planner refines them exactly)
        self.solved_heads: tuple[str, ...] = tuple(cfg.solved_heads)
        #: the cost model the player scores rollouts in (``Decisions.cost``)
        self.cost_model: str = cfg.cost_model
        policy.set_training_mode(False)  # planning is inference (SB3's predict does the same)
        self._players: dict[int, EpisodePlayer] = {}  # rebuilt policies' players by N, oldest first

    @property
    def batch_size(self) -> int:
        """Rollouts decoded together: :meth:`rollout` plays its missions in batches of this size."""
        return self.player.batch_size

    def check_fits(self, missions: Sequence[Mission]) -> None:
        """Raise ``ValueError`` naming the first mission above the cap. Areas of any corner count
        plan: fewer than :attr:`n_corners` are padded and masked, more are read through
        :attr:`n_corners` of their corners (:mod:`envs.corner_view`)."""
        for b, m in enumerate(missions):
            if self.max_areas is not None and m.n_areas > self.max_areas:
                raise ValueError(
                    f"mission {b} has {m.n_areas} areas; this planner is capped at {self.max_areas} "
                    "(its max_areas); load it without max_areas to plan any size, or use a solver (method=...)"
                )

    def padded_areas(self, missions: Sequence[Mission]) -> int:
        """``N`` the missions are padded to: the policy's own, or the largest mission's if larger,
        or if at most half the policy's (a model built for 100 areas plays the 20-area windows of
        ``refine="redecode"`` at 20, not padded to 100: the dense encoder's work grows as ``N²``)."""
        largest = max(m.n_areas for m in missions)
        return largest if 2 * largest <= self.trained_areas else max(largest, self.trained_areas)

    def player_for(self, missions: Sequence[Mission]) -> Any:
        """The :class:`~rf_sb3.policy.EpisodePlayer` that plays ``missions`` together: the model's
        own when they are padded to :attr:`trained_areas`, else one of a policy rebuilt for
        :meth:`padded_areas` (:meth:`RouteFormerPolicy.with_max_areas`, same weights; the last
        :attr:`CACHED_SIZES` kept).

        The callers check the missions first (:meth:`check_fits`, with their indices in the call).
        """
        n = self.padded_areas(missions)
        if n == self.trained_areas:
            return self.player
        player = self._players.pop(n, None)
        if player is None:
            import torch as th

            with th.inference_mode(False):  # real parameters even when called while planning
                player = self.player.with_policy(self.player.policy.with_max_areas(n))
            while len(self._players) >= self.CACHED_SIZES:
                self._players.pop(next(iter(self._players)))
        self._players[n] = player  # most recently used last
        return player

    def check_memory(self, missions: Sequence[Mission], n_rollouts: int) -> None:
        """Raise ``PlannerMemoryError`` if ``n_rollouts`` rollouts of ``missions`` would exceed the
        limit: they are decoded in batches of :attr:`batch_size`, so one batch counts, each padded
        to :meth:`padded_areas` (:func:`rf_sb3.planner_memory.check_planner_memory`)."""
        together = min(int(n_rollouts), self.batch_size)
        check_planner_memory(self.model, [self.padded_areas(missions)] * together)

    def rollout_multistart(self, missions: Sequence[Mission], n_starts: int) -> list[list[Decisions]]:
        """Greedy multi-start decoding (POMO's inference, Kwon et al. 2020): per mission the greedy
        episode, then ``k - 1`` greedy episodes whose first area is forced to the area at positions
        ``j * n // k`` (``j = 1 … k - 1``) of that greedy tour, ``k = min(n_starts, n)``, ``n`` the
        mission's areas. Each mission is encoded once; its ``k`` episodes share the encoding.

        :param missions: missions of :attr:`n_corners` corners (at most :attr:`max_areas` areas)
        :param n_starts: episodes per mission (``1``: the greedy one only)
        :return: per mission its ``k`` decisions, the greedy episode's first
        """
        import torch as th

        if isinstance(n_starts, bool) or not isinstance(n_starts, (int, np.integer)) or n_starts < 1:
            raise ValueError(f"starts must be a positive integer, got {n_starts!r}")
        self.check_fits(missions)
        per_batch = max(1, self.batch_size // int(n_starts))  # rows decoded together stay <= batch_size
        out: list[list[Decisions]] = []
        with self._inference():
            for s in range(0, len(missions), per_batch):
                chunk = list(missions[s : s + per_batch])
                player = self.player_for(chunk)
                policy = player.policy
                obs = player.observe(chunk)
                enc = policy.encode(obs)
                numbers = range(s, s + len(chunk))  # the missions' indices in the call, for errors
                greedy = self._decisions(chunk, player.play(obs, deterministic=True, encoding=enc), numbers)
                rows, first_areas = [], []
                for b, (m, d) in enumerate(zip(chunk, greedy)):
                    k = min(int(n_starts), m.n_areas)
                    first_areas.extend(int(d.order[(j * m.n_areas) // k]) for j in range(1, k))
                    rows.extend([b] * (k - 1))
                groups = [[d] for d in greedy]
                if rows:
                    idx = th.tensor(rows, device=enc.nodes.device)
                    ep = player.play(
                        {key: v[idx] for key, v in obs.items()},
                        deterministic=True,
                        encoding=enc.index(idx),
                        first_areas=th.tensor(first_areas, device=enc.nodes.device),
                    )
                    extra = self._decisions([chunk[b] for b in rows], ep, [s + b for b in rows])
                    for b, d in zip(rows, extra):
                        groups[b].append(d)
                out.extend(groups)
        return out

    def forced_orders(self, missions: Sequence[Mission], n_forced: int) -> list[np.ndarray]:
        """Greedy orders of missions whose first ``n_forced`` visits are their areas
        ``0 … n_forced - 1`` in index order (with the placeholder modes, as solved heads decode them).

        All missions are padded to the largest (one :meth:`player_for`) and decoded in batches of
        :attr:`batch_size`. The callers (:mod:`rf_sb3.redecode`, :mod:`rf_sb3.decompose`,
        :mod:`rf_sb3.local_view`) make the missions themselves: sub-missions of about the trained
        size, not checked against the cap.

        :param missions: missions of more than ``n_forced`` areas
        :param n_forced: visits forced first (``0``: a free greedy tour)
        :return: per mission the ``(n - n_forced,)`` free areas (indices into the mission) in visiting order
        """
        from rf_sb3.policy.player import decode

        out: list[np.ndarray] = []
        for policy, enc, state, chunk in self._forced_starts(missions, n_forced):
            acts, _, _, _ = decode(policy, enc, state, deterministic=True)
            areas = acts[..., 0].cpu().numpy()
            out.extend(areas[r, : m.n_areas - n_forced].astype(np.int64) for r, m in enumerate(chunk))
        return out

    def next_areas(self, missions: Sequence[Mission], n_forced: int) -> np.ndarray:
        """The greedy choice of the first free visit of missions whose first ``n_forced`` visits are
        their areas ``0 … n_forced - 1`` (one decoder step after :meth:`forced_orders`' forced ones:
        the first area of each order it would return).

        :param missions: missions of more than ``n_forced`` areas
        :param n_forced: visits forced first
        :return: ``(len(missions),)`` int64 area indices into each mission
        """
        for b, m in enumerate(missions):
            if m.n_areas <= n_forced:
                raise ValueError(f"mission {b} has {m.n_areas} areas: no visit after {n_forced} forced ones")
        out: list[np.ndarray] = []
        for policy, enc, state, _ in self._forced_starts(missions, n_forced):
            dist = policy.decode_step(enc, state)
            out.append(dist.get_actions(deterministic=True)[:, 0].cpu().numpy().astype(np.int64))
        return np.concatenate(out) if out else np.zeros(0, dtype=np.int64)

    def _forced_starts(
        self, missions: Sequence[Mission], n_forced: int
    ) -> Iterator[tuple[Any, Any, Any, list]]:
        """``(policy, encoding, state after the forced visits, missions)`` of each batch of
        :attr:`batch_size` missions (all padded to the largest), in the inference context."""
        import torch as th

        from rf_sb3.policy.state import DecodeState

        player = self.player_for(missions)
        policy = player.policy
        with self._inference():
            for s in range(0, len(missions), player.batch_size):
                chunk = list(missions[s : s + player.batch_size])
                obs = player.observe(chunk)
                enc = policy.encode(obs)
                state = DecodeState.from_obs(obs)
                for area in range(n_forced):
                    act = th.zeros((len(chunk), 3), dtype=th.long, device=enc.nodes.device)
                    act[:, 0] = area
                    state = state.advance(enc.mission, act, check=False)
                yield policy, enc, state, chunk

    @contextlib.contextmanager
    def _inference(self) -> Iterator[None]:
        """The player's inference context (:meth:`EpisodePlayer.inference`); when it had to switch
        the policy out of training mode, the policies rebuilt for other sizes are dropped (copies
        of weights that may have changed since)."""
        with self.player.inference() as switched:
            if switched:
                self._players.clear()
            yield

    def _decisions(self, missions: Sequence[Mission], ep: Any, numbers: Sequence[int]) -> list[Decisions]:
        """The decisions of each row of a played episode (``missions[b]`` is row ``b``'s mission,
        ``numbers[b]`` its index in the caller's list, named in errors). A mission the policy read
        through fewer corners than it has (:mod:`envs.corner_view`) gets its entry corners mapped
        back to its own and no cost (the episode priced the view, not the mission)."""
        actions = ep.plan_actions.cpu().numpy().astype(np.int64)
        n_steps = ep.n_steps.cpu().numpy()
        costs = ep.costs.double().cpu().numpy()
        out = []
        for b, m in enumerate(missions):
            if n_steps[b] != m.n_areas:
                raise RuntimeError(
                    f"mission {numbers[b]}: episode ended after {n_steps[b]} steps, expected {m.n_areas}"
                )
            order, corners, patterns = (c.copy() for c in required_choices(actions[b, : m.n_areas]))
            index = self.player.corner_index(m)
            if index is None:
                out.append(Decisions(order, corners, patterns, cost=float(costs[b])))
            else:
                out.append(Decisions(order, index[order, corners], patterns, cost=None))
        return out

    def rollout(self, missions: Sequence[Mission], deterministic: bool) -> list[Decisions]:
        """One episode per mission, all missions decoded together (eval mode, no autograd).

        Sampling draws from torch's global RNG (the planner seeds it inside a fork).

        :param missions: missions of :attr:`n_corners` corners (at most :attr:`max_areas` areas)
        :param deterministic: greedy decoding (``True``) or sampling from the policy
        """
        self.check_fits(missions)
        out = []
        with self._inference():
            for s in range(0, len(missions), self.batch_size):
                chunk = list(missions[s : s + self.batch_size])
                player = self.player_for(chunk)
                ep = player.play(player.observe(chunk), deterministic=deterministic)
                out.extend(self._decisions(chunk, ep, range(s, s + len(chunk))))
        return out
