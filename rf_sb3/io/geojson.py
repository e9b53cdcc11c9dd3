"""GeoJSON missions in (the output side is :mod:`rf_sb3.io.geojson_write`).

**Input**: a ``FeatureCollection`` of ``Polygon`` features in longitude/latitude (WGS84, RFC 7946).
Each feature is one search area, in file order (area ``i`` = feature ``i``, less any far feature
left out, below). Only the exterior ring
is used; holes are refused. Rings are cleaned and checked by :mod:`rf_sb3.io.polygons`
(non-convex areas: an error, or their convex hull / bounding box with ``shape="hull"|"box"``; an
area planned through its hull gives a ``UserWarning`` naming it). Areas keep their own number of
corners (triangles, hexagons and rectangles plan together: ``envs.Mission`` pads the corners).
The polygons are projected into a local metric frame and normalized into the unit square by a
:class:`~rf_sb3.io.frame.GeoFrame`; the sweep width is given in metres. Every problem raises
``ValueError`` naming the file, the feature (index, and ``id`` or ``properties.name`` when present)
and what is wrong. Input that can be planned but is probably a mistake gives a
:class:`GeoJSONWarning` naming the feature, or the same ``ValueError`` with ``strict=True``: an
unclosed ring (planned as closed), a feature far outside the others' extent, e.g. with longitude and
latitude swapped (left out: the rest of the mission is planned without it, in a frame fitted to the
rest only, so the stray feature cannot distort or break the others).

The sweep width (sensor footprint between adjacent lanes) is a physical length: the
``sweep_width_m`` argument, else the collection's ``properties.sweep_width_m``, else
:data:`DEFAULT_SWEEP_WIDTH_M` -- never derived from the mission's extent.

**Output**: a ``FeatureCollection`` whose first feature is the whole flight path as a
``LineString`` (with the plan's cost parts in metres), followed by one ``Polygon`` feature per area
(visit number, entry corner and pattern, entry and exit points, coverage length).
"""

from __future__ import annotations

import json
import math
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from envs import Mission
from envs.geometry import pad_polygons
from envs.mission import overlapping_pairs
from rf_sb3.io.frame import GeoFrame
from rf_sb3.io.polygons import SHAPES, clean_polygon, drop_duplicates, is_convex, signed_area

#: sweep width (metres) used when none is given: the lane spacing of a common survey camera, a
#: 1-inch sensor 13.2 mm wide behind an 8.8 mm lens (DJI Phantom 4 RTK / Zenmuse-class), flown at
#: the ``.plan``'s default 50 m: 50 m x 13.2 / 8.8 = 75 m across track, at 60 % side overlap = 30 m
DEFAULT_SWEEP_WIDTH_M = 30.0
_SCALE_WARN = 1e-3
#: refuse sweep widths that need more lanes than this across one area (a unit mistake, or a path
#: too long for an autopilot's mission memory)
MAX_LANES = 5000
#: a feature farther than ``max(FAR_FACTOR * extent of the others, FAR_MIN_KM)`` from the others is
#: suspicious (longitude and latitude swapped, or a feature of another mission)
FAR_FACTOR = 10.0
FAR_MIN_KM = 20.0
#: the largest JSON file read (GeoJSON mission, project plan): bigger ones are refused unread
MAX_JSON_BYTES = 64 * 2**20
#: the most features (areas) of a GeoJSON mission
MAX_FEATURES = 20_000
#: the most positions of one exterior ring, and of all rings together
MAX_RING_POSITIONS = 10_000
MAX_POSITIONS = 2_000_000


class GeoJSONWarning(UserWarning):
    """A GeoJSON mission that can be planned but is probably not what was meant (an error with
    ``strict=True``): an unclosed ring, a feature far outside the others' extent."""


def _suspicious(message: str, strict: bool) -> None:
    if strict:
        raise ValueError(f"{message} (an error with --strict / strict=True)")
    warnings.warn(message, GeoJSONWarning, stacklevel=3)


