"""Memory bound of the learned planner: an estimate per request, and a clear error above a limit.

The RouteFormer encoder's edge embeddings are ``(B, N, E, d)`` float32 tensors (``E = N`` for the
dense graph, ``E = knn + 1`` for the k-NN graph), so the dense encoder is ``O(N² · d)`` per mission;
without gradients it encodes the batch in chunks of ``max(1, chunk_elems // (N · E · d))``
missions (``GatedGCNEncoder.chunk_elems``). The decoders and the rollout state are ``O(B · N · d)``.
Estimate, in bytes::

    BASE + ENCODER_EDGE_TENSORS · 4 · min(B, chunk) · N · E · d + DECODER_BYTES_PER_AREA · B · N

with the constants fitted (rounded up) to the peak resident-set rise of a random-initialised
``RouteFormerPolicy`` (d = 128, 3 layers) decoding greedily in a fresh process
(``benchmarks/planner_memory.py``; table in ``docs/results.md``, *Planner memory*). At N = 200 with the dense encoder the estimate is about 97 MiB for one mission and
152 MiB for the 8 symmetries of one mission. The default limit is 4 GiB per planner call; set the
environment variable ``RF_SB3_PLANNER_MEMORY_MB`` (MiB) to change it.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

#: fixed cost of a first rollout (torch workspaces, observation tensors), bytes
BASE = 16 * 2**20
#: live ``(N, E, d)`` float32 edge tensors at the peak of one encoder layer (fitted)
ENCODER_EDGE_TENSORS = 3.75
#: decoder + rollout state per mission and area, bytes (fitted)
DECODER_BYTES_PER_AREA = 40 * 2**10
#: default limit per planner call, MiB (``RF_SB3_PLANNER_MEMORY_MB`` overrides it)
DEFAULT_LIMIT_MB = 4096
#: the encoder's default chunk size in floats (``GatedGCNEncoder.chunk_elems``)
CHUNK_ELEMS = 1 << 21


class PlannerMemoryError(ValueError):
    """A planning request whose estimated memory exceeds the limit."""


def planner_memory_bytes(
    n_areas: int,
    batch: int = 1,
    embed_dim: int = 128,
    knn: int | None = None,
    chunk_elems: int = CHUNK_ELEMS,
    n_edge_features: int = 1,
) -> int:
    """Estimated peak memory of one batched greedy or sampled rollout (see the module docstring).

    :param n_areas: ``N``, areas per mission (the model's padded size)
    :param batch: ``B``, missions decoded together (symmetries and samples count)
    :param embed_dim: the encoder's ``d``
    :param knn: the encoder's k-NN graph size (``None``: dense)
    :param chunk_elems: the encoder's chunk size in floats
    :param n_edge_features: ``F``, the encoder's edge features per edge (1: the center distance, which
        the fit includes; ``edge_features="corners"``: 17, a ``(B, N, E, F)`` tensor beside the edges')
    :return: bytes
    """
    edges = n_areas if knn is None else min(knn + 1, n_areas)
    per_mission = n_areas * edges * embed_dim
    chunk = max(1, chunk_elems // max(1, per_mission))
    per_edge = ENCODER_EDGE_TENSORS * embed_dim + max(0, n_edge_features - 1)  # floats
    encoder = 4 * min(batch, chunk) * n_areas * edges * per_edge
    return int(BASE + encoder + DECODER_BYTES_PER_AREA * batch * n_areas)


def memory_limit_bytes() -> int:
    """The limit per planner call: ``RF_SB3_PLANNER_MEMORY_MB`` MiB, else :data:`DEFAULT_LIMIT_MB`.

    :raises ValueError: if the variable is not a positive number
    """
    raw = os.environ.get("RF_SB3_PLANNER_MEMORY_MB")
    if raw is None:
        return DEFAULT_LIMIT_MB * 2**20
    try:
        mb = float(raw)
    except ValueError:
        mb = -1.0
    if not mb > 0:
        raise ValueError(f"RF_SB3_PLANNER_MEMORY_MB must be a positive number of MiB, got {raw!r}")
    return int(mb * 2**20)


def check_planner_memory(model: object, n_areas: Sequence[int], limit_bytes: int | None = None) -> int:
    """Raise :class:`PlannerMemoryError` if decoding these missions together would exceed the limit.

    :param model: the SB3 model (its ``policy.encoder`` gives ``d`` and ``knn``; defaults otherwise)
    :param n_areas: the size the model sees for every rollout of the request (padded size)
    :param limit_bytes: the limit (default :func:`memory_limit_bytes`)
    :return: the estimate in bytes
    """
    encoder = getattr(getattr(model, "policy", None), "encoder", None)
    embed_dim = int(getattr(encoder, "embed_dim", 128))
    knn = getattr(encoder, "knn", None)
    chunk = int(getattr(encoder, "chunk_elems", CHUNK_ELEMS))
    embed = getattr(encoder, "edge_embed", None)
    features = int(embed.in_features) if embed is not None else 1
    n = max(n_areas) if len(n_areas) else 0
    need = planner_memory_bytes(n, len(n_areas), embed_dim, knn, chunk, features) if n else 0
    limit = memory_limit_bytes() if limit_bytes is None else int(limit_bytes)
    if need > limit:
        graph = "dense" if knn is None else f"knn={knn}"
        raise PlannerMemoryError(
            f"planning {len(n_areas)} rollout(s) of {n} areas with the {graph} encoder (d={embed_dim}) needs "
            f"about {need / 2**20:.0f} MiB, above the limit of {limit / 2**20:.0f} MiB "
            "(RF_SB3_PLANNER_MEMORY_MB); plan fewer missions or symmetries at once, use a k-NN encoder, "
            "or a solver (method='local_search')"
        )
    return need
