"""Result cache: one JSON file per (dataset, method, options, cost model), written atomically."""

from __future__ import annotations

import hashlib
import json
import os
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np

import envs
from envs import Mission
from rf_sb3.benchmarking.methods import Method, MethodResult
from rf_sb3.io.atomic import write_text_atomic

CACHE_VERSION = 1


def dataset_fingerprint(missions: Sequence[Mission]) -> str:
    """SHA-256 of the missions' corners and sweep widths (order matters)."""
    h = hashlib.sha256()
    for m in missions:
        h.update(np.ascontiguousarray(m.corners, dtype=np.float64).tobytes())
        h.update(np.float64(m.sweep_width).tobytes())
        h.update(np.int64(m.n_areas).tobytes())
    return h.hexdigest()


def cache_key(fingerprint: str, method: Method, cost_model: str) -> str:
    """Key of a method's results on a dataset."""
    desc = {
        "cache_version": CACHE_VERSION,
        "dataset": fingerprint,
        "method": method.name,
        "options": method.options(),
        "method_version": method.version(),
        "cost_model": cost_model,
    }
    return hashlib.sha256(json.dumps(desc, sort_keys=True, default=str).encode()).hexdigest()


class ResultCache:
    """Stores per-instance plans, times and optimality flags of a method on a dataset.

    On load every plan's cost is recomputed from the geometry, so a stale or edited file cannot
    smuggle in a wrong cost (a mismatch discards the entry).

    :param directory: where the JSON files live (created on first write)
    """

    def __init__(self, directory: str | os.PathLike) -> None:
        self.directory = Path(directory)

    def _path(self, key: str, label: str) -> Path:
        safe = re.sub(r"[^A-Za-z0-9_.=-]+", "_", label)[:60]
        return self.directory / f"{safe}-{key[:20]}.json"

    def load(
        self, key: str, label: str, missions: Sequence[Mission], cost_model: str
    ) -> list[MethodResult] | None:
        """Cached results, or ``None`` if absent or inconsistent with the missions."""
        path = self._path(key, label)
        if not path.exists():
            return None
        try:
            data = json.loads(path.read_text())
            rows = data["results"]
            if data.get("key") != key or len(rows) != len(missions):
                return None
            out = []
            for m, r in zip(missions, rows):
                plan = envs.make_plan(
                    m, np.array(r["order"]), np.array(r["corners"]), np.array(r["patterns"]), cost_model
                )
                if abs(plan.cost - float(r["cost"])) > 1e-9 * max(1.0, plan.cost):
                    return None
                lb = r.get("lower_bound")
                out.append(
                    MethodResult(
                        plan, float(r["time_s"]), bool(r["optimal"]), None if lb is None else float(lb)
                    )
                )
            return out
        except (OSError, ValueError, KeyError, TypeError):
            return None

    def save(self, key: str, label: str, method: Method, results: Sequence[MethodResult]) -> Path:
        """Write results atomically (temp file, then rename)."""
        self.directory.mkdir(parents=True, exist_ok=True)
        path = self._path(key, label)
        rows = [
            {
                "order": r.plan.order.tolist(),
                "corners": r.plan.corners.tolist(),
                "patterns": r.plan.patterns.tolist(),
                "cost": r.plan.cost,
                "time_s": r.time_s,
                "optimal": r.optimal,
                "lower_bound": r.lower_bound,
            }
            for r in results
        ]
        payload = {
            "key": key,
            "method": method.name,
            "label": label,
            "options": method.options(),
            "results": rows,
        }
        write_text_atomic(path, json.dumps(payload, default=str))
        return path
