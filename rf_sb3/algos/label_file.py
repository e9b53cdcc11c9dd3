"""Imitation label files: :class:`LabelBatch` (missions and expert plans as arrays) and the
``.npz`` format written by :func:`save_labels` and read back, checked, by :func:`load_labels`."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from envs import Mission
from envs.geometry import N_PATTERNS

#: keys of a label file
LABEL_KEYS: tuple[str, ...] = ("corners", "order", "entry", "patterns", "costs", "sweep_width", "cost_model")


@dataclass(frozen=True)
class LabelBatch:
    """``B`` missions of ``n`` areas with one expert plan each.

    :param corners: ``(B, n, K, 2)`` float64, the areas' corners
    :param order: ``(B, n)`` int64, the expert's visiting order
    :param entry: ``(B, n)`` int64, the entry corner of each visited area, in visiting order
    :param patterns: ``(B, n)`` int64, the pattern of each visited area, in visiting order
    :param costs: ``(B,)`` float64, the expert plans' costs
    """

    corners: np.ndarray
    order: np.ndarray
    entry: np.ndarray
    patterns: np.ndarray
    costs: np.ndarray

    def __len__(self) -> int:
        return int(self.order.shape[0])

    def missions(self, sweep_width: float) -> list[Mission]:
        """The batch's missions."""
        return [Mission(c, sweep_width=sweep_width, validate=False) for c in self.corners]

    def actions(self) -> np.ndarray:
        """``(B, n, 3)`` int64 teacher-forced actions ``(area, corner, pattern)`` per step."""
        return np.stack([self.order, self.entry, self.patterns], axis=-1).astype(np.int64)

    def rotated(self, rng: np.random.Generator) -> LabelBatch:
        """Each plan started at a random one of its ``n`` areas (a closed tour costs the same from
        any start, so the ``n`` rotations are equally good labels).

        :param rng: draws one shift per row
        """
        b, n = self.order.shape
        shift = rng.integers(0, n, size=b)
        idx = (np.arange(n)[None, :] + shift[:, None]) % n
        take = lambda a: np.take_along_axis(a, idx, axis=1)  # noqa: E731
        return LabelBatch(self.corners, take(self.order), take(self.entry), take(self.patterns), self.costs)

    def transformed(self, rng: np.random.Generator) -> LabelBatch:
        """Each row seen through a random one of the 8 symmetries of the unit square
        (:mod:`rf_sb3.symmetry`): the corners transformed and put back into the mission convention,
        the order unchanged (areas keep their index), each entry corner the transformed image of
        the expert's corner, and the two lawnmowers swapped where the symmetry swaps the axes.

        For axis-aligned rectangles (the paper regime) the transformed plan flies the mirrored path
        and costs what the expert's plan costs, so it is an equally good label of the transformed
        mission; ``costs`` is kept as it is (for general quadrilaterals it can differ slightly).

        :param rng: draws one symmetry per row
        """
        from rf_sb3.symmetry import TRANSFORMS, apply, canonical_corners, mirrored_patterns

        names = list(TRANSFORMS)
        pick = rng.integers(0, len(names), size=len(self))
        corners, entry, patterns = self.corners.copy(), self.entry.copy(), self.patterns.copy()
        for k, name in enumerate(names):
            rows = np.flatnonzero(pick == k)
            if name == "identity" or rows.size == 0:
                continue
            moved = apply(name, self.corners[rows])  # (r, n, K, 2)
            chosen = np.take_along_axis(
                np.take_along_axis(moved, self.order[rows][:, :, None, None], axis=1),
                self.entry[rows][:, :, None, None],
                axis=2,
            )[:, :, 0]  # (r, n, 2): the expert's entry points, transformed
            new = canonical_corners(moved.reshape(-1, *moved.shape[2:])).reshape(moved.shape)
            visited = np.take_along_axis(new, self.order[rows][:, :, None, None], axis=1)  # (r, n, K, 2)
            entry[rows] = np.linalg.norm(visited - chosen[:, :, None, :], axis=-1).argmin(axis=-1)
            corners[rows] = new
            patterns[rows] = mirrored_patterns(name, patterns[rows])
        return LabelBatch(corners, self.order.copy(), entry, patterns, self.costs)

    def select(self, rows: np.ndarray) -> LabelBatch:
        """The rows ``rows`` of the batch."""
        return LabelBatch(
            self.corners[rows], self.order[rows], self.entry[rows], self.patterns[rows], self.costs[rows]
        )

    @staticmethod
    def concat(batches: list[LabelBatch]) -> LabelBatch:
        """One batch of all rows of ``batches`` (same mission size)."""
        return LabelBatch(
            *(np.concatenate([getattr(b, f) for b in batches]) for f in LabelBatch.__dataclass_fields__)
        )


