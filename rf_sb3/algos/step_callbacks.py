"""SB3's per-step callbacks for episodes that were played whole, not stepped.

REINFORCE plays a batch of episodes to their end on one encoding and Imitation scores whole
expert plans, so neither steps an env; :func:`emulate_env_steps` gives a callback what SB3's
``collect_rollouts`` would: one ``callback.on_step()`` per decoder step (one area decision of
every row still deciding), ``num_timesteps`` advanced by those rows first, and ``callback.locals``
updated with the explicit set :data:`STEP_LOCALS` (SB3's callbacks read ``infos`` and ``dones``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback

#: the names a callback finds in ``self.locals`` at each emulated step:
#: ``self`` (the algorithm), ``callback``, ``env`` (the algorithm's env, not stepped),
#: ``n_steps`` (decoder steps so far, ``1 .. T``), ``dones`` ``(E,)`` bool (rows whose episode
#: ended at this step) and ``infos`` (``E`` dicts; at the last step the ``infos`` given, e.g.
#: each row's ``"episode"`` record). Per-step ``rewards`` do not exist: an episode is priced at its end.
STEP_LOCALS: tuple[str, ...] = ("self", "callback", "env", "n_steps", "dones", "infos")


def emulate_env_steps(
    algo: BaseAlgorithm,
    callback: BaseCallback,
    n_steps: np.ndarray,
    n_decoder_steps: int,
    infos: list[dict[str, Any]] | None = None,
) -> bool:
    """Call ``callback.on_step()`` once per decoder step of a played batch.

    Before the call of step ``t`` (``0 .. n_decoder_steps − 1``), ``algo.num_timesteps`` grows by
    the rows still deciding (``n_steps > t``) and the callback's locals are updated with
    :data:`STEP_LOCALS`.

    :param algo: the algorithm whose ``num_timesteps`` counts the decisions
    :param callback: the (list of) callback(s) of ``learn``
    :param n_steps: ``(E,)`` decisions of each row's episode
    :param n_decoder_steps: ``T``, the decoder steps of the batch (at least ``max(n_steps)``)
    :param infos: the ``E`` info dicts of the last step (default: empty dicts)
    :return: ``False`` as soon as a callback asks to stop training
    """
    rows = len(n_steps)
    for t in range(n_decoder_steps):
        algo.num_timesteps += int((n_steps > t).sum())
        last = t == n_decoder_steps - 1
        step_infos = infos if last and infos is not None else [{} for _ in range(rows)]
        callback.update_locals(
            {
                "self": algo,
                "callback": callback,
                "env": algo.env,
                "n_steps": t + 1,
                "dones": n_steps == t + 1,
                "infos": step_infos,
            }
        )
        if not callback.on_step():
            return False
    return True


__all__ = ["STEP_LOCALS", "emulate_env_steps"]
