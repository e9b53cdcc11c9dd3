"""Write a large synthetic field GeoJSON (for trying ``rf-sb3 plan`` on hundreds of areas).

    python benchmarks/large_geojson.py --fields 300 --out /tmp/fields_300.geojson
    rf-sb3 plan /tmp/fields_300.geojson --out /tmp/fields_300.plan

The fields are non-overlapping convex quadrilaterals (jittered, slightly rotated rectangles) on a
grid of cells near Zurich, about 60-100 m on a side, with a gap between cells, so the file passes
the GeoJSON checks of ``rf_sb3.io``. It is seeded: the same arguments give the same file. Nothing
this large is committed; tests generate theirs.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

#: grid origin (lon, lat) and cell size in metres
ORIGIN = (8.50, 47.38)
CELL_M = 120.0
METRES_PER_DEG_LAT = 111_320.0


def field_collection(fields: int, seed: int = 0, sweep_width_m: float = 20.0) -> dict:
    """A GeoJSON ``FeatureCollection`` of ``fields`` non-overlapping quadrilateral fields.

    :param fields: number of fields (``≥ 1``)
    :param seed: jitter seed
    :param sweep_width_m: the collection's ``sweep_width_m`` property
    :raises ValueError: for ``fields < 1``
    """
    if isinstance(fields, bool) or not isinstance(fields, int) or fields < 1:
        raise ValueError(f"fields must be a positive integer, got {fields!r}")
    rng = np.random.default_rng(seed)
    cols = math.ceil(math.sqrt(fields * 1.5))
    lon0, lat0 = ORIGIN
    m_per_deg_lon = METRES_PER_DEG_LAT * math.cos(math.radians(lat0))
    features = []
    for k in range(fields):
        row, col = divmod(k, cols)
        cx = (col + 0.5) * CELL_M + rng.uniform(-8, 8)
        cy = (row + 0.5) * CELL_M + rng.uniform(-8, 8)
        w, h = rng.uniform(60, 100), rng.uniform(60, 100)
        a = rng.uniform(-0.15, 0.15)
        ca, sa = math.cos(a), math.sin(a)
        ring = []
        for dx, dy in ((-w / 2, -h / 2), (w / 2, -h / 2), (w / 2, h / 2), (-w / 2, h / 2)):
            x, y = cx + ca * dx - sa * dy, cy + sa * dx + ca * dy
            ring.append([round(lon0 + x / m_per_deg_lon, 7), round(lat0 + y / METRES_PER_DEG_LAT, 7)])
        ring.append(ring[0])
        features.append(
            {
                "type": "Feature",
                "id": f"field-{k:04d}",
                "properties": {"name": f"field-{k:04d}"},
                "geometry": {"type": "Polygon", "coordinates": [ring]},
            }
        )
    return {"type": "FeatureCollection", "properties": {"sweep_width_m": sweep_width_m}, "features": features}


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--fields", type=int, default=300)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--sweep-width", type=float, default=20.0, help="metres")
    parser.add_argument("--out", required=True, help="output .geojson")
    args = parser.parse_args()
    doc = field_collection(args.fields, seed=args.seed, sweep_width_m=args.sweep_width)
    Path(args.out).write_text(json.dumps(doc))
    print(f"wrote {args.out}: {args.fields} fields")


if __name__ == "__main__":
    main()
