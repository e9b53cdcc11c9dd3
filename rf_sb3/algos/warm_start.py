"""Warm start: one model's policy weights copied into another's (``init_from=`` of REINFORCE and
Imitation, and :func:`init_policy_from` for models built by hand)."""

from __future__ import annotations

import re
from collections.abc import Mapping
from pathlib import Path

import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm

#: the one weight a source may lack: the learned alpha of a distance bias (``learn_distance_bias``)
DISTANCE_ALPHA_KEY = "decoders.area.distance_alpha"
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


#: the scale of the new layers' norm weights when a deeper encoder starts from a shallower one
DEEPEN_SCALE = 1e-3

_LAYER_KEY = re.compile(r"^encoder\.layers\.(\d+)\.(.+)$")


def encoder_depth(state: Mapping[str, th.Tensor]) -> int:
    """The number of encoder layers a policy state dict holds (0 if it has none).

    :param state: a policy ``state_dict``
    :return: ``L``
    """
    found = [int(m.group(1)) for k in state if (m := _LAYER_KEY.match(k))]
    return max(found) + 1 if found else 0


def deepen_encoder_state(
    own: Mapping[str, th.Tensor], source: Mapping[str, th.Tensor]
) -> dict[str, th.Tensor] | None:
    """``source``'s policy state grown to ``own``'s deeper encoder (net2net-style), or ``None`` when
    the two differ in anything but the encoder's depth (or ``own``'s norm has no weight to scale).

    The source's weights are copied where they are; its last layer, which had no edge update,
    gets one; the added layers keep ``own``'s initialization. Every norm weight (``γ``) of what is
    new — the last source layer's edge norm and both norms of each added layer — is set to
    :data:`DEEPEN_SCALE` with a zero bias, so each new residual branch ``ReLU(Norm(·))`` starts
    ``1e-3``-small: the deeper model first plans as the source does (up to that perturbation),
    and the new parameters still get gradients (a zero ``γ`` would leave the branch, and its
    gradient, at zero).

    :param own: the deeper model's policy state (the initialization of what is new)
    :param source: a policy state whose encoder has fewer layers and is otherwise the same
    :return: a state dict with exactly ``own``'s keys and shapes, or ``None``
    """
    depth_own, depth_src = encoder_depth(own), encoder_depth(source)
    if not 0 < depth_src < depth_own or set(source) - set(own):
        return None
    last = depth_src - 1
    state: dict[str, th.Tensor] = {}
    for key, value in own.items():
        if key in source:
            if tuple(source[key].shape) != tuple(value.shape):
                return None
            state[key] = source[key].to(device=value.device, dtype=value.dtype)
            continue
        m = _LAYER_KEY.match(key)
        if m is None or int(m.group(1)) < last:
            return None  # a key outside the new layers that the source lacks
        new = value.clone()
        if m.group(2) in ("norm_h.layer.weight", "norm_e.layer.weight"):
            new.fill_(DEEPEN_SCALE)
        elif m.group(2) in ("norm_h.layer.bias", "norm_e.layer.bias"):
            new.zero_()
        state[key] = new
    scaled = {f"encoder.layers.{last}.norm_e.layer.weight"} | {
        f"encoder.layers.{i}.norm_h.layer.weight" for i in range(depth_src, depth_own)
    }
    if not scaled <= set(state):
        return None
    return state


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

    A zip is read as data only (:func:`rf_sb3.models.file_format.read_policy_tensors`): its
    ``policy.pth`` with ``torch.load(..., weights_only=True)``, never its pickled ``data``, so a
    checkpoint needs no ``trusted=`` here (nothing from it can run); a weights-only zip is checked
    whole (a malformed one, e.g. with a ``:serialized:`` entry, is refused).

    Everything is checked before anything is copied: a source that does not fit leaves ``model``
    as it was. One difference is accepted, explicitly: a source whose encoder sees only the center
    distance (``edge_features="center"``) starts a model with more edge features (``"corners"``):
    ``encoder.edge_embed.weight`` ``(d, 1)`` becomes column 0 of the model's ``(d, 1 + K²)``, the
    new columns zero, everything else copied, so the model then plans as the source does (to float
    rounding). A second one: a source whose encoder has fewer layers (``n_layers``) starts a
    deeper model, its layers copied and the new ones starting near identity
    (:func:`deepen_encoder_state`), so the model first plans as the source does. A third: a model
    with a learned distance bias (``learn_distance_bias``) started from one without keeps its
    initial ``α`` (the only weight the source lacks). Any other shape difference, and the reverse
    directions, is an error.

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
        from rf_sb3.models.file_format import ModelFileError, read_policy_tensors

        try:
            state = read_policy_tensors(path)
        except ModelFileError as exc:
            if "has no 'policy.pth' member" in str(exc):
                raise ValueError(f"{what}: {path} holds no policy weights") from exc
            raise ValueError(f"{what}: {path} is not a readable SB3 model zip ({exc})") from exc
        state = {k: v.to(model.device) for k, v in state.items()}
        name = str(path)
    own = model.policy.state_dict()
    depth_src, depth_own = encoder_depth(state), encoder_depth(own)
    if 0 < depth_src < depth_own:
        deepened = deepen_encoder_state(own, state)
        if deepened is None:
            raise ValueError(
                f"{what}: the policy of {name} has a {depth_src}-layer encoder and this "
                f"model's has {depth_own}, and they differ in more than the depth (or this "
                "model's norm has no weight to start the new layers small): same policy_kwargs "
                "but n_layers needed"
            )
        state = deepened
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    shapes = sorted(k for k in set(own) & set(state) if tuple(own[k].shape) != tuple(state[k].shape))
    kept = {}
    if missing == [DISTANCE_ALPHA_KEY]:  # a learned distance bias starts at its given alpha
        kept = {DISTANCE_ALPHA_KEY: own[DISTANCE_ALPHA_KEY]}
        missing = []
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
    model.policy.load_state_dict({**state, **kept})
    baseline = getattr(model, "baseline", None)
    if baseline is not None:
        baseline.setup(model)


__all__ = [
    "DEEPEN_SCALE",
    "EDGE_EMBED_KEY",
    "deepen_encoder_state",
    "encoder_depth",
    "init_policy_from",
    "widen_edge_embed",
]
