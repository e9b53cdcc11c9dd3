"""``Mission``: a validated set of convex search areas in the unit square, and its file formats."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from envs.geometry import check_counts, pad_polygons, polygon_centers, signed_areas, turn_cross

_AREA_EPS = 1e-10
_OVERLAP_TOL = 1e-9
FILE_FORMAT_VERSION = 1


def canonical_corner_order(polygon: np.ndarray) -> np.ndarray:
    """Reorder a convex polygon counter-clockwise with corner 0 the bottom-left-most.

    :param polygon: ``(K, 2)`` corners in either orientation
    :return: ``(K, 2)`` the same corners, counter-clockwise, starting at the smallest y (then x)
    """
    polygon = np.asarray(polygon, dtype=np.float64)
    if signed_areas(polygon) < 0:
        polygon = polygon[::-1]
    first = np.lexsort((polygon[:, 0], polygon[:, 1]))[0]
    return np.roll(polygon, -first, axis=0)


def _projections(poly: np.ndarray, axes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    proj = np.einsum("pkd,pad->pak", poly, axes)  # (pairs, axes, K)
    return proj.min(axis=-1), proj.max(axis=-1)


def overlapping_pairs(corners: np.ndarray) -> list[tuple[int, int]]:
    """Pairs of convex polygons whose interiors intersect (separating-axis test).

    Touching polygons (shared edge or corner) do not overlap. Padded polygons (slots repeating the
    last corner, :func:`envs.geometry.pad_polygons`) work as they are: a zero-length edge tests
    the axis of the polygon's first edge again.

    :param corners: ``(n, K, 2)``
    :return: sorted list of ``(i, j)`` with ``i < j``
    """
    n = corners.shape[0]
    lo = corners.min(axis=1)
    hi = corners.max(axis=1)
    ii, jj = np.triu_indices(n, k=1)
    box = np.all((lo[ii] < hi[jj] - _OVERLAP_TOL) & (lo[jj] < hi[ii] - _OVERLAP_TOL), axis=1)
    ii, jj = ii[box], jj[box]
    if ii.size == 0:
        return []
    edges_i = np.roll(corners[ii], -1, axis=1) - corners[ii]
    edges_j = np.roll(corners[jj], -1, axis=1) - corners[jj]
    normals = np.concatenate([edges_i, edges_j], axis=1)[..., ::-1] * np.array([1.0, -1.0])
    norms = np.linalg.norm(normals, axis=-1, keepdims=True)
    if np.any(norms == 0.0):  # padded corners: a zero normal would "separate" anything
        k = corners.shape[1]
        firsts = np.concatenate(
            [np.repeat(normals[:, :1], k, axis=1), np.repeat(normals[:, k : k + 1], k, axis=1)], axis=1
        )
        zero = norms == 0.0
        normals = np.where(zero, firsts, normals)
        norms = np.where(zero, np.linalg.norm(firsts, axis=-1, keepdims=True), norms)
    normals /= np.maximum(norms, 1e-300)
    min_i, max_i = _projections(corners[ii], normals)
    min_j, max_j = _projections(corners[jj], normals)
    separated = np.any((max_i <= min_j + _OVERLAP_TOL) | (max_j <= min_i + _OVERLAP_TOL), axis=1)
    return [(int(a), int(b)) for a, b in zip(ii[~separated], jj[~separated])]


class Mission:
    """A coverage mission: ``n`` convex search areas inside the unit square.

    Areas are validated on construction: finite coordinates in ``[0, 1]``, strictly convex
    counter-clockwise polygons with non-zero area, corner 0 the bottom-left-most (smallest y, then
    smallest x; :meth:`from_polygons` puts any convex polygons into that order), and no two areas
    overlapping (touching is allowed). Any violation raises ``ValueError`` naming the area.

    Areas may have different numbers of corners ``K_i`` (3 or more): ``corners`` is padded to
    ``K = max K_i``, area ``i``'s slots ``K_i .. K-1`` repeating its last corner, and
    ``corner_counts`` holds every ``K_i`` (:meth:`from_polygons` does both). A padded slot is not a
    corner: :attr:`corner_mask` is ``False`` there, and it is never a mode of the area (the cost
    tensor, the env's masks and every solver exclude it; :mod:`envs.geometry`).

    :param corners: ``(n, K, 2)`` corner coordinates (padded as above)
    :param sweep_width: sensor footprint ``w`` of the coverage patterns (unit-square units)
    :param validate: skip the checks for arrays a generator has already made valid
    :param corner_counts: ``(n,)`` corners of each area ``K_i``, or ``None`` (every area has ``K``)
    """

    def __init__(
        self,
        corners: np.ndarray,
        sweep_width: float = 0.01,
        validate: bool = True,
        corner_counts: np.ndarray | Sequence[int] | None = None,
    ) -> None:
        corners = np.array(corners, dtype=np.float64, copy=True)
        if validate:
            self._check(corners, sweep_width, corner_counts)
        counts = None
        if corner_counts is not None:
            counts = check_counts(corner_counts, corners.shape[:1], corners.shape[1])
        corners.setflags(write=False)
        centers = polygon_centers(corners, counts)
        centers.setflags(write=False)
        self._set(corners, centers, sweep_width, counts)

    def _set(
        self, corners: np.ndarray, centers: np.ndarray, sweep_width: float, counts: np.ndarray | None = None
    ) -> None:
        self._corners = corners
        self.sweep_width = float(sweep_width)
        self._centers = centers
        if counts is not None:
            counts = np.array(counts, dtype=np.int64)
            counts.setflags(write=False)
        self._counts = counts

    @classmethod
    def _trusted(
        cls, corners: np.ndarray, centers: np.ndarray, sweep_width: float, counts: np.ndarray | None = None
    ) -> Mission:
        """A mission on arrays that are already valid, read-only and its own (no copy, no check).

        For code of this package that made the arrays itself (the env's finished episodes): the
        caller guarantees what :meth:`__init__` would check, and that ``centers`` are
        :func:`~envs.geometry.polygon_centers` of ``corners`` bit for bit.

        :param corners: ``(n, K, 2)`` read-only corners
        :param centers: ``(n, 2)`` read-only centers
        :param sweep_width: sensor footprint ``w`` (a Python float)
        :param counts: ``(n,)`` read-only int64 corners of each area, ``None`` when all have ``K``
        """
        mission = cls.__new__(cls)
        mission._corners = corners  # the attributes of _set, written here: one call per episode less
        mission.sweep_width = sweep_width
        mission._centers = centers
        mission._counts = counts
        return mission

    # ------------------------------------------------------------------ validation
    @staticmethod
    def _check(corners: np.ndarray, sweep_width: float, corner_counts: object = None) -> None:
        if not (isinstance(sweep_width, (int, float, np.floating)) and np.isfinite(sweep_width)):
            raise ValueError(f"sweep_width must be a finite number, got {sweep_width!r}")
        if sweep_width <= 0:
            raise ValueError(f"sweep_width must be positive, got {sweep_width}")
        if corners.ndim != 3 or corners.shape[-1] != 2:
            raise ValueError(f"corners must have shape (n, K, 2), got {corners.shape}")
        n, k, _ = corners.shape
        if n < 1:
            raise ValueError("a mission needs at least one area, got 0")
        if k < 3:
            raise ValueError(f"areas need at least 3 corners, got K={k}")
        if corner_counts is None:
            counts = np.full(n, k, dtype=np.int64)
        else:
            arr = np.asarray(corner_counts)
            if arr.shape != (n,):
                raise ValueError(f"corner_counts must have shape ({n},), got {arr.shape}")
            if arr.size and not np.issubdtype(arr.dtype, np.integer):
                raise ValueError(f"corner_counts must hold integers, got dtype {arr.dtype}")
            counts = arr.astype(np.int64)
        for i in range(n):
            if not 3 <= counts[i] <= k:
                raise ValueError(f"area {i}: corner count {counts[i]} out of range [3, K={k}]")
            if not np.all(np.isfinite(corners[i])):
                raise ValueError(f"area {i}: corner coordinates must be finite, got {corners[i].tolist()}")
            poly = corners[i, : counts[i]]
            if np.any(corners[i, counts[i] :] != poly[-1]):
                raise ValueError(
                    f"area {i}: padded corner slots {int(counts[i])}..{k - 1} must repeat its last corner; "
                    "use Mission.from_polygons to pad"
                )
            if not np.all(np.isfinite(poly)):
                raise ValueError(f"area {i}: corner coordinates must be finite, got {poly.tolist()}")
            if np.any(poly < 0.0) or np.any(poly > 1.0):
                raise ValueError(f"area {i}: corners must lie inside the unit square [0, 1]^2")
            area = signed_areas(poly)
            if abs(area) <= _AREA_EPS:
                raise ValueError(f"area {i}: polygon has zero area (degenerate)")
            if area < 0:
                raise ValueError(f"area {i}: corners must be counter-clockwise (they are clockwise)")
            if np.any(turn_cross(poly) <= _AREA_EPS):
                raise ValueError(f"area {i}: polygon is not strictly convex")
            first = np.lexsort((poly[:, 0], poly[:, 1]))[0]
            if first != 0:
                raise ValueError(
                    f"area {i}: corner 0 must be the bottom-left-most corner (it is corner {first}); "
                    "use Mission.from_polygons to reorder"
                )
        pairs = overlapping_pairs(corners)
        if pairs:
            a, b = pairs[0]
            raise ValueError(f"area {a} overlaps area {b} ({len(pairs)} overlapping pair(s) in total)")

    @classmethod
    def from_polygons(cls, polygons: Sequence[np.ndarray], sweep_width: float = 0.01) -> Mission:
        """Build a mission from convex polygons in any orientation and starting corner.

        Polygons may have different numbers of corners (each at least 3): the corners are padded
        to the largest count (the class docstring).

        :param polygons: ``n`` arrays of shape ``(K_i, 2)``
        :param sweep_width: sensor footprint ``w``
        :raises ValueError: naming the polygon with a wrong shape, and as :class:`Mission` does
        """
        polys = [np.asarray(p, dtype=np.float64) for p in polygons]
        if not polys:
            raise ValueError("a mission needs at least one area, got 0")
        for i, p in enumerate(polys):
            if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 3:
                raise ValueError(f"polygon {i}: needs shape (K, 2) with K >= 3 corners, got {p.shape}")
        ordered = [canonical_corner_order(p) for p in polys]
        if len({p.shape for p in polys}) == 1:
            return cls(np.stack(ordered), sweep_width=sweep_width)
        corners, counts = pad_polygons(ordered)
        return cls(corners, sweep_width=sweep_width, corner_counts=counts)

    # ------------------------------------------------------------------ properties
    @property
    def corners(self) -> np.ndarray:
        """``(n, K, 2)`` corner coordinates (read-only)."""
        return self._corners

    @property
    def centers(self) -> np.ndarray:
        """``(n, 2)`` area centers, the mean of each area's corners (read-only)."""
        return self._centers

    @property
    def n_areas(self) -> int:
        return self._corners.shape[0]

    @property
    def n_corners(self) -> int:
        """``K``: corner slots per area, the largest area's corner count (:attr:`corner_counts`)."""
        return self._corners.shape[1]

    @property
    def padded(self) -> bool:
        """Whether some area has fewer than :attr:`n_corners` corners (padded slots exist)."""
        return self._counts is not None

    @property
    def corner_counts(self) -> np.ndarray:
        """``(n,)`` int64 number of corners ``K_i`` of each area (a fresh array)."""
        if self._counts is None:
            return np.full(self.n_areas, self.n_corners, dtype=np.int64)
        return self._counts.copy()

    @property
    def corner_mask(self) -> np.ndarray:
        """``(n, K)`` bool: ``True`` at each area's real corners, ``False`` at its padded slots."""
        return np.arange(self.n_corners)[None, :] < self.corner_counts[:, None]

    def polygon(self, i: int) -> np.ndarray:
        """Area ``i``'s real corners, ``(K_i, 2)`` (read-only view), counter-clockwise from corner 0."""
        k = self.n_corners if self._counts is None else int(self._counts[i])
        return self._corners[i, :k]

    def polygons(self) -> list[np.ndarray]:
        """Every area's real corners: ``n`` arrays of shape ``(K_i, 2)``."""
        return [self.polygon(i) for i in range(self.n_areas)]

    def with_corners(self, k: int) -> Mission:
        """The same mission padded to ``k >= K`` corner slots per area (for an env or policy of ``K = k``).

        :param k: corner slots wanted; at least :attr:`n_corners`
        :raises ValueError: when ``k`` is smaller than the largest area's corner count
        """
        k = int(k)
        if k < self.n_corners:
            raise ValueError(f"cannot pad {self.n_corners}-corner areas to {k} corners")
        if k == self.n_corners:
            return self
        counts = self.corner_counts
        corners = np.concatenate(
            [
                self._corners,
                np.repeat(self._corners[np.arange(self.n_areas), counts - 1][:, None], k - self.n_corners, 1),
            ],
            axis=1,
        )
        corners.setflags(write=False)
        counts.setflags(write=False)
        return Mission._trusted(corners, self._centers, self.sweep_width, counts)

    def __len__(self) -> int:
        return self.n_areas

    def __repr__(self) -> str:
        counts = "" if self._counts is None else f", corner_counts={self._counts.tolist()}"
        return f"Mission(n_areas={self.n_areas}, n_corners={self.n_corners}{counts}, sweep_width={self.sweep_width})"

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Mission):
            return NotImplemented
        return (
            self.sweep_width == other.sweep_width
            and np.array_equal(self._corners, other._corners)
            and np.array_equal(self.corner_counts, other.corner_counts)
        )

    __hash__ = None  # type: ignore[assignment]

    # ------------------------------------------------------------------ files
    def save(self, path: str | os.PathLike) -> None:
        """Write the mission to one ``.npz`` file (atomically)."""
        save_missions(path, [self])

    @classmethod
    def load(cls, path: str | os.PathLike) -> Mission:
        """Read a mission written by :meth:`save` (or the first mission of a dataset file)."""
        missions = load_missions(path)
        if len(missions) != 1:
            raise ValueError(f"{path}: holds {len(missions)} missions; use envs.load_missions for datasets")
        return missions[0]


def save_missions(path: str | os.PathLike, missions: Sequence[Mission]) -> None:
    """Write missions of any sizes to one ``.npz`` file, atomically (no partial file on error).

    Layout: ``corners`` ``(count, max_n, K, 2)`` zero-padded, ``n_areas`` ``(count,)``,
    ``sweep_width`` ``(count,)``, ``format_version``; when some area has fewer than ``K``
    corners (areas of different shapes, or missions of different ``K``), also ``corner_counts``
    ``(count, max_n)`` (zeros beyond each mission's areas) and the corners padded as
    :class:`Mission` pads them.

    :param path: destination file
    :param missions: the missions (any ``K``)
    """
    missions = list(missions)
    if not missions or not all(isinstance(m, Mission) for m in missions):
        raise ValueError("save_missions needs a non-empty sequence of Mission objects")
    k = max(m.n_corners for m in missions)
    missions_k = [m.with_corners(k) for m in missions]
    max_n = max(m.n_areas for m in missions)
    corners = np.zeros((len(missions), max_n, k, 2))
    counts = np.zeros((len(missions), max_n), dtype=np.int64)
    for b, m in enumerate(missions_k):
        corners[b, : m.n_areas] = m.corners
        counts[b, : m.n_areas] = m.corner_counts
    extra = {"corner_counts": counts} if any(m.padded for m in missions_k) else {}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp.npz")
    os.close(fd)
    umask = os.umask(0o022)  # mkstemp makes 0o600; give the file the mode open() would
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    try:
        np.savez_compressed(
            tmp,
            corners=corners,
            n_areas=np.array([m.n_areas for m in missions], dtype=np.int64),
            sweep_width=np.array([m.sweep_width for m in missions]),
            format_version=np.array(FILE_FORMAT_VERSION),
            **extra,
        )
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def load_missions(path: str | os.PathLike) -> list[Mission]:
    """Read missions written by :func:`save_missions`; each is validated again.

    :raises ValueError: naming the missing or wrongly shaped field, or the invalid mission
    """
    try:
        data = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path}: not a mission file ({exc})") from exc
    with data:
        for key in ("corners", "n_areas", "sweep_width"):
            if key not in data:
                raise ValueError(f"{path}: missing field {key!r}")
        corners, n_areas, widths = data["corners"], data["n_areas"], data["sweep_width"]
        counts = data["corner_counts"] if "corner_counts" in data else None
    if corners.ndim != 4 or corners.shape[-1] != 2:
        raise ValueError(f"{path}: field 'corners' must have shape (count, n, K, 2), got {corners.shape}")
    count = corners.shape[0]
    if n_areas.shape != (count,) or widths.shape != (count,):
        raise ValueError(
            f"{path}: fields 'n_areas' {n_areas.shape} and 'sweep_width' {widths.shape} must have shape ({count},)"
        )
    if np.any(n_areas < 1) or np.any(n_areas > corners.shape[1]):
        raise ValueError(f"{path}: field 'n_areas' out of range [1, {corners.shape[1]}]")
    if counts is not None and (
        counts.shape != corners.shape[:2] or not np.issubdtype(counts.dtype, np.integer)
    ):
        raise ValueError(
            f"{path}: field 'corner_counts' must be integers of shape {corners.shape[:2]}, "
            f"got {counts.dtype} {counts.shape}"
        )
    out = []
    for b in range(count):
        try:
            mine = None if counts is None else counts[b, : n_areas[b]]
            out.append(Mission(corners[b, : n_areas[b]], sweep_width=float(widths[b]), corner_counts=mine))
        except ValueError as exc:
            raise ValueError(f"{path}: mission {b}: {exc}") from exc
    return out
