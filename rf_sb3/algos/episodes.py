"""Playing a REINFORCE batch: rows of the same mission share one encoder pass.

A batch of rows (:meth:`~rf_sb3.algos.baseline_base.Baseline.expand`: a mission's starts and
symmetric images, consecutive) is played by an :class:`~rf_sb3.policy.player.EpisodePlayer`; each
run of consecutive rows holding the same ``Mission`` object is observed and encoded once and its
rows reuse that encoding (as POMO's reference code does), which plays the same episodes as
encoding every row.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch as th

from envs import Mission
from rf_sb3.policy.player import EpisodePlayer
from rf_sb3.policy.rollout import Rollout


def runs_of_the_same_mission(missions: Sequence[Mission]) -> tuple[list[Mission], th.Tensor | None]:
    """The first mission of each run of consecutive rows holding the same ``Mission`` object, and
    the ``(len(missions),)`` index of each row's run (``None`` when every row is its own run)."""
    firsts = [i for i in range(len(missions)) if i == 0 or missions[i] is not missions[i - 1]]
    if len(firsts) == len(missions):
        return list(missions), None
    lengths = th.diff(th.tensor([*firsts, len(missions)]))
    return [missions[i] for i in firsts], th.repeat_interleave(th.arange(len(firsts)), lengths)


def play_rows(
    player: EpisodePlayer,
    missions: Sequence[Mission],
    deterministic: bool = False,
    first_areas: np.ndarray | None = None,
    with_entropy: bool = False,
) -> tuple[Rollout, dict[str, th.Tensor]]:
    """One episode per row, each run of rows of the same mission encoded once (gradients flow
    when grad is enabled).

    :param player: plays the episodes (its policy, cost model, fixed and solved heads)
    :param missions: the ``E`` missions, one row each
    :param deterministic: greedy decoding
    :param first_areas: ``(E,)`` forced first area of each row, or ``None``
    :param with_entropy: also compute each step's exact joint entropy
    :return: the episodes (``costs`` ``(E,)``, ``log_prob`` ``(E,)``, ...) and the ``(E, ...)``
        reset observation tensors they were played from
    """
    distinct, repeat = runs_of_the_same_mission(missions)
    obs = player.observe(distinct)
    encoding = None
    if repeat is not None:
        repeat = repeat.to(player.policy.device)
        encoding = player.policy.encode(obs).index(repeat)
        obs = {key: value[repeat] for key, value in obs.items()}
    ep = player.play(
        obs,
        deterministic=deterministic,
        first_areas=first_areas,
        with_entropy=with_entropy,
        encoding=encoding,
    )
    return ep, obs


__all__ = ["play_rows", "runs_of_the_same_mission"]
