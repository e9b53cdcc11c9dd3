"""Warm start: one model's policy weights copied into another's (``init_from=`` of REINFORCE and
Imitation, and :func:`init_policy_from` for models built by hand)."""

from __future__ import annotations

from pathlib import Path

import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.save_util import load_from_zip_file

#: the one weight whose shape may differ: the edge embedding of an encoder with more edge features
EDGE_EMBED_KEY = "encoder.edge_embed.weight"


def widen_edge_embed(own: th.Tensor, source: th.Tensor) -> th.Tensor | None:
    """``source``'s edge embedding ``(d, 1)`` (center distance only) widened to ``own``'s
    ``(d, F)``: column 0 copied, the new feature columns zero, so the wider encoder computes what
    the source computes; ``None`` when the shapes are not that case.

    :param own: the wider embedding's weight ``(d, F)`` (only its shape, dtype and device are used)
    :param source: the center-distance embedding's weight ``(d, 1)``
    :return: ``(d, F)``, or ``None``
    """
    if own.dim() != 2 or source.dim() != 2 or source.shape != (own.shape[0], 1) or own.shape[1] <= 1:
        return None
    wide = th.zeros_like(own)
    wide[:, :1] = source.to(device=own.device, dtype=own.dtype)
    return wide


def init_policy_from(
    model: BaseAlgorithm, source: BaseAlgorithm | str | Path, what: str = "warm start"
) -> None:
    """Copy the policy weights of ``source`` (a model, or a saved model's zip: an Imitation or
    REINFORCE checkpoint, a MaskablePPO zip or a weights-only shipped model) into ``model``'s
    policy, keeping ``model``'s optimizer. A REINFORCE model's baseline is set up again around
    them, so a rollout baseline's frozen copy starts from the copied weights too::

        bc = Imitation("RouteFormerPolicy", env).learn(...)
        rl = REINFORCE("RouteFormerPolicy", env, policy_kwargs=same_kwargs)
        init_policy_from(rl, bc)          # or init_policy_from(rl, "imitation.zip"), or init_from=
        rl.learn(...)

    Everything is checked before anything is copied: a source that does not fit leaves ``model``
    as it was. One difference is accepted, explicitly: a source whose encoder sees only the center
    distance (``edge_features="center"``) starts a model with more edge features (``"corners"``):
    ``encoder.edge_embed.weight`` ``(d, 1)`` becomes column 0 of the model's ``(d, 1 + K²)``, the
    new columns zero, everything else copied, so the model then plans as the source does (to float
    rounding). Any other shape difference, and the reverse direction, is an error.

    :param model: the model to start (its policy must have the same architecture)
    :param source: the model or zip whose policy weights are copied
    :param what: how errors name the operation (``"init_from"`` for the keyword)
    :raises ValueError: naming the source when it is missing, unreadable, holds no policy weights,
        or its policy does not fit ``model``'s
    """
    if isinstance(source, BaseAlgorithm):
        state = source.policy.state_dict()
        name = type(source).__name__
    else:
        path = Path(source)
        if not path.is_file():
            raise ValueError(f"{what}: model file {path} does not exist")
        try:
            _, params, _ = load_from_zip_file(path, device=model.device, load_data=False)
        except Exception as exc:
            raise ValueError(f"{what}: {path} is not a readable SB3 model zip ({exc})") from exc
        if not params or "policy" not in params:
            raise ValueError(f"{what}: {path} holds no policy weights")
        state, name = params["policy"], str(path)
    own = model.policy.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    shapes = sorted(k for k in set(own) & set(state) if tuple(own[k].shape) != tuple(state[k].shape))
    widened = None
    if shapes == [EDGE_EMBED_KEY]:
        widened = widen_edge_embed(own[EDGE_EMBED_KEY], state[EDGE_EMBED_KEY])
        if widened is not None:
            shapes = []
        else:
            shapes = [
                f"{EDGE_EMBED_KEY} {tuple(state[EDGE_EMBED_KEY].shape)} -> {tuple(own[EDGE_EMBED_KEY].shape)} "
                "(only a (d, 1) center-distance embedding can start a wider one)"
            ]
    if missing or unexpected or shapes:
        raise ValueError(
            f"{what}: the policy of {name} does not fit this model's policy (same policy_kwargs "
            f"and max_areas needed): missing {missing[:3]}, unexpected {unexpected[:3]}, "
            f"other shapes {shapes[:3]}"
        )
    if widened is not None:
        state = {**state, EDGE_EMBED_KEY: widened}
    model.policy.load_state_dict(state)
    baseline = getattr(model, "baseline", None)
    if baseline is not None:
        baseline.setup(model)


__all__ = ["EDGE_EMBED_KEY", "init_policy_from", "widen_edge_embed"]