def _km_offsets(lonlat: np.ndarray, lat0: float) -> np.ndarray:
    """Rough east/north kilometres (equirectangular, good to a few % over a few hundred km)."""
    return np.stack([lonlat[:, 0] * 111.32 * math.cos(math.radians(lat0)), lonlat[:, 1] * 110.57], axis=1)


def far_features(rings: list[np.ndarray]) -> list[tuple[int, float, float]]:
    """Features far outside the extent of the others: ``(index, gap km, others' extent km)``.

    With two features, only the second one is reported (either could be the stray one).

    :param rings: each feature's exterior ring, ``(V, 2)`` lon/lat
    """
    if len(rings) < 2:
        return []
    lat0 = float(np.mean([r[:, 1].mean() for r in rings]))
    km = [_km_offsets(r, lat0) for r in rings]
    out = []
    for i in range(len(rings)):
        if len(rings) == 2 and i == 0:
            continue
        others = np.concatenate([k for j, k in enumerate(km) if j != i])
        lo, hi = others.min(axis=0), others.max(axis=0)
        extent = float(np.linalg.norm(hi - lo))
        gap = float(np.linalg.norm(np.maximum(0.0, np.maximum(lo - km[i], km[i] - hi)), axis=1).min())
        if gap > max(FAR_FACTOR * extent, FAR_MIN_KM):
            out.append((i, gap, extent))
    return out


@dataclass(frozen=True)
class GeoMission:
    """A mission read from geographic data.

    :param mission: the unit-square mission the planners work on
    :param frame: the projection and scale back to longitude/latitude and metres
    :param sweep_width_m: sensor footprint in metres (``mission.sweep_width`` is it in units)
    :param labels: a readable name of each area's source feature (``"feature 3 (id 'north')"``)
    :param properties: each source feature's ``id`` and ``properties``, kept for the outputs
    :param outlines: each source ring in unit-square coordinates (differs from the planned area
        only with ``shape="hull"`` or ``"box"``), for pictures
    :param sweep_width_from: where the sweep width came from (``"sweep_width_m"``, the collection's
        ``"properties.sweep_width_m"``, or ``"default"``: :data:`DEFAULT_SWEEP_WIDTH_M`)
    :param skipped: the labels of the source features left out of the mission (far from the
        others); ``labels``, ``properties`` and ``outlines`` describe the planned areas only
    :param hulled: the labels of the planned areas that are not convex and were planned as their
        convex hull (``shape="hull"``; each also gives a ``UserWarning`` when parsed)
    """

    mission: Mission
    frame: GeoFrame
    sweep_width_m: float
    labels: tuple[str, ...] = ()
    properties: tuple[dict, ...] = field(default=(), compare=False)
    outlines: tuple[np.ndarray, ...] = field(default=(), compare=False)
    sweep_width_from: str = field(default="sweep_width_m", compare=False)
    skipped: tuple[str, ...] = field(default=(), compare=False)
    hulled: tuple[str, ...] = field(default=(), compare=False)

    @property
    def names(self) -> tuple[str | None, ...]:
        """Each area's name: its feature's ``properties.name``, else its ``id``, else ``None``."""
        return tuple(feature_name(p) for p in self.properties)


def feature_name(source: dict) -> str | None:
    """A source feature's ``properties.name``, else its ``id``, else ``None``."""
    props = source.get("properties") if isinstance(source, dict) else None
    if isinstance(props, dict) and props.get("name") is not None:
        return str(props["name"])
    if isinstance(source, dict) and source.get("id") is not None:
        return str(source["id"])
    return None


def _label(index: int, feature: object) -> str:
    if isinstance(feature, dict):
        if feature.get("id") is not None:
            return f"feature {index} (id {feature['id']!r})"
        props = feature.get("properties")
        if isinstance(props, dict) and props.get("name") is not None:
            return f"feature {index} (name {props['name']!r})"
    return f"feature {index}"


