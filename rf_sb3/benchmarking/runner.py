"""Run methods on a dataset (cached, with a progress bar) and collect per-instance results."""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from envs import Mission
from envs.costs import check_cost_model
from rf_sb3.benchmarking.cache import ResultCache, cache_key, dataset_fingerprint
from rf_sb3.benchmarking.methods import Method, MethodResult


@dataclass
class BenchmarkResult:
    """Per-instance results of several methods on one dataset.

    :param dataset: a name for the dataset (file name)
    :param cost_model: the cost model of all costs
    :param n_instances: number of missions
    :param results: method label → its per-mission results, in dataset order
    """

    dataset: str
    cost_model: str
    n_instances: int
    results: dict[str, list[MethodResult]] = field(default_factory=dict)

    def costs(self) -> dict[str, np.ndarray]:
        """Method label → ``(N,)`` costs."""
        return {k: np.array([r.plan.cost for r in v]) for k, v in self.results.items()}

    def best_known(self) -> np.ndarray:
        """``(N,)`` best cost over all methods per instance."""
        return np.min(np.stack(list(self.costs().values())), axis=0)

    def proven_optimal(self) -> np.ndarray:
        """``(N,)`` whether some method proved its plan optimal on the instance."""
        flags = [np.array([r.optimal for r in v]) for v in self.results.values()]
        return np.any(np.stack(flags), axis=0)


def run_benchmark(
    missions: Sequence[Mission],
    methods: Sequence[Method],
    *,
    cost_model: str = "transit",
    cache_dir: str | os.PathLike | None = None,
    dataset: str = "dataset",
    progress: bool = True,
) -> BenchmarkResult:
    """Run every method on every mission (or take its cached results).

    :param missions: the dataset
    :param methods: the methods (labels must be distinct)
    :param cost_model: ``"transit"``, ``"mission"`` or ``"tsp"``
    :param cache_dir: result-cache directory (``None``: no cache)
    :param dataset: name of the dataset in the tables
    :param progress: show a tqdm progress bar
    :raises ValueError: for no missions, no methods, or duplicate labels
    """
    check_cost_model(cost_model)
    if len(missions) == 0:
        raise ValueError("the benchmark needs at least one mission")
    if len(methods) == 0:
        raise ValueError("the benchmark needs at least one method")
    labels = [m.label for m in methods]
    dup = sorted({x for x in labels if labels.count(x) > 1})
    if dup:
        raise ValueError(f"duplicate method labels {dup}")
    cache = ResultCache(cache_dir) if cache_dir is not None else None
    fp = dataset_fingerprint(missions)
    out = BenchmarkResult(dataset, cost_model, len(missions))
    todo = []
    for method in methods:
        key = cache_key(fp, method, cost_model)
        cached = cache.load(key, method.label, missions, cost_model) if cache else None
        if cached is not None:
            out.results[method.label] = cached
        else:
            todo.append((method, key))
    bar = None
    if progress and todo:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(todo) * len(missions), desc=f"benchmark {dataset}", unit="plan")
    try:
        for method, key in todo:
            if bar is not None:
                bar.set_postfix_str(method.label)
            method.warmup(missions[0], cost_model)
            res = method.solve_batch(missions, cost_model, progress=bar.update if bar is not None else None)
            if len(res) != len(missions):
                raise RuntimeError(
                    f"method {method.label!r} returned {len(res)} results for {len(missions)} missions"
                )
            out.results[method.label] = list(res)
            if cache is not None:
                cache.save(key, method.label, method, res)
    finally:
        if bar is not None:
            bar.close()
    # keep the requested order of methods
    out.results = {m.label: out.results[m.label] for m in methods}
    return out
