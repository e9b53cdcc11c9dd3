"""The episode player: whole episodes of a :class:`RouteFormerPolicy` on one encoding, in torch.

Every user of whole episodes goes through :class:`EpisodePlayer` — REINFORCE (its sampled
episodes and greedy costs), the REINFORCE baselines, the :class:`~rf_sb3.planner.Planner`'s model
backend, tuning's validation and the benchmarks::

    player = EpisodePlayer(policy, cost_model="transit")
    obs = player.observe(missions)                    # padded reset observation (B, ...), any sizes
    ep = player.play(obs)                             # sampled, with gradients when grad is enabled
    ep.costs, ep.log_prob                             # (B,), (B,): loss = ((ep.costs - b) * ep.log_prob)
    player.play(obs, deterministic=True)              # greedy
    player.play(obs, actions=ep.actions)              # teacher forcing: log-probs of given actions
    player.play(obs, first_areas=th.tensor([...]))    # multi-start: forced first area per row
    player.greedy_costs(missions)                     # numpy (M,), eval mode, no autograd, batched
    player.symmetric(missions)                        # the 8 symmetry-transformed copies of each
    with player.inference(): ...                      # eval mode + no autograd, training mode restored

    roll = rollout(policy, obs)                       # the policy alone: a Rollout, no cost model

The mission is encoded once per episode (:meth:`RouteFormerPolicy.encode`); every decoder step
reads that encoding and a torch-side :class:`DecodeState` advanced with the env's dynamics
(:meth:`DecodeState.advance`), so nothing goes through numpy between steps. Missions of
different sizes share a batch: the reset observation is padded to the policy's ``N`` and each
row's episode ends when its areas are used up (its later steps are masked, ``Rollout.live``).
The numpy env is the reference: ``tests/test_policy_player.py`` steps it with the player's
actions and checks every observation, log-probability and cost.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np
import torch as th

from envs import Mission
from envs.corner_view import corner_view
from envs.costs import check_cost_model
from rf_sb3.policy.fast_decode import fast_decode, fast_decode_applies
from rf_sb3.policy.observation import env_config, reset_observation, to_tensors
from rf_sb3.policy.rollout import Rollout, tour_cost
from rf_sb3.policy.solved import placeholder_actions, solve_modes
from rf_sb3.policy.state import DecodeState, Encoding
from rf_sb3.policy.teacher import batched_log_probs_apply, episode_log_probs

if TYPE_CHECKING:
    from rf_sb3.policy.routeformer_policy import RouteFormerPolicy


def decode(
    policy: RouteFormerPolicy,
    encoding: Encoding,
    state: DecodeState,
    deterministic: bool = False,
    actions: th.Tensor | None = None,
    first_areas: th.Tensor | None = None,
    with_entropy: bool = False,
) -> tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor | None]:
    """Decode from ``state`` until every row is finished, reusing ``encoding`` at every step.

    :param policy: the policy whose decoders are used
    :param encoding: :meth:`RouteFormerPolicy.encode` of the missions
    :param state: the initial state (:meth:`DecodeState.from_obs` of the reset observation)
    :param deterministic: greedy (each head's argmax given the earlier heads) instead of sampling
    :param actions: ``(B, T, H)`` teacher-forced actions: their log-probabilities are computed
        instead of choosing actions
    :param first_areas: ``(B,)`` long, the area each row must visit first (its probability is then
        1, so the first step's log-probability is that of the other heads only)
    :param with_entropy: also compute each step's exact joint entropy
    :return: actions ``(B, T, H)``, step log-probabilities ``(B, T)``, live ``(B, T)``, entropies
        ``(B, T)`` or ``None``
    """
    bsz = encoding.batch_size
    n_max = state.visited.shape[1]
    if first_areas is not None:
        first_areas = th.as_tensor(first_areas, device=state.visited.device).long().reshape(-1)
        if first_areas.shape[0] != bsz:
            raise ValueError(f"first_areas has {first_areas.shape[0]} entries for {bsz} batch rows")
        bad = (first_areas < 0) | (first_areas >= n_max)
        if not bool(bad.any()):
            bad = ~state.area_valid[encoding.rows, first_areas]
        if bool(bad.any()):
            row = int(th.nonzero(bad)[0, 0])
            raise ValueError(
                f"first_areas[{row}] = {int(first_areas[row])} is not a valid area of batch row {row}"
            )
    if actions is None and not with_entropy and (first_areas is None or not bool((state.first >= 0).any())):
        steps = fast_decode_applies(policy, encoding, state)
        if steps is not None:  # the same values in fewer operations (planning, baselines, sampling)
            acts, lps, live = fast_decode(policy, encoding, state, steps, deterministic, first_areas)
            return acts, lps, live, None
    forced_mask = None
    if first_areas is not None:
        total = sum(d.n_choices for d in policy.decoders.values())
        forced_mask = th.ones((bsz, total), dtype=th.bool, device=state.visited.device)
        forced_mask[:, :n_max] = False
        forced_mask[encoding.rows, first_areas] = True
    if actions is not None:
        actions = th.as_tensor(actions, device=state.visited.device).long()
        if actions.dim() != 3 or actions.shape[0] != bsz:
            raise ValueError(f"teacher-forced actions must be (B={bsz}, T, H), got {tuple(actions.shape)}")
    steps, lps, lives, ents = [], [], [], []
    live = ~state.done
    all_live = bool(live.all())  # equal-size missions: no per-step masking needed until the end
    # equal-size missions choosing their own actions: every step visits one area of every row, so
    # the episode length is known and the loop needs no per-step test of which rows are finished
    left = state.area_valid.sum(-1)
    fixed_steps = int(left[0]) if actions is None and all_live and bool((left == left[0]).all()) else None
    t = 0
    while (t < fixed_steps) if fixed_steps is not None else bool(live.any()):
        if actions is not None and t >= actions.shape[1]:
            break
        dist = policy.decode_step(
            encoding, state, action_masks=forced_mask if t == 0 else None, allow_empty=True
        )
        if actions is None:
            a = dist.get_actions(deterministic=deterministic)
        else:
            a = actions[:, t]
        lp = dist.log_prob(a)
        ent = dist.entropy() if with_entropy else None
        if not all_live:
            zero = th.zeros((), dtype=lp.dtype, device=lp.device)
            lp = th.where(live, lp, zero)
            ent = th.where(live, ent, zero) if ent is not None else None
            a = th.where(live[:, None], a, th.zeros_like(a))
        steps.append(a)
        lps.append(lp)
        lives.append(live)
        if ent is not None:
            ents.append(ent)
        state = state.advance(encoding.mission, a, check=actions is not None, all_live=all_live)
        t += 1
        if fixed_steps is None:
            live = ~state.done
            all_live = all_live and bool(live.all())
    if actions is not None and bool((~state.done).any()):
        raise ValueError(f"teacher-forced actions end after {t} steps but some missions are not finished")
    if not steps:
        raise ValueError("nothing to decode: every mission of the batch is already finished")
    return (
        th.stack(steps, dim=1),
        th.stack(lps, dim=1),
        th.stack(lives, dim=1),
        th.stack(ents, dim=1) if with_entropy else None,
    )


def rollout(
    policy: RouteFormerPolicy,
    obs: dict[str, th.Tensor],
    deterministic: bool = False,
    actions: th.Tensor | None = None,
    encoding: Encoding | None = None,
    with_entropy: bool = False,
) -> Rollout:
    """Decode whole episodes of ``policy`` from ``obs`` (usually the reset observation), encoding
    once; no cost model, fixed or solved heads (:meth:`EpisodePlayer.play` adds them and the costs).

    :param policy: the policy that decides
    :param obs: dict of ``(B, ...)`` observation tensors
    :param deterministic: greedy instead of sampling
    :param actions: ``(B, T, H)`` teacher-forced actions whose log-probabilities are wanted
    :param encoding: reuse an encoding of the same missions instead of encoding ``obs``
    :param with_entropy: also return per-step exact joint entropies
    """
    enc = policy.encode(obs) if encoding is None else encoding
    acts, lps, live, ents = decode(
        policy, enc, DecodeState.from_obs(obs), deterministic, actions, with_entropy=with_entropy
    )
    return Rollout(acts, lps, live, ents, enc)


class EpisodePlayer:
    """Play whole episodes of ``policy`` on missions, encoding each mission once.

    :param policy: the policy that decides (its ``N`` = ``max_areas`` pads every batch)
    :param cost_model: ``"transit"``, ``"mission"`` or ``"tsp"`` (as the env's)
    :param fixed_heads: e.g. ``{"pattern": 0}``: that head's mask allows only the given value (as
        the env's ``fixed_heads``; TSP mode fixes ``start`` and ``pattern`` to 0)
    :param batch_size: missions per batch of :meth:`greedy`, :meth:`greedy_costs` and :meth:`sample`
    :param solved_heads: e.g. ``("start", "pattern")``: decided by the mode DP for each decoded order
        (as the env's ``solved_heads``, :mod:`rf_sb3.policy.solved`): the policy decodes the
        placeholder 0 for them, so only the learned heads enter ``log_prob`` and ``entropy``; the
        episode's ``costs`` are those of the solved plans (``Rollout.solved_actions``), and
        teacher-forced ``actions`` force the learned heads only
    """

    def __init__(
        self,
        policy: RouteFormerPolicy,
        cost_model: str = "transit",
        fixed_heads: Mapping[str, int] | None = None,
        batch_size: int = 1024,
        solved_heads: Sequence[str] | None = None,
    ) -> None:
        check_cost_model(cost_model)
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        fixed = dict(fixed_heads or {})  # cost_model "tsp" fixes start and pattern itself (TSP mode)
        solved = tuple(solved_heads or ())
        if solved:  # the env's validation (names, kinds, conflicts), so the player and the env agree
            env_config(int(policy.observation_space["area_mask"].shape[0]), cost_model, fixed or None, solved)
        self.policy = policy
        self.cost_model = cost_model
        self.fixed_heads = fixed
        self.solved_heads = solved
        self.batch_size = int(batch_size)

    @classmethod
    def for_env_config(cls, policy: RouteFormerPolicy, config: object, **kwargs: object) -> EpisodePlayer:
        """The player of an ``envs.config.EnvConfig`` (its cost model, fixed and solved heads)."""
        return cls(
            policy,
            cost_model=config.cost_model,  # type: ignore[attr-defined]
            fixed_heads=config.fixed_heads,  # type: ignore[attr-defined]
            solved_heads=getattr(config, "solved_heads", ()),
            **kwargs,  # type: ignore[arg-type]
        )

    def with_policy(self, policy: RouteFormerPolicy) -> EpisodePlayer:
        """A player of another policy with the same cost model, fixed and solved heads and batch size."""
        return EpisodePlayer(
            policy, self.cost_model, self.fixed_heads, self.batch_size, solved_heads=self.solved_heads
        )

    @property
    def max_areas(self) -> int:
        """``N``: the largest mission the policy takes."""
        return int(self.policy.observation_space["area_mask"].shape[0])

    # ------------------------------------------------------------ observations
    @property
    def max_corners(self) -> int:
        """``K``: the corner slots per area the policy reads."""
        return int(self.policy.observation_space["corners"].shape[1])

    def observe(self, missions: Sequence[Mission]) -> dict[str, th.Tensor]:
        """The reset observation of ``missions``, padded to :attr:`max_areas`, on the policy's device.

        Areas with fewer corners than :attr:`max_corners` are padded and masked; an area with more
        is read through ``K`` of its corners (:func:`envs.corner_view.corner_view`), so the
        episode's entry-corner actions index those ``K`` (:meth:`corner_index` maps them back).

        :raises ValueError: naming a mission with more areas than the policy takes
        """
        k = self.max_corners
        for b, m in enumerate(missions):
            if m.n_areas > self.max_areas:
                raise ValueError(
                    f"mission {b} has {m.n_areas} areas; the policy takes at most {self.max_areas} (max_areas)"
                )
        seen = [corner_view(m, k)[0] if m.n_corners > k else m for m in missions]
        obs = reset_observation(
            seen, self.max_areas, self.cost_model, self.fixed_heads or None, self.solved_heads, k
        )
        return to_tensors(obs, self.policy.device)

    def corner_index(self, mission: Mission) -> np.ndarray | None:
        """``(n, K)`` the real corner index of each corner slot :meth:`observe` showed the policy
        for ``mission``, or ``None`` when it was shown its own corners (at most :attr:`max_corners`)."""
        if mission.n_corners <= self.max_corners:
            return None
        return corner_view(mission, self.max_corners)[1]

    # ------------------------------------------------------------------ episodes
    def play(
        self,
        obs: dict[str, th.Tensor] | Sequence[Mission],
        deterministic: bool = False,
        actions: th.Tensor | None = None,
        first_areas: th.Tensor | np.ndarray | None = None,
        with_entropy: bool = False,
        encoding: Encoding | None = None,
    ) -> Rollout:
        """Play one episode per row (gradients flow when grad is enabled).

        :param obs: reset observation tensors (:meth:`observe`) or the missions themselves
        :param deterministic: greedy decoding instead of sampling
        :param actions: ``(B, T, H)`` teacher-forced actions whose log-probabilities are wanted
        :param first_areas: ``(B,)`` forced first area of each row (multi-start)
        :param with_entropy: also compute each step's exact joint entropy
        :param encoding: reuse an encoding of the same observation instead of encoding it
        """
        if not isinstance(obs, dict):
            obs = self.observe(list(obs))
        enc = self.policy.encode(obs) if encoding is None else encoding
        state = DecodeState.from_obs(obs)
        sampled_with_grad = (
            not deterministic and actions is None and not with_entropy and th.is_grad_enabled()
        )
        if sampled_with_grad and batched_log_probs_apply(self.policy):
            # a training episode: sample without autograd, then log p of all steps in one pass
            with th.no_grad():
                acts, _, live, _ = decode(self.policy, enc, state, first_areas=first_areas)
            forced = None if first_areas is None else th.as_tensor(first_areas, device=acts.device)
            lps = episode_log_probs(self.policy, enc, state, acts, live, forced)
            return self._finish(Rollout(acts, lps, live, None, enc))
        if actions is not None and self.solved_heads:
            actions = placeholder_actions(
                th.as_tensor(actions, device=state.visited.device), self.solved_heads
            )
        acts, lps, live, ents = decode(
            self.policy,
            enc,
            state,
            deterministic=deterministic,
            actions=actions,
            first_areas=first_areas,
            with_entropy=with_entropy,
        )
        return self._finish(Rollout(acts, lps, live, ents, enc))

    def _finish(self, ep: Rollout) -> Rollout:
        """``ep`` with its costs (and, with solved heads, the mode DP's plans: ``solved_actions``)."""
        if self.solved_heads:
            ep.costs, ep.solved_actions = solve_modes(
                ep.encoding.mission, ep.actions, ep.live, self.cost_model, self.solved_heads
            )
        else:
            ep.costs = tour_cost(ep.encoding.mission, ep.actions, ep.live, self.cost_model)
        return ep

    @contextlib.contextmanager
    def inference(self) -> Iterator[bool]:
        """The inference context of the policy: eval mode and ``torch.inference_mode`` for the
        block, the policy's training mode restored after it (:meth:`greedy`, :meth:`sample` and
        the planner's backend play in it).

        :return: (as the ``with`` target) whether the policy was in training mode and was
            switched to eval mode for the block (a policy in eval mode already is left alone:
            no module walk, e.g. while planning)
        """
        was_training = self.policy.training
        if was_training:
            self.policy.set_training_mode(False)
        try:
            with th.inference_mode():
                yield was_training
        finally:
            if was_training:
                self.policy.set_training_mode(True)

    def _batches(self, missions: Sequence[Mission]) -> list[list[Mission]]:
        missions = list(missions)
        if not missions:
            raise ValueError("no missions given")
        return [missions[s : s + self.batch_size] for s in range(0, len(missions), self.batch_size)]

    def greedy(self, missions: Sequence[Mission]) -> list[Rollout]:
        """Greedy episodes of any number of missions (any sizes up to :attr:`max_areas`), in
        batches of :attr:`batch_size`, in eval mode and without autograd; the policy's training
        mode is restored afterwards."""
        with self.inference():
            return [self.play(self.observe(chunk), deterministic=True) for chunk in self._batches(missions)]

    def greedy_costs(self, missions: Sequence[Mission]) -> np.ndarray:
        """Greedy plan cost of every mission.

        :return: ``(len(missions),)`` float64
        """
        return np.concatenate([ep.costs.double().cpu().numpy() for ep in self.greedy(missions)])

    def sample(self, missions: Sequence[Mission], generator_seed: int | None = None) -> list[Rollout]:
        """Sampled episodes (eval mode, no autograd), in batches; ``generator_seed`` seeds torch's
        global RNG inside a fork (the caller's RNG state is left alone)."""
        devices = [self.policy.device] if self.policy.device.type == "cuda" else []
        with th.random.fork_rng(devices=devices), self.inference():
            if generator_seed is not None:
                th.manual_seed(generator_seed)
            return [self.play(self.observe(chunk)) for chunk in self._batches(missions)]

    @staticmethod
    def symmetric(missions: Sequence[Mission]) -> list[tuple[str, Mission]]:
        """The 8 symmetry-transformed copies of each mission, mission by mission
        (``(transform name, transformed mission)``; see :mod:`rf_sb3.symmetry`)."""
        from rf_sb3 import symmetry

        return [(name, symmetry.transform_mission(m, name)) for m in missions for name in symmetry.TRANSFORMS]