def _is_number(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _exterior_ring(feature: object, label: str) -> np.ndarray:
    """Validate one feature's structure and return its exterior ring as ``(V, 2)`` lon/lat."""
    if not isinstance(feature, dict) or feature.get("type") != "Feature":
        got = feature.get("type") if isinstance(feature, dict) else type(feature).__name__
        raise ValueError(f"{label}: expected a GeoJSON object of type 'Feature', got {got!r}")
    geom = feature.get("geometry")
    if geom is None:
        raise ValueError(f"{label}: has no geometry (null); expected a Polygon")
    if not isinstance(geom, dict):
        raise ValueError(f"{label}: geometry must be an object, got {type(geom).__name__}")
    if geom.get("type") != "Polygon":
        raise ValueError(f"{label}: geometry type {geom.get('type')!r} is not supported; expected 'Polygon'")
    if "coordinates" not in geom:
        raise ValueError(f"{label}: Polygon has no 'coordinates'")
    rings = geom["coordinates"]
    if not isinstance(rings, list):
        raise ValueError(f"{label}: Polygon 'coordinates' must be a list of rings")
    if len(rings) == 0:
        raise ValueError(f"{label}: empty polygon (no rings in 'coordinates')")
    if len(rings) > 1:
        raise ValueError(
            f"{label}: polygon has {len(rings) - 1} hole(s); polygons with holes are not supported"
        )
    ring = rings[0]
    if not isinstance(ring, list) or len(ring) == 0:
        raise ValueError(f"{label}: empty polygon (the exterior ring has no positions)")
    if len(ring) > MAX_RING_POSITIONS:
        raise ValueError(
            f"{label}: the exterior ring has {len(ring):,} positions, more than {MAX_RING_POSITIONS:,}; "
            "simplify the polygon"
        )
    out = np.empty((len(ring), 2))
    for j, pos in enumerate(ring):
        if not isinstance(pos, list) or len(pos) < 2:
            raise ValueError(f"{label}: position {j} must be [longitude, latitude], got {pos!r}")
        lon, lat = pos[0], pos[1]
        if not (_is_number(lon) and _is_number(lat)):
            raise ValueError(f"{label}: position {j} has a missing or non-numeric coordinate: {pos!r}")
        if not (-180.0 <= lon <= 180.0 and -90.0 <= lat <= 90.0):
            raise ValueError(
                f"{label}: position {j} = {pos!r} is not longitude/latitude "
                "(longitude in [-180, 180], latitude in [-90, 90]; GeoJSON is lon/lat WGS84)"
            )
        out[j] = lon, lat
    return out


def check_json_size(path: Path) -> None:
    """Refuse a file over :data:`MAX_JSON_BYTES` before reading it (``ValueError`` naming it)."""
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        raise ValueError(f"{path}: no such file") from None
    except OSError as exc:
        raise ValueError(f"{path}: cannot be read ({exc})") from exc
    if size > MAX_JSON_BYTES:
        raise ValueError(
            f"{path}: {size / 2**20:.0f} MiB, over the {MAX_JSON_BYTES / 2**20:.0f} MiB limit of a mission file"
        )


def load_json(path: str | os.PathLike) -> object:
    """Decode a JSON file of at most :data:`MAX_JSON_BYTES`; ``ValueError`` naming the file for a
    missing, oversized, unreadable or non-JSON one (nesting too deep for the decoder included)."""
    path = Path(path)
    check_json_size(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ValueError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: cannot be read as UTF-8 text ({exc})") from exc
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not JSON ({exc.msg} at line {exc.lineno}, column {exc.colno})") from exc
    except RecursionError:
        raise ValueError(f"{path}: not JSON this decoder can read (nested too deeply)") from None


def parse_geojson(
    data: object,
    sweep_width_m: float | None = None,
    shape: str = "exact",
    margin: float = 0.02,
    source: str = "GeoJSON",
    strict: bool = False,
) -> GeoMission:
    """Build a :class:`GeoMission` from a decoded GeoJSON object.

    Suspicious input gives a :class:`GeoJSONWarning` naming the feature (an error with ``strict``):
    an exterior ring whose last position does not repeat its first (it is closed), a feature far
    outside the others' extent (:func:`far_features`; e.g. longitude and latitude swapped), which
    is left out of the mission (:attr:`GeoMission.skipped`) so that the rest still plans.

    :param data: the decoded JSON (a ``FeatureCollection``)
    :param sweep_width_m: sensor footprint in metres; ``None``: the collection's
        ``properties.sweep_width_m`` if present, else :data:`DEFAULT_SWEEP_WIDTH_M` (30 m)
    :param shape: non-convex handling, ``"exact"`` (error), ``"hull"`` or ``"box"``
    :param margin: free border of the unit square (fraction of its side)
    :param source: name used in error messages (the file path)
    :param strict: suspicious input is an error
    :raises ValueError: naming the feature and the problem
    """
    if shape not in SHAPES:
        raise ValueError(f"unknown shape {shape!r}; choose one of {list(SHAPES)}")
    if not isinstance(data, dict) or "type" not in data:
        raise ValueError(f"{source}: not GeoJSON (expected an object with a 'type' member)")
    if data["type"] != "FeatureCollection":
        raise ValueError(f"{source}: expected a GeoJSON 'FeatureCollection', got type {data['type']!r}")
    features = data.get("features")
    if not isinstance(features, list):
        raise ValueError(f"{source}: FeatureCollection has no 'features' list")
    if not features:
        raise ValueError(f"{source}: FeatureCollection has no features (a mission needs at least one area)")
    if len(features) > MAX_FEATURES:
        raise ValueError(
            f"{source}: {len(features):,} features, more than the {MAX_FEATURES:,} areas a mission may have"
        )
    labels = tuple(_label(i, f) for i, f in enumerate(features))
    rings = []
    total = 0
    for f, lab in zip(features, labels):
        rings.append(_exterior_ring(f, f"{source}: {lab}"))
        total += len(rings[-1])
        if total > MAX_POSITIONS:
            raise ValueError(f"{source}: more than {MAX_POSITIONS:,} positions in all (at {lab})")
    for ring, lab in zip(rings, labels):
        if len(ring) > 1 and not np.array_equal(ring[0], ring[-1]):
            _suspicious(
                f"{source}: {lab}: the exterior ring is not closed (GeoJSON repeats the first position "
                "last); planned as if it were",
                strict,
            )
    far = far_features(rings)
    for i, gap, extent in far:
        left_out = "" if strict else "; left out, the other features are planned without it"
        _suspicious(
            f"{source}: {labels[i]} lies {gap:,.0f} km from the other features, which span {extent:,.1f} km: "
            f"longitude and latitude swapped, or a feature of another mission?{left_out}",
            strict,
        )
    drop = {i for i, _, _ in far}
    if len(drop) == len(rings):
        raise ValueError(
            f"{source}: every feature lies far from all the others (more than {FAR_FACTOR:g} x their extent "
            f"and {FAR_MIN_KM:g} km); not one mission"
        )
    skipped = tuple(labels[i] for i in sorted(drop))
    features = [f for i, f in enumerate(features) if i not in drop]
    rings = [r for i, r in enumerate(rings) if i not in drop]
    labels = tuple(lab for i, lab in enumerate(labels) if i not in drop)
    try:
        frame = GeoFrame.fit(np.concatenate(rings), margin=margin)
    except ValueError as exc:
        raise ValueError(f"{source}: {exc}") from None
    if frame.scale_error() > _SCALE_WARN:
        warnings.warn(
            f"{source}: the mission spans {frame.metres_per_unit / 1000:.1f} km; the local projection's "
            f"distance error reaches {100 * frame.scale_error():.2f} % (see rf_sb3.io.frame)",
            stacklevel=2,
        )
    polys = []  # each area keeps its own number of corners (the mission pads them)
    hulled = []
    for ring, lab in zip(rings, labels):
        unit = frame.lonlat_to_unit(ring)
        try:
            polys.append(clean_polygon(unit, shape))
        except ValueError as exc:
            raise ValueError(f"{source}: {lab}: {exc}") from None
        if shape == "hull" and not is_convex(unit):
            extra = abs(signed_area(polys[-1])) / abs(signed_area(drop_duplicates(unit))) - 1.0
            hulled.append(lab)
            warnings.warn(
                f"{source}: {lab} is not convex: planned as its convex hull ({polys[-1].shape[0]} corners, "
                f"{100 * extra:.1f} % more area than the field)",
                stacklevel=2,
            )
    sweep_width_m, width_from = _sweep_width(data, sweep_width_m, source)
    w = frame.to_units(sweep_width_m)
    for poly, lab in zip(polys, labels):
        lanes = float(np.ptp(poly, axis=0).max()) / w
        if lanes > MAX_LANES:
            raise ValueError(
                f"{source}: {lab}: a sweep width of {sweep_width_m:g} m needs {lanes:.0f} lanes across this "
                f"area (more than {MAX_LANES}); is the sweep width in metres?"
            )
    pairs = overlapping_pairs(pad_polygons([_ccw(p) for p in polys])[0])
    if pairs:
        a, b = pairs[0]
        raise ValueError(f"{source}: {labels[a]} overlaps {labels[b]} (areas must not overlap)")
    try:
        mission = Mission.from_polygons(polys, sweep_width=frame.to_units(sweep_width_m))
    except ValueError as exc:
        raise ValueError(
            f"{source}: {exc} (area i = feature i{', far features left out' if drop else ''})"
        ) from exc
    props = tuple(
        {
            "id": f.get("id"),
            "properties": f.get("properties") if isinstance(f.get("properties"), dict) else {},
        }
        for f in features
    )
    outlines = tuple(frame.lonlat_to_unit(r) for r in rings)
    return GeoMission(
        mission, frame, sweep_width_m, labels, props, outlines, width_from, skipped, tuple(hulled)
    )


def _ccw(p: np.ndarray) -> np.ndarray:
    x, y = p[:, 0], p[:, 1]
    return p if (x * np.roll(y, -1) - np.roll(x, -1) * y).sum() > 0 else p[::-1]


def _sweep_width(data: dict, sweep_width_m: float | None, source: str) -> tuple[float, str]:
    """``(metres, where it came from)``: the argument, the collection's property, or the default."""
    if sweep_width_m is None:
        props = data.get("properties")
        if isinstance(props, dict) and "sweep_width_m" in props:
            sweep_width_m = props["sweep_width_m"]
            where = "properties.sweep_width_m"
        else:
            return DEFAULT_SWEEP_WIDTH_M, "default"
    else:
        where = "sweep_width_m"
    if not _is_number(sweep_width_m) or sweep_width_m <= 0:
        what = "the collection's properties.sweep_width_m" if where != "sweep_width_m" else where
        raise ValueError(f"{source}: {what} must be a positive number of metres, got {sweep_width_m!r}")
    return float(sweep_width_m), where


def read_geojson(
    path: str | os.PathLike,
    sweep_width_m: float | None = None,
    shape: str = "exact",
    margin: float = 0.02,
    strict: bool = False,
) -> GeoMission:
    """Read a GeoJSON mission file; see :func:`parse_geojson` for the parameters.

    :param path: a ``.geojson``/``.json`` file holding a ``FeatureCollection`` of ``Polygon`` s
    """
    path = Path(path)
    return parse_geojson(load_json(path), sweep_width_m, shape, margin, source=str(path), strict=strict)
