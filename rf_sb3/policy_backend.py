"""Planning with a trained model: load an SB3 model zip and play its policy's episodes.

:class:`PolicyBackend` is the small interface the :class:`~rf_sb3.planner.Planner` needs from a
learned planner: its size cap (if any) and one rollout per mission.
:class:`SB3PolicyBackend` implements it for any SB3 ``BaseAlgorithm`` whose policy is a
``RouteFormerPolicy`` (``MaskablePPO``, this project's ``REINFORCE``) with the
:class:`~rf_sb3.policy.player.EpisodePlayer`: the missions of a call (any sizes: no parameter of
the policy depends on the number of areas, so a batch larger than the trained size is played by a
copy of the policy rebuilt for it, same weights) are padded into one batch, encoded once and
decoded in torch with the env's dynamics — the same plans as stepping ``envs.CoverageRoutingEnv`` with ``model.predict``
(``tests/test_planner_model.py`` checks it), without re-encoding at every step.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from envs import Mission
from envs.heads import required_choices
from rf_sb3.models.registry import DEFAULT_MODEL, MODELS_DIR, ModelNotFoundError, resolve

#: the default shipped model's weights (``rf_sb3.models``; ``pyproject.toml`` packages ``rf_sb3/models/*.zip``)
SHIPPED_MODEL = MODELS_DIR / f"{DEFAULT_MODEL}.zip"
ALGOS = ("maskable_ppo", "reinforce", "imitation")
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
    """One rollout's decisions, in visiting order."""

    order: np.ndarray
    corners: np.ndarray
    patterns: np.ndarray
    #: the rollout's cost as the backend scored it (its cost model, in the frame it decoded; with
    #: solved heads that of the mode DP's plan), ``None`` when not known
    cost: float | None = None


class PolicyBackend(Protocol):
    """What the planner needs from a learned policy."""

    #: the largest mission it plans (``None``: any size)
    max_areas: int | None
    n_corners: int
    # optional: ``batch_size``, the rollouts a backend decodes together (it plays a longer list in
    # batches of that size); the planner's memory check counts one such batch, else the whole call

    def rollout(self, missions: Sequence[Mission], deterministic: bool) -> list[Decisions]:
        """One episode per mission: greedy (``deterministic``) or sampled decisions."""
        ...

    # optional: ``rollout_starts(missions, starts) -> list[list[Decisions]]``, greedy multi-start
    # decoding (:meth:`SB3PolicyBackend.rollout_starts`); the planner's ``starts > 1`` needs it


def _algo_class(name: str) -> Any:
    if name == "maskable_ppo":
        from sb3_contrib import MaskablePPO

        return MaskablePPO
    if name == "reinforce":
        from rf_sb3 import REINFORCE

        return REINFORCE
    if name == "imitation":
        from rf_sb3.algos.imitation import Imitation

        return Imitation
    raise ValueError(f"unknown algo {name!r}; choose one of {list(ALGOS)}")


def detect_algo(path: Path) -> str:
    """Which algorithm saved a model zip: ``MaskablePPO`` saves PPO's ``clip_range``, this
    project's ``REINFORCE`` its ``baseline_name``, ``Imitation`` its ``solver`` and ``rotate``.

    Only the names of the zip's ``data`` JSON are looked at (:func:`rf_sb3.models.file_format.read_data`):
    nothing is unpickled, so it is safe on any file.

    :raises ValueError: for an unreadable zip, a weights-only zip (no algorithm to load it with)
        or one saved by another algorithm
    """
    from rf_sb3.models.file_format import read_data, zip_kind

    data = read_data(path)
    if zip_kind(data) != "checkpoint":
        raise ValueError(
            f"{path}: a weights-only model zip, not a training checkpoint (no algorithm to detect)"
        )
    data = data or {}
    if "clip_range" in data:
        return "maskable_ppo"
    if "baseline_name" in data:
        return "reinforce"
    if "solver" in data and "rotate" in data:
        return "imitation"
    raise ValueError(
        f"{path}: cannot tell which algorithm saved this model (not MaskablePPO, REINFORCE or Imitation); "
        f"pass algo= one of {list(ALGOS)}"
    )


