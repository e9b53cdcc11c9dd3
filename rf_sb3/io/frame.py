"""``GeoFrame``: longitude/latitude (WGS84) ↔ local metres ↔ the planner's unit square.

Projection: an equirectangular local tangent plane about a center ``(lon0, lat0)`` (the mean of
the mission's vertices), with the WGS84 ellipsoid's radii of curvature at ``lat0``::

    x = N(lat0) · cos(lat0) · Δlon,   y = M(lat0) · Δlat      (metres, radians; x east, y north)

``M`` is the meridional and ``N`` the prime-vertical radius of curvature. The inverse is exact, so
lon/lat → unit → lon/lat round-trips to floating-point precision.

**Error.** Distances in the plane are exact at ``lat0``; elsewhere the east-west scale is off by
``cos(lat) / cos(lat0) - 1 ≈ -Δlat · tan(lat0)`` (and the north-south scale by a far smaller
``M(lat)/M(lat0) - 1``). For a mission of north-south extent ``D`` this is at most about
``(D / 2R) · tan(lat0)``: 0.008 % for 1 km and 0.08 % for 10 km at 45°, 0.4 % for 50 km at 45°.
:meth:`GeoFrame.scale_error` gives the bound for the square a frame covers; readers warn when it
passes 0.1 %. Latitudes beyond ±80° are refused.

**Unit square.** Local metres are mapped to the unit square by one isotropic scale (shapes and
angles are kept): ``unit = (xy - (x0, y0)) / metres_per_unit``. :meth:`GeoFrame.fit` centres the
mission's bounding box in the square with a margin on its longer side.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

WGS84_A = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)
MAX_ABS_LATITUDE = 80.0


def radii_of_curvature(lat_deg: float) -> tuple[float, float]:
    """Meridional ``M`` and prime-vertical ``N`` radii of curvature of WGS84 (metres).

    :param lat_deg: latitude in degrees
    """
    s = math.sin(math.radians(lat_deg))
    w = 1.0 - WGS84_E2 * s * s
    return WGS84_A * (1.0 - WGS84_E2) / w**1.5, WGS84_A / math.sqrt(w)


def _wrap_degrees(d: np.ndarray) -> np.ndarray:
    return (np.asarray(d, dtype=np.float64) + 180.0) % 360.0 - 180.0


@dataclass(frozen=True)
class GeoFrame:
    """A local metric frame and its unit-square normalization.

    :param lon0: projection center longitude (degrees)
    :param lat0: projection center latitude (degrees)
    :param x0: east coordinate (metres) of the unit square's corner ``(0, 0)``
    :param y0: north coordinate (metres) of the unit square's corner ``(0, 0)``
    :param metres_per_unit: side of the unit square in metres
    """

    lon0: float
    lat0: float
    x0: float
    y0: float
    metres_per_unit: float

    def __post_init__(self) -> None:
        values = (self.lon0, self.lat0, self.x0, self.y0, self.metres_per_unit)
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"GeoFrame fields must be finite, got {values}")
        if abs(self.lat0) > MAX_ABS_LATITUDE:
            raise ValueError(
                f"GeoFrame: latitude {self.lat0} is beyond ±{MAX_ABS_LATITUDE}° (too near a pole)"
            )
        if not -180.0 <= self.lon0 <= 180.0:
            raise ValueError(f"GeoFrame: longitude {self.lon0} out of range [-180, 180]")
        if self.metres_per_unit <= 0:
            raise ValueError(f"GeoFrame: metres_per_unit must be positive, got {self.metres_per_unit}")

    # ------------------------------------------------------------------ construction
    @classmethod
    def fit(cls, lonlat: np.ndarray, margin: float = 0.02) -> GeoFrame:
        """The frame centred on the points, their bounding box centred in the unit square.

        :param lonlat: ``(P, 2)`` longitude/latitude points (degrees)
        :param margin: free border on the longer side, as a fraction of the square (``[0, 0.5)``)
        :raises ValueError: for no points, a pole, or points that all coincide
        """
        pts = np.asarray(lonlat, dtype=np.float64).reshape(-1, 2)
        if pts.shape[0] == 0:
            raise ValueError("GeoFrame.fit: no points")
        if not 0.0 <= margin < 0.5:
            raise ValueError(f"GeoFrame.fit: margin must be in [0, 0.5), got {margin}")
        lon_ref = pts[0, 0]
        lon0 = float(_wrap_degrees(lon_ref + _wrap_degrees(pts[:, 0] - lon_ref).mean()))
        lat0 = float(pts[:, 1].mean())
        probe = cls(lon0, lat0, 0.0, 0.0, 1.0)
        xy = probe.lonlat_to_local(pts)
        lo, hi = xy.min(axis=0), xy.max(axis=0)
        span = float((hi - lo).max())
        if span <= 0.0:
            raise ValueError("GeoFrame.fit: all points coincide")
        mpu = span / (1.0 - 2.0 * margin)
        mid = (lo + hi) / 2.0
        return cls(lon0, lat0, float(mid[0] - mpu / 2.0), float(mid[1] - mpu / 2.0), mpu)

    # ------------------------------------------------------------------ conversions
    def _scales(self) -> tuple[float, float]:
        m, n = radii_of_curvature(self.lat0)
        return n * math.cos(math.radians(self.lat0)), m

    def lonlat_to_local(self, lonlat: np.ndarray) -> np.ndarray:
        """``(..., 2)`` lon/lat degrees → ``(..., 2)`` east/north metres about the center."""
        ll = np.asarray(lonlat, dtype=np.float64)
        kx, ky = self._scales()
        x = kx * np.radians(_wrap_degrees(ll[..., 0] - self.lon0))
        y = ky * np.radians(ll[..., 1] - self.lat0)
        return np.stack([x, y], axis=-1)

    def local_to_lonlat(self, xy: np.ndarray) -> np.ndarray:
        """``(..., 2)`` east/north metres → ``(..., 2)`` lon/lat degrees."""
        xy = np.asarray(xy, dtype=np.float64)
        kx, ky = self._scales()
        lon = _wrap_degrees(self.lon0 + np.degrees(xy[..., 0] / kx))
        lat = self.lat0 + np.degrees(xy[..., 1] / ky)
        return np.stack([lon, lat], axis=-1)

    def local_to_unit(self, xy: np.ndarray) -> np.ndarray:
        """``(..., 2)`` metres → unit-square coordinates."""
        return (np.asarray(xy, dtype=np.float64) - np.array([self.x0, self.y0])) / self.metres_per_unit

    def unit_to_local(self, uv: np.ndarray) -> np.ndarray:
        """``(..., 2)`` unit-square coordinates → metres."""
        return np.asarray(uv, dtype=np.float64) * self.metres_per_unit + np.array([self.x0, self.y0])

    def lonlat_to_unit(self, lonlat: np.ndarray) -> np.ndarray:
        """``(..., 2)`` lon/lat degrees → unit-square coordinates."""
        return self.local_to_unit(self.lonlat_to_local(lonlat))

    def unit_to_lonlat(self, uv: np.ndarray) -> np.ndarray:
        """``(..., 2)`` unit-square coordinates → lon/lat degrees."""
        return self.local_to_lonlat(self.unit_to_local(uv))

    def to_metres(self, length: float) -> float:
        """A unit-square length in metres."""
        return float(length) * self.metres_per_unit

    def to_units(self, metres: float) -> float:
        """A length in metres in unit-square units."""
        return float(metres) / self.metres_per_unit

    def scale_error(self) -> float:
        """Bound on the relative distance error of the projection over the unit square."""
        lat_lo, lat_hi = self.unit_to_lonlat(np.array([[0.0, 0.0], [0.0, 1.0]]))[:, 1]
        c0 = math.cos(math.radians(self.lat0))
        m0 = radii_of_curvature(self.lat0)[0]
        err = 0.0
        for lat in (lat_lo, lat_hi):
            err = max(err, abs(math.cos(math.radians(lat)) / c0 - 1.0))
            err = max(err, abs(radii_of_curvature(lat)[0] / m0 - 1.0))
        return err

    # ------------------------------------------------------------------ serialization
    def to_dict(self) -> dict:
        """JSON-ready description (``projection`` names the rule above)."""
        return {
            "projection": "equirectangular-wgs84-local",
            "lon0": self.lon0,
            "lat0": self.lat0,
            "x0": self.x0,
            "y0": self.y0,
            "metres_per_unit": self.metres_per_unit,
        }

    @classmethod
    def from_dict(cls, data: dict) -> GeoFrame:
        """Inverse of :meth:`to_dict`.

        :raises ValueError: naming a missing or non-numeric field
        """
        if not isinstance(data, dict):
            raise ValueError(f"geo frame must be an object, got {type(data).__name__}")
        values = []
        for key in ("lon0", "lat0", "x0", "y0", "metres_per_unit"):
            v = data.get(key)
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ValueError(f"geo frame field {key!r} must be a number, got {v!r}")
            values.append(float(v))
        return cls(*values)
