"""Shipped RouteFormer models: a registry of names → weights-only zips with their metadata.

``Planner.load()`` loads :data:`DEFAULT_MODEL`, ``Planner.load("dense")`` a named one; the
weights format is in :mod:`rf_sb3.models.weights` (imported lazily: it needs torch).
"""

from __future__ import annotations

from rf_sb3.models.registry import (
    DEFAULT_MODEL,
    DOCUMENTED_MODELS,
    MODELS_DIR,
    ModelInfo,
    ModelNotFoundError,
    info,
    model_path,
    read_info,
    resolve,
    shipped_names,
)

__all__ = [
    "DEFAULT_MODEL",
    "DOCUMENTED_MODELS",
    "MODELS_DIR",
    "ModelInfo",
    "ModelNotFoundError",
    "info",
    "model_path",
    "read_info",
    "resolve",
    "shipped_names",
]