def load_model(
    path: str | os.PathLike | None = None,
    algo: str | None = None,
    device: str = "cpu",
    max_areas: int | None = None,
    trusted: bool = False,
) -> Any:
    """Load a model: a shipped one by name, a weights-only zip, or a trained SB3 model zip.

    A weights-only zip (format 2, :mod:`rf_sb3.models.file_format`) is pure data: it is read and
    checked without unpickling anything. A training checkpoint (and a weights-only zip of format
    1) is loaded by SB3, which **unpickles** objects stored in it (code can run): only with
    ``trusted=True``. The file's kind is told from its ``data`` JSON alone, before any SB3 loading.

    :param path: a ``.zip`` (``MaskablePPO`` / ``REINFORCE`` / ``Imitation`` checkpoint, or a
        weights-only zip of ``rf_sb3.models.weights``), a shipped model's name
        (``rf_sb3.models.shipped_names()``), or ``None``: the default shipped model
    :param algo: ``"maskable_ppo"``, ``"reinforce"`` or ``"imitation"`` for a checkpoint; ``None``: detected
    :param device: torch device
    :param max_areas: serve missions of up to this many areas (``N``) instead of the size the model
        was trained with: the policy is rebuilt for ``N`` with the same weights (no parameter of a
        ``RouteFormerPolicy`` depends on ``N``; see :func:`with_max_areas`). ``None``: as trained
    :param trusted: load a checkpoint or a format-1 zip (SB3 unpickles it): a file you trained or
        otherwise trust. Without it such a file raises ``UntrustedCheckpointError`` saying how to
        export a weights-only copy (``rf-sb3 model export``)
    :return: the SB3 algorithm, or a ``WeightsOnlyModel`` (its ``env_kwargs`` are the env
        keyword arguments the model needs)
    :raises ModelNotFoundError: for a missing file or a name with no shipped weights (naming it
        and the shipped names)
    :raises ValueError: for a ``max_areas`` that is not a positive integer, a model whose
        policy is not a ``RouteFormerPolicy``, a malformed weights-only zip (``ModelFileError``) or
        an untrusted checkpoint (``UntrustedCheckpointError``)
    """
    from rf_sb3.models.file_format import read_data, untrusted_error, zip_kind

    if max_areas is not None:
        _check_max_areas(max_areas)
    path = resolve(path)
    kind = zip_kind(read_data(path))
    if kind == "weights":
        from rf_sb3.models.weights import load_weights

        model = load_weights(path, device=device)
    elif not trusted:
        raise untrusted_error(path, kind)
    elif kind == "legacy_weights":
        from rf_sb3.models.weights import load_trusted_legacy_weights

        model = load_trusted_legacy_weights(path, device=device)
    else:
        name = algo or detect_algo(path)
        model = _algo_class(name).load(path, device=device)
    return model if max_areas is None else with_max_areas(model, int(max_areas))


def _check_max_areas(max_areas: object) -> None:
    if isinstance(max_areas, bool) or not isinstance(max_areas, (int, np.integer)) or max_areas < 1:
        raise ValueError(f"max_areas must be a positive integer, got {max_areas!r}")