# --------------------------------------------------------------------------- label files
def save_labels(path: str | Path, labels: LabelBatch, sweep_width: float, cost_model: str) -> None:
    """Write a label file (``.npz``; written atomically, so a failure leaves no file).

    :param path: destination (``.npz``)
    :param labels: the missions and expert plans
    :param sweep_width: the missions' sweep width
    :param cost_model: the cost model the plans were solved for
    """
    from rf_sb3.io.atomic import atomic_path

    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez(
            f,
            corners=labels.corners,
            order=labels.order,
            entry=labels.entry,
            patterns=labels.patterns,
            costs=labels.costs,
            sweep_width=np.float64(sweep_width),
            cost_model=np.str_(cost_model),
        )


def load_labels(path: str | Path) -> tuple[LabelBatch, float, str]:
    """Read and check a label file.

    :return: ``(labels, sweep_width, cost_model)``
    :raises ValueError: naming the file and the missing or bad field (and the row of a bad plan)
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"label file {path} does not exist")
    try:
        with np.load(path, allow_pickle=False) as data:
            if not hasattr(data, "files"):
                raise ValueError("it holds one array, not named fields")
            arrays = {k: data[k] for k in LABEL_KEYS if k in data.files}
    except Exception as exc:  # not a zip, truncated, pickled objects, ...
        raise ValueError(f"label file {path} is not a readable .npz label file: {exc}") from exc
    missing = [k for k in LABEL_KEYS if k not in arrays]
    if missing:
        raise ValueError(
            f"label file {path}: missing field(s) {missing}; a label file has {list(LABEL_KEYS)}"
        )
    corners = arrays["corners"]
    if corners.ndim != 4 or corners.shape[-1] != 2 or corners.shape[0] < 1 or corners.shape[1] < 1:
        raise ValueError(
            f"label file {path}: field 'corners' must be (M, n, K, 2) with M, n >= 1, got {corners.shape}"
        )
    m, n, k = corners.shape[:3]
    if not np.all(np.isfinite(corners)):
        raise ValueError(f"label file {path}: field 'corners' has non-finite values")
    out = {}
    for name, high in (("order", n), ("entry", k), ("patterns", N_PATTERNS)):
        a = arrays[name]
        if a.shape != (m, n) or not np.issubdtype(a.dtype, np.integer):
            raise ValueError(
                f"label file {path}: field {name!r} must be integer ({m}, {n}), got {a.dtype} {a.shape}"
            )
        bad = np.nonzero(((a < 0) | (a >= high)).any(axis=1))[0]
        if bad.size:
            raise ValueError(
                f"label file {path}: field {name!r} row {int(bad[0])} has values outside [0, {high})"
            )
        out[name] = a.astype(np.int64)
    not_perm = np.nonzero((np.sort(out["order"], axis=1) != np.arange(n)).any(axis=1))[0]
    if not_perm.size:
        raise ValueError(
            f"label file {path}: field 'order' row {int(not_perm[0])} is not a permutation of the {n} areas"
        )
    costs = arrays["costs"]
    if costs.shape != (m,):
        raise ValueError(f"label file {path}: field 'costs' must be ({m},), got {costs.shape}")
    try:
        sweep_width = float(arrays["sweep_width"])
        cost_model = str(arrays["cost_model"])
    except (TypeError, ValueError) as exc:
        raise ValueError(f"label file {path}: fields 'sweep_width' and 'cost_model' must be scalars") from exc
    labels = LabelBatch(
        corners.astype(np.float64), out["order"], out["entry"], out["patterns"], costs.astype(np.float64)
    )
    return labels, sweep_width, cost_model
