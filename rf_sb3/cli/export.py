"""``rf-sb3 export``: write a saved project plan as it was saved (QGroundControl, GeoJSON, picture).

Input: a project plan JSON written by ``rf-sb3 plan --json`` (or ``--out x.json``). Nothing is
re-planned: the stored order, entry corners, patterns and flight path are written out, with the
area names the file carries. Outputs by suffix: ``--out`` ``.plan`` (QGroundControl) or
``.geojson``; ``--png`` a ``.png``/``.svg`` picture. Everything is computed before anything is
written, and every file is written atomically.

This module also holds the flight options that ``rf-sb3 plan`` shares (:func:`add_flight_options`).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

OUT_SUFFIXES = (".plan", ".geojson")


def add_flight_options(parser: argparse.ArgumentParser) -> None:
    """The QGroundControl options of ``rf-sb3 plan`` and ``rf-sb3 export``."""
    group = parser.add_argument_group("flight (QGroundControl .plan)")
    group.add_argument(
        "--home",
        metavar="LAT,LON",
        help="launch and return point (default: the path's first point, the first area's entry corner)",
    )
    group.add_argument(
        "--altitude",
        type=float,
        default=50.0,
        help="flight and takeoff altitude above home, metres (default 50)",
    )
    group.add_argument("--speed", type=float, help="cruise speed, m/s (adds a DO_CHANGE_SPEED item)")
    group.add_argument("--vehicle", default="multirotor", choices=["multirotor", "fixed_wing"])
    group.add_argument("--firmware", default="px4", choices=["px4", "ardupilot", "generic"])
    group.add_argument(
        "--end",
        default="rtl",
        choices=["rtl", "land", "none"],
        help="how the mission ends: return to launch (default), land at home, or nothing",
    )
    group.add_argument("--rtl", action="store_true", help="same as --end rtl (the default)")
    group.add_argument("--no-takeoff", action="store_true", help="no takeoff item (the vehicle is airborne)")


def parse_home(text: str | None) -> tuple[float, float] | None:
    """``"LAT,LON"`` -> ``(lat, lon)``, checked.

    :raises ValueError: for a malformed or out-of-range value
    """
    if text is None:
        return None
    from rf_sb3.io.qgc import check_home

    parts = text.split(",")
    try:
        if len(parts) != 2:
            raise ValueError
        lat, lon = float(parts[0]), float(parts[1])
    except ValueError:
        raise ValueError(f"--home must be LAT,LON in degrees (e.g. 47.39,8.54), got {text!r}") from None
    try:
        return check_home((lat, lon))
    except ValueError as exc:
        raise ValueError(f"--home {text}: {str(exc).removeprefix('home must be ')}") from None


def flight_options(args: argparse.Namespace) -> dict:
    """Keyword arguments of :func:`rf_sb3.io.qgc.plan_to_qgc` from the parsed options."""
    return {
        "altitude": args.altitude,
        "speed": args.speed,
        "vehicle": args.vehicle,
        "firmware": args.firmware,
        "home": parse_home(args.home),
        "takeoff": not args.no_takeoff,
        "end": "rtl" if args.rtl else args.end,
    }


def picture_home(args: argparse.Namespace, frame, waypoints) -> tuple[float, float] | None:
    """The home marked on the picture, as the ``.plan`` has it: ``--home``, else the path's first
    point (``None`` without a geographic frame).

    :param frame: the mission's :class:`~rf_sb3.io.frame.GeoFrame`, or ``None``
    :param waypoints: the flight path in unit-square coordinates
    """
    if frame is None:
        return None
    home = parse_home(args.home)
    if home is not None:
        return home
    lon, lat = frame.unit_to_lonlat(np.asarray(waypoints, dtype=np.float64)[:1])[0]
    return float(lat), float(lon)


def home_note(doc: dict, args: argparse.Namespace) -> None:
    """Say where the default home is (a pilot must know where the mission expects the launch)."""
    if args.home is None:
        lat, lon = doc["mission"]["plannedHomePosition"][:2]
        print(
            f"note: home (launch and return point) = the path's first point {lat:.6f},{lon:.6f}; "
            "pass --home LAT,LON to set it",
            file=sys.stderr,
        )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the ``export`` subcommand's options."""
    parser.add_argument("project", help="project plan JSON (rf-sb3 plan --json)")
    parser.add_argument("--out", help="output: .plan (QGroundControl) or .geojson")
    parser.add_argument("--png", help="picture of the plan (.png or .svg)")
    add_flight_options(parser)


def run(args: argparse.Namespace) -> int:
    """Write the saved plan; returns the exit status."""
    from rf_sb3.io import GeoMission, plan_to_geojson, plan_to_qgc, read_project
    from rf_sb3.io.atomic import write_bytes_atomic, write_text_atomic
    from rf_sb3.viz import picture_format, render_plan_figure

    if args.out is None and args.png is None:
        raise ValueError("nothing to write: give --out (.plan or .geojson) and/or --png")
    if args.out is not None and Path(args.out).suffix.lower() not in OUT_SUFFIXES:
        raise ValueError(f"--out {args.out}: unknown suffix; use one of {list(OUT_SUFFIXES)}")
    if args.png is not None:
        picture_format(args.png)
    for p in (args.out, args.png):
        if p is not None and not Path(p).resolve().parent.is_dir():
            raise ValueError(f"{p}: folder {Path(p).parent} does not exist")
    options = flight_options(args)
    saved = read_project(args.project)
    names = saved.names
    texts: dict[str, str] = {}
    if args.out is not None:
        if saved.frame is None:
            raise ValueError(f"{args.out}: needs geographic coordinates, but {args.project} has no geo frame")
        width = saved.sweep_width_m or saved.frame.to_metres(saved.mission.sweep_width)
        props = () if names is None else tuple({"id": None, "properties": {"name": n}} for n in names)
        geo = GeoMission(saved.mission, saved.frame, width, properties=props)
        if Path(args.out).suffix.lower() == ".plan":
            doc = plan_to_qgc(geo, saved.plan, waypoints=saved.waypoints, **options)
            home_note(doc, args)
        else:
            doc = plan_to_geojson(geo, saved.plan, saved.waypoints)
        texts[args.out] = json.dumps(doc, indent=1, allow_nan=False)
    picture = None
    if args.png is not None:
        from rf_sb3.io.project import plan_path

        waypoints = plan_path(saved.mission, saved.plan, saved.waypoints)[0]
        picture = render_plan_figure(
            saved.mission,
            saved.plan,
            saved.frame,
            fmt=picture_format(args.png),
            names=names,
            home=picture_home(args, saved.frame, waypoints),
        )
    for path, text in texts.items():
        write_text_atomic(path, text)
    if picture is not None:
        write_bytes_atomic(args.png, picture)
    for path in [*texts, *([args.png] if args.png else [])]:
        print(f"wrote {path}")
    return 0