def with_max_areas(model: Any, max_areas: int) -> Any:
    """Give a loaded model a policy for missions of up to ``max_areas`` areas, same weights.

    The model's ``policy``, ``observation_space`` and ``action_space`` are replaced in place (the
    model is for planning afterwards: an SB3 algorithm's rollout buffer keeps the trained size).

    :param model: an SB3 algorithm or a ``WeightsOnlyModel`` with a ``RouteFormerPolicy``
    :param max_areas: ``N`` of the rebuilt policy
    :return: ``model``
    :raises ValueError: for a bad ``max_areas`` or a policy of another class
    """
    from rf_sb3.policy import RouteFormerPolicy

    _check_max_areas(max_areas)
    policy = getattr(model, "policy", None)
    if not isinstance(policy, RouteFormerPolicy):
        raise ValueError(
            f"max_areas= rebuilds a RouteFormerPolicy; this model's policy is {type(policy).__name__}"
        )
    if int(policy.observation_space["area_mask"].shape[0]) == max_areas:
        return model
    k = int(policy.observation_space["corners"].shape[1])
    new = policy.with_max_areas(int(max_areas))
    if int(new.observation_space["corners"].shape[1]) != k:
        raise ValueError(
            f"max_areas= cannot rebuild a policy for {k}-corner areas (only the default corners)"
        )
    model.policy = new
    model.observation_space = new.observation_space
    model.action_space = new.action_space
    return model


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
        policy; a larger batch by a copy rebuilt for its largest mission (same weights, cached)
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
            _check_max_areas(max_areas)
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
        """Raise ``ValueError`` naming the first mission above the cap or with other corners."""
        for b, m in enumerate(missions):
            if self.max_areas is not None and m.n_areas > self.max_areas:
                raise ValueError(
                    f"mission {b} has {m.n_areas} areas; this planner is capped at {self.max_areas} "
                    "(its max_areas); load it without max_areas to plan any size, or use a solver (method=...)"
                )
            if m.n_corners > self.n_corners:  # fewer are padded and masked by the player
                raise ValueError(
                    f"mission {b} has areas of up to {m.n_corners} corners; this model reads at most "
                    f"{self.n_corners} corners per area (its encoder embeds that many): plan it with a solver (method=...)"
                )

    def padded_areas(self, missions: Sequence[Mission]) -> int:
        """``N`` the missions are padded to: the policy's own, or the largest mission's if larger."""
        return max([self.trained_areas, *(m.n_areas for m in missions)])

    def player_for(self, missions: Sequence[Mission]) -> Any:
        """The :class:`~rf_sb3.policy.EpisodePlayer` that plays ``missions`` together: the model's
        own for missions up to :attr:`trained_areas`, else one of a policy rebuilt for the largest
        (:meth:`RouteFormerPolicy.with_max_areas`, same weights; the last :attr:`CACHED_SIZES` kept).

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

    def rollout_starts(self, missions: Sequence[Mission], starts: int) -> list[list[Decisions]]:
        """Greedy multi-start decoding (POMO's inference, Kwon et al. 2020): per mission the greedy
        episode, then ``k - 1`` greedy episodes whose first area is forced to the area at positions
        ``j * n // k`` (``j = 1 … k - 1``) of that greedy tour, ``k = min(starts, n)``, ``n`` the
        mission's areas. Each mission is encoded once; its ``k`` episodes share the encoding.

        :param missions: missions of :attr:`n_corners` corners (at most :attr:`max_areas` areas)
        :param starts: episodes per mission (``1``: the greedy one only)
        :return: per mission its ``k`` decisions, the greedy episode's first
        """
        import torch as th

        if isinstance(starts, bool) or not isinstance(starts, (int, np.integer)) or starts < 1:
            raise ValueError(f"starts must be a positive integer, got {starts!r}")
        self.check_fits(missions)
        per_batch = max(1, self.batch_size // int(starts))  # rows decoded together stay <= batch_size
        out: list[list[Decisions]] = []
        with self.inference():
            for s in range(0, len(missions), per_batch):
                chunk = list(missions[s : s + per_batch])
                player = self.player_for(chunk)
                policy = player.policy
                obs = player.observe(chunk)
                enc = policy.encode(obs)
                numbers = range(s, s + len(chunk))  # the missions' indices in the call, for errors
                greedy = self._decisions(chunk, player.play(obs, deterministic=True, encoding=enc), numbers)
                rows, firsts = [], []
                for b, (m, d) in enumerate(zip(chunk, greedy)):
                    k = min(int(starts), m.n_areas)
                    firsts.extend(int(d.order[(j * m.n_areas) // k]) for j in range(1, k))
                    rows.extend([b] * (k - 1))
                groups = [[d] for d in greedy]
                if rows:
                    idx = th.tensor(rows, device=enc.nodes.device)
                    ep = player.play(
                        {key: v[idx] for key, v in obs.items()},
                        deterministic=True,
                        encoding=enc.index(idx),
                        first_areas=th.tensor(firsts, device=enc.nodes.device),
                    )
                    extra = self._decisions([chunk[b] for b in rows], ep, [s + b for b in rows])
                    for b, d in zip(rows, extra):
                        groups[b].append(d)
                out.extend(groups)
        return out

    @contextlib.contextmanager
    def inference(self) -> Iterator[None]:
        """Eval mode and no autograd for the body; the policy's training mode is restored after
        (rebuilt policies are made from the model's in eval mode and stay so)."""
        import torch as th

        policy = self.player.policy
        was_training = policy.training
        if was_training:  # a module walk: skipped in eval mode (the backend sets it once)
            policy.set_training_mode(False)
            self._players.clear()  # copies of a policy whose weights may have changed since
        try:
            with th.inference_mode():
                yield
        finally:
            if was_training:
                policy.set_training_mode(True)

    @staticmethod
    def _decisions(missions: Sequence[Mission], ep: Any, numbers: Sequence[int]) -> list[Decisions]:
        """The decisions of each row of a played episode (``missions[b]`` is row ``b``'s mission,
        ``numbers[b]`` its index in the caller's list, named in errors)."""
        actions = ep.plan_actions.cpu().numpy().astype(np.int64)
        n_steps = ep.n_steps.cpu().numpy()
        costs = ep.costs.double().cpu().numpy()
        out = []
        for b, m in enumerate(missions):
            if n_steps[b] != m.n_areas:
                raise RuntimeError(
                    f"mission {numbers[b]}: episode ended after {n_steps[b]} steps, expected {m.n_areas}"
                )
            choices = (c.copy() for c in required_choices(actions[b, : m.n_areas]))
            out.append(Decisions(*choices, cost=float(costs[b])))
        return out

    def rollout(self, missions: Sequence[Mission], deterministic: bool) -> list[Decisions]:
        """One episode per mission, all missions decoded together (eval mode, no autograd).

        Sampling draws from torch's global RNG (the planner seeds it inside a fork).

        :param missions: missions of :attr:`n_corners` corners (at most :attr:`max_areas` areas)
        :param deterministic: greedy decoding (``True``) or sampling from the policy
        """
        self.check_fits(missions)
        out = []
        with self.inference():
            for s in range(0, len(missions), self.batch_size):
                chunk = list(missions[s : s + self.batch_size])
                player = self.player_for(chunk)
                ep = player.play(player.observe(chunk), deterministic=deterministic)
                out.extend(self._decisions(chunk, ep, range(s, s + len(chunk))))
        return out
