"""Cluster decoding: build a large mission's tour from sub-missions of the size a model was trained on.

A model trained at about 20 areas decodes a 200-area mission poorly in one pass (its encoder and
area head see ten times the density they were trained on), but decodes 20-area missions well.
:func:`cluster_orders` builds the whole tour from such sub-missions (a GLOP-like decomposition,
Ye et al. 2024, with the model doing every ordering):

1. split the areas into ``k = ceil(n / cluster_size)`` spatial clusters by k-means on the area
   centers (seeded, deterministic; k-means++ initial centers, a fixed number of Lloyd iterations);
2. order the clusters: a sub-mission of ``k`` small squares at the clusters' centroids, decoded
   by the model as a closed tour (in the 8 symmetries of the square, the shortest centroid tour
   kept);
3. give every cluster an entry area: the one of its areas nearest to the previous cluster's
   areas (center distance);
4. order each cluster as an open path from its entry to the next cluster's entry: the
   sub-mission ``[next entry, entry, the cluster's other areas]`` (scaled into the unit square as
   :func:`rf_sb3.redecode.window_mission` does) decoded with its first two visits forced, as
   :mod:`rf_sb3.redecode` does for windows; the clusters are independent given the entries, so
   all of them (and their symmetric copies) are decoded in one batched call, and each cluster's
   cheapest path (exact inner modes, free end modes: :func:`rf_sb3.redecode.path_costs`) is kept;
5. the tour is the clusters' paths in cluster order.

Missions of at most ``cluster_size`` areas are one cluster: the model decodes them as they are.
The clustering is learning-free (it only groups areas); every visiting order inside and between
clusters is the model's.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from envs import Mission
from rf_sb3.policy_backend import PolicyBackend
from rf_sb3.redecode import decode_with_forced_visits, path_costs, window_mission

#: Lloyd iterations of the k-means clustering
KMEANS_ITERATIONS = 12
#: half-side of the squares that stand for clusters in the cluster-order sub-mission
CLUSTER_SQUARE = 0.01


@dataclass(frozen=True)
class _ClusterPath:
    """One cluster's open path to decode: the sub-mission ``[next entry, entry, the rest]``.

    :param mission: the mission's index in the call
    :param position: the cluster's position in the mission's cluster order
    :param areas: the sub-mission's areas (indices of the mission): the next cluster's entry, this
        cluster's entry, then its other areas
    """

    mission: int
    position: int
    areas: np.ndarray


def kmeans(points: np.ndarray, k: int, seed: int = 0) -> np.ndarray:
    """Cluster labels ``(n,)`` of ``points`` ``(n, 2)`` into ``k`` non-empty clusters (k-means++
    initial centers, :data:`KMEANS_ITERATIONS` Lloyd steps; an emptied cluster takes the farthest point)."""
    n = len(points)
    if not 1 <= k <= n:
        raise ValueError(f"k must be in [1, {n}], got {k}")
    rng = np.random.default_rng(seed)
    centers = [points[rng.integers(n)]]
    d2 = ((points - centers[0]) ** 2).sum(1)
    for _ in range(1, k):
        p = d2 / d2.sum() if d2.sum() > 0 else None
        centers.append(points[rng.choice(n, p=p)])
        d2 = np.minimum(d2, ((points - centers[-1]) ** 2).sum(1))
    c = np.array(centers)
    labels = np.zeros(n, dtype=np.int64)
    for _ in range(KMEANS_ITERATIONS):
        dist = ((points[:, None, :] - c[None, :, :]) ** 2).sum(-1)
        labels = dist.argmin(1)
        for j in range(k):
            members = labels == j
            if not members.any():  # an empty cluster takes the point farthest from its center
                far = int(dist[np.arange(n), labels].argmax())
                labels[far] = j
                members = labels == j
            c[j] = points[members].mean(0)
    return labels


def _cluster_tour(backend: PolicyBackend, centroids: list[np.ndarray]) -> list[np.ndarray]:
    """Each mission's cluster order: the model's closed tour over squares at the centroids."""
    out: list[np.ndarray | None] = [None] * len(centroids)
    subs, rows = [], []
    for b, cen in enumerate(centroids):
        if len(cen) <= 3:  # every cyclic order of 3 or fewer is the same tour up to direction
            out[b] = np.arange(len(cen))
            continue
        h = CLUSTER_SQUARE
        square = np.array([[-h, -h], [h, -h], [h, h], [-h, h]])
        lo, hi = cen.min(0), cen.max(0)
        scale = (1.0 - 4 * h - 0.1) / max(float((hi - lo).max()), 1e-12)
        corners = ((cen - lo) * scale + 0.05 + 2 * h)[:, None, :] + square[None]
        subs.append(Mission(corners, validate=False))
        rows.append(b)
    if subs:
        orders = decode_with_forced_visits(backend, subs, n_forced=0, transforms=8)
        for r, b in enumerate(rows):
            cen = centroids[b]
            cands = orders[r * 8 : (r + 1) * 8]
            lengths = [np.linalg.norm(cen[o] - cen[np.roll(o, -1)], axis=1).sum() for o in cands]
            out[b] = cands[int(np.argmin(lengths))]
    return out  # type: ignore[return-value]


def best_cluster_orders(
    backend: PolicyBackend,
    missions: Sequence[Mission],
    cost_tensors: Sequence[np.ndarray],
    cluster_size: int = 18,
    constructions: int = 1,
    transforms: int = 8,
) -> list[np.ndarray]:
    """The cheapest (exact modes) of ``constructions`` cluster tours of each mission: k-means seeds
    ``0, 1, …``, every second one with clusters a third larger (``cluster_size * 4 // 3``), since
    the tour's structure depends much on where the clusters fall.

    :param constructions: tours built per mission (each one :func:`cluster_orders` call)
    :return: one order ``(n,)`` per mission
    """
    from envs.mode_dp import mode_dp

    if (
        isinstance(constructions, bool)
        or not isinstance(constructions, (int, np.integer))
        or constructions < 1
    ):
        raise ValueError(f"constructions must be a positive integer, got {constructions!r}")
    best: list[tuple[float, np.ndarray]] = []
    for c in range(int(constructions)):
        size = cluster_size if c % 2 == 0 else max(2, cluster_size * 4 // 3)
        orders = cluster_orders(backend, missions, cost_tensors, size, transforms, seed=c)
        for b, (D, order) in enumerate(zip(cost_tensors, orders)):
            cost = mode_dp(D, order)[0]
            if c == 0:
                best.append((cost, order))
            elif cost < best[b][0]:
                best[b] = (cost, order)
        if all(m.n_areas <= size for m in missions):  # one cluster each: every construction is the same
            break
    return [order for _, order in best]


def cluster_orders(
    backend: PolicyBackend,
    missions: Sequence[Mission],
    cost_tensors: Sequence[np.ndarray],
    cluster_size: int = 18,
    transforms: int = 8,
    seed: int = 0,
) -> list[np.ndarray]:
    """Tours of ``missions`` built cluster by cluster (see the module docstring).

    :param backend: a learned planner (:class:`~rf_sb3.policy_backend.PolicyBackend`)
    :param missions: the missions
    :param cost_tensors: each mission's ``(n, M, n, M)`` cost tensor (prices the paths)
    :param cluster_size: areas per cluster on average (``k = ceil(n / cluster_size)``)
    :param transforms: symmetries each cluster is decoded in (1 or 8)
    :param seed: seed of the clustering
    :return: one order ``(n,)`` per mission (``None`` entries never: missions of at most
        ``cluster_size`` areas get the model's greedy tour)
    """
    if isinstance(cluster_size, bool) or not isinstance(cluster_size, (int, np.integer)) or cluster_size < 2:
        raise ValueError(f"cluster_size must be an integer >= 2, got {cluster_size!r}")
    orders: list[np.ndarray | None] = [None] * len(missions)
    small = [b for b, m in enumerate(missions) if m.n_areas <= cluster_size]
    if small:
        for b, d in zip(small, backend.rollout([missions[b] for b in small], deterministic=True)):
            orders[b] = np.asarray(d.order, dtype=np.int64)
    large = [b for b in range(len(missions)) if orders[b] is None]
    groups: dict[int, list[np.ndarray]] = {}
    for b in large:
        m = missions[b]
        k = int(np.ceil(m.n_areas / cluster_size))
        labels = kmeans(m.centers, k, seed=seed)
        groups[b] = [np.flatnonzero(labels == j) for j in range(k)]
    tours = _cluster_tour(
        backend, [np.array([missions[b].centers[g].mean(0) for g in groups[b]]) for b in large]
    )
    jobs: list[_ClusterPath] = []
    paths: dict[tuple[int, int], np.ndarray] = {}
    entries: dict[int, list[int]] = {}
    for b, tour in zip(large, tours):
        m, gs = missions[b], [groups[b][j] for j in tour]
        ent = []
        for i, g in enumerate(gs):
            prev = gs[i - 1]
            d = np.linalg.norm(m.centers[g][:, None, :] - m.centers[prev][None, :, :], axis=-1)
            ent.append(int(g[d.min(1).argmin()]))
        entries[b] = ent
        for i, g in enumerate(gs):
            rest = np.array([a for a in g if a != ent[i]], dtype=np.int64)
            if len(rest) <= 1:  # nothing to order
                paths[(b, i)] = rest
            else:
                jobs.append(_ClusterPath(b, i, np.r_[ent[(i + 1) % len(gs)], ent[i], rest]))
    if jobs:
        decoded = decode_with_forced_visits(
            backend,
            [window_mission(missions[job.mission], job.areas) for job in jobs],
            n_forced=2,
            transforms=transforms,
        )
        for j, job in enumerate(jobs):
            areas = job.areas
            inners = np.stack([areas[decoded[j * transforms + t]] for t in range(transforms)])
            costs = path_costs(cost_tensors[job.mission], areas[1], None, inners, areas[0], None)
            paths[(job.mission, job.position)] = inners[int(np.argmin(costs))]
    for b in large:
        ent = entries[b]
        orders[b] = np.concatenate([np.r_[ent[i], paths[(b, i)]] for i in range(len(ent))]).astype(np.int64)
    return orders  # type: ignore[return-value]


__all__ = ["best_cluster_orders", "cluster_orders", "kmeans"]
