"""``rf-sb3 plan``: plan a mission file and export it (QGroundControl, GeoJSON, project JSON, picture).

Input: a GeoJSON ``FeatureCollection`` of ``Polygon`` areas (lon/lat), a project plan JSON
(``rf-sb3-plan``, its mission is re-planned), or a project mission ``.npz`` (unit square; give
``--origin`` and ``--metres-per-unit`` to place it on the globe for geographic outputs).
Outputs are chosen by suffix: ``--out`` ``.plan`` (QGroundControl), ``.geojson`` (GeoJSON plan)
or ``.json`` (project JSON); ``--png`` a ``.png``/``.svg`` picture. Everything is computed
before anything is written, and every file is written atomically.

Planner: ``--model PATH`` (or ``--method policy`` for the shipped model; a training checkpoint
needs ``--trust-checkpoint``, ``docs/security.md``), else ``--method``
(a solver, or ``auto``: the best solver for the size). ``auto`` does not pick the shipped model:
its plans are good (``docs/models.md``: 0.40 % above the best known with symmetries and exact
modes, 2.94 % greedy) but ``local_search`` is closer still (0.00 %) at about 50 ms a mission,
and a default must not plan worse than the solvers do.
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from rf_sb3.cli.export import add_flight_options, flight_options, home_note, picture_home
from rf_sb3.io.geojson import DEFAULT_SWEEP_WIDTH_M
from rf_sb3.planner import DECODES

if TYPE_CHECKING:  # pragma: no cover
    from envs import Mission
    from rf_sb3.io import GeoFrame, GeoMission

OUT_SUFFIXES = (".plan", ".geojson", ".json")


def _geo_mission(mission: Mission, frame: GeoFrame | None) -> GeoMission | None:
    """The mission on the ground in ``frame`` (its sweep width from the mission file), or ``None``."""
    from rf_sb3.io import GeoMission

    if frame is None:
        return None
    return GeoMission(
        mission, frame, frame.to_metres(mission.sweep_width), sweep_width_from="the mission file"
    )


def _rounds(text: str) -> int | str:
    """``--rounds``: a non-negative integer or ``fast``."""
    if text == "fast":
        return text
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer or 'fast', got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer or 'fast', got {text!r}")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the ``plan`` subcommand's options."""
    parser.add_argument("mission", help="mission file: .geojson/.json (GeoJSON or project plan JSON) or .npz")
    parser.add_argument("--out", help="plan output: .plan (QGroundControl), .geojson or .json (project)")
    parser.add_argument("--png", help="picture of the plan (.png or .svg)")
    parser.add_argument("--geojson", help="also write the plan as GeoJSON here")
    parser.add_argument("--json", dest="json_out", help="also write the project plan JSON here")
    from rf_sb3.solvers import solver_names

    parser.add_argument(
        "--method",
        default="auto",
        help="'auto' (default: the best solver for the size), 'policy' (the shipped model), or a solver: "
        + ", ".join(solver_names()),
    )
    parser.add_argument(
        "--model",
        help="model: a shipped name, a weights-only .zip, or a MaskablePPO / REINFORCE checkpoint "
        "(with --trust-checkpoint); implies --method policy",
    )
    parser.add_argument(
        "--trust-checkpoint",
        action="store_true",
        help="--model is a training checkpoint you trust: SB3 unpickles it, which can run code stored in "
        "the file (weights-only zips need no trust; rf-sb3 model export makes one)",
    )
    parser.add_argument(
        "--algo", choices=["maskable_ppo", "reinforce"], help="algorithm of --model (default: detect)"
    )
    parser.add_argument(
        "--decode",
        default="auto",
        choices=["auto", *(d for d in DECODES if d != "auto")],
        help="how the model decodes (default auto: the recommended decode by size, symmetry x 4 starts + "
        "mode_dp up to 25 areas, else two_stage + redecode with fast rounds; it sets --refine, --starts and "
        "--rounds itself); clusters: large missions built from model-ordered clusters of about 18 areas; "
        "local_view: the tour decoded step by step on a view of the 18 unvisited areas nearest the drone "
        "(local_view_symmetry: in the 8 symmetries of the square, the cheapest kept); "
        "two_stage: the two_stage solver's tour as the initial one (a hybrid, for --refine redecode)",
    )
    parser.add_argument(
        "--samples",
        type=int,
        help="sampled rollouts for --decode sample (default 16), extra ones per symmetry",
    )
    parser.add_argument(
        "--starts",
        type=int,
        default=1,
        help="greedy rollouts per mission (and symmetry): the greedy tour and starts-1 more with "
        "forced first areas (multi-start; --decode greedy or symmetry)",
    )
    parser.add_argument(
        "--refine",
        default="none",
        choices=["none", "mode_dp", "local_search", "redecode"],
        help="refinement (default none); redecode: the model re-decodes windows of 18 areas of the tour",
    )
    parser.add_argument(
        "--rounds",
        type=_rounds,
        help="the most rounds of --refine redecode: a number, or 'fast' (max(2, n/25)); default: max(8, n/2)",
    )
    parser.add_argument(
        "--cost-model",
        default="mission",
        choices=["mission", "transit"],
        help="what to minimise: 'mission' = flown path length (default), 'transit' = legs between areas",
    )
    parser.add_argument(
        "--sweep-width",
        type=float,
        metavar="METRES",
        help="sensor footprint (lane spacing) in metres, GeoJSON input (default: the file's "
        f"properties.sweep_width_m, else {DEFAULT_SWEEP_WIDTH_M:g} m: a 1-inch survey camera, 8.8 mm lens, "
        "at 50 m with 60 %% side overlap; never derived from the mission's extent)",
    )
    parser.add_argument(
        "--shape",
        default="exact",
        choices=["exact", "hull", "box"],
        help="non-convex areas: error (exact), convex hull, or bounding box",
    )
    parser.add_argument(
        "--strict",
        action="store_true",
        help="suspicious GeoJSON (an unclosed ring, a feature far from the others) is an error, not a warning",
    )
    add_flight_options(parser)
    parser.add_argument("--origin", help="LON,LAT of the unit square's center, for a .npz mission")
    parser.add_argument(
        "--metres-per-unit", type=float, help="side of the unit square in metres, for a .npz mission"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--quiet", action="store_true", help="no progress display (also off when stderr is not a terminal)"
    )


def _read_input(args: argparse.Namespace):
    """``(GeoMission | None, Mission, GeoFrame | None)`` from the input file."""
    from envs import Mission
    from rf_sb3.io import GeoFrame, parse_geojson, read_project_json
    from rf_sb3.io.geojson import load_json

    path = Path(args.mission)
    if not path.is_file():
        raise ValueError(f"{path}: no such file")
    if path.suffix.lower() == ".npz":
        mission = Mission.load(path)
        frame = None
        if (args.origin is None) != (args.metres_per_unit is None):
            raise ValueError("--origin and --metres-per-unit go together")
        if args.origin is not None:
            try:
                lon, lat = (float(v) for v in args.origin.split(","))
            except ValueError:
                raise ValueError(f"--origin must be LON,LAT, got {args.origin!r}") from None
            mpu = args.metres_per_unit
            frame = GeoFrame(lon, lat, -mpu / 2, -mpu / 2, mpu)
        return _geo_mission(mission, frame), mission, frame
    data = load_json(path)
    if isinstance(data, dict) and data.get("format") == "rf-sb3-plan":
        mission, _, frame = read_project_json(path)
        return _geo_mission(mission, frame), mission, frame
    with warnings.catch_warnings(record=True) as caught:  # the input's problems, one line each
        warnings.simplefilter("always", UserWarning)
        geo = parse_geojson(
            data, sweep_width_m=args.sweep_width, shape=args.shape, source=str(path), strict=args.strict
        )
    for w in caught:
        print(f"warning: {w.message}", file=sys.stderr)
    return geo, geo.mission, geo.frame


def _width_source(geo) -> str:
    """Where a GeoJSON mission's sweep width came from, for the summary."""
    sources = {
        "sweep_width_m": "--sweep-width",
        "properties.sweep_width_m": "the file's properties.sweep_width_m",
        "default": "default: a 1-inch survey camera at 50 m, 60 % side overlap; --sweep-width sets it",
    }
    return sources.get(geo.sweep_width_from, geo.sweep_width_from)


def _flight_summary(args: argparse.Namespace, geo, length_m: float) -> str:
    """Sweep width, flown length in km and the flight time at ``--speed`` (else the ``.plan``'s
    default speed of the vehicle), one line."""
    speed = args.speed
    if speed is None:
        speed, said = (
            (5.0, "multirotor default") if args.vehicle == "multirotor" else (15.0, "fixed-wing default")
        )
        said = f"{said}; --speed sets it"
    else:
        said = "--speed"
    minutes = length_m / speed / 60.0
    width = "" if geo is None else f"sweep width {geo.sweep_width_m:g} m ({_width_source(geo)}); "
    return (
        f"{width}flown length {length_m / 1000:.2f} km, about {minutes:.0f} min at {speed:g} m/s ({said}; "
        "path only: no takeoff, climb, turns or return)"
    )


def _make_planner(args: argparse.Namespace):
    from rf_sb3.planner import Planner

    common = {"cost_model": args.cost_model, "seed": args.seed}
    if args.model is not None and args.method not in ("auto", "policy"):
        raise ValueError(f"--model plans with the model; it cannot be combined with --method {args.method}")
    if args.model is not None or args.method == "policy":
        return Planner.load(args.model, algo=args.algo, trusted=args.trust_checkpoint, **common)
    from rf_sb3.benchmarking.methods import thread_budget
    from rf_sb3.solvers import solver_names, solver_options

    budget = thread_budget()  # exact's CP-SAT runs 2 threads unless OMP_NUM_THREADS says otherwise
    if args.method in solver_names() and "workers" in solver_options(args.method) and budget is not None:
        common["solver_options"] = {"workers": budget}
    return Planner(method=args.method, **common)


def _check_outputs(args: argparse.Namespace, has_frame: bool) -> None:
    from rf_sb3.viz import picture_format

    if args.speed is not None and not (np.isfinite(args.speed) and args.speed > 0):
        raise ValueError(f"--speed must be a positive number of m/s, got {args.speed:g}")
    if args.out is None and args.png is None and args.geojson is None and args.json_out is None:
        raise ValueError("nothing to write: give --out and/or --png (or --geojson / --json)")
    if args.out is not None and Path(args.out).suffix.lower() not in OUT_SUFFIXES:
        raise ValueError(f"--out {args.out}: unknown suffix; use one of {list(OUT_SUFFIXES)}")
    if args.png is not None:
        picture_format(args.png)
    geo_out = [p for p in (args.out,) if p and Path(p).suffix.lower() in (".plan", ".geojson")]
    geo_out += [args.geojson] if args.geojson else []
    if geo_out and not has_frame:
        raise ValueError(
            f"{geo_out[0]}: needs geographic coordinates, but the mission is in the unit square; "
            "give --origin LON,LAT and --metres-per-unit, or use a GeoJSON mission"
        )
    for p in (args.out, args.png, args.geojson, args.json_out):
        if p is not None and not Path(p).resolve().parent.is_dir():
            raise ValueError(f"{p}: folder {Path(p).parent} does not exist")


def _progress(args: argparse.Namespace, stage: str):
    """A stage bar (read, plan, write) on stderr; disabled by ``--quiet`` or when stderr is not a tty."""
    from tqdm import tqdm

    off = getattr(args, "quiet", False) or not sys.stderr.isatty()
    return tqdm(total=3, desc=stage, file=sys.stderr, disable=off, bar_format="{desc} {bar} {elapsed}")


def run(args: argparse.Namespace) -> int:
    """Plan and write the requested files; returns the exit status."""
    from rf_sb3.io import plan_to_geojson, plan_to_project, plan_to_qgc, write_bytes_atomic, write_text_atomic
    from rf_sb3.viz import picture_format, render_plan_figure

    bar = _progress(args, f"reading {Path(args.mission).name}")
    try:
        geo, mission, frame = _read_input(args)
        _check_outputs(args, frame is not None)
        bar.update()
        bar.set_description_str(f"planning {mission.n_areas} areas")
        refine = None if args.refine == "none" else args.refine
        planner = _make_planner(args)
        plan = planner.plan(
            mission,
            decode=args.decode,
            samples=args.samples,
            refine=refine,
            starts=args.starts,
            rounds=args.rounds,
        )
        bar.update()
        bar.set_description_str("writing")
    except BaseException:
        bar.close()
        raise

    qgc_options = flight_options(args)
    names = geo.names if geo is not None else None
    kinds = {".plan": "qgc", ".geojson": "geojson", ".json": "project"}
    targets = [(args.out, kinds.get(Path(args.out).suffix.lower()))] if args.out else []
    targets += [(args.geojson, "geojson")] if args.geojson else []
    targets += [(args.json_out, "project")] if args.json_out else []
    texts: dict[str, str] = {}
    for path, kind in targets:
        if kind == "qgc":
            doc = plan_to_qgc(geo, plan, **qgc_options)
            home_note(doc, args)
        elif kind == "geojson":
            doc = plan_to_geojson(geo, plan)
        else:
            doc = plan_to_project(
                mission, plan, frame, sweep_width_m=None if geo is None else geo.sweep_width_m, names=names
            )
        texts[path] = json.dumps(doc, indent=1, allow_nan=False)
    picture = None
    if args.png is not None:
        outlines = geo.outlines if geo is not None and args.shape != "exact" else ()
        picture = render_plan_figure(
            mission,
            plan,
            frame,
            fmt=picture_format(args.png),
            outlines=outlines,
            names=names,
            home=picture_home(args, frame, plan.info["waypoints"]),
        )
    for path, text in texts.items():
        write_text_atomic(path, text)
    if picture is not None:
        write_bytes_atomic(args.png, picture)
    bar.update()
    bar.close()

    waypoints = plan.info["waypoints"]
    length = float(np.linalg.norm(np.diff(waypoints, axis=0), axis=1).sum())
    scale, unit = (frame.metres_per_unit, " m") if frame is not None else (1.0, "")
    print(
        f"planned {mission.n_areas} areas with {plan.info.get('method')}: cost ({plan.cost_model}) "
        f"{plan.cost * scale:.1f}{unit} (transit {plan.transit * scale:.1f}{unit}, coverage "
        f"{plan.coverage * scale:.1f}{unit}); path {length * scale:.1f}{unit}, {len(waypoints)} waypoints"
    )
    if frame is not None:
        print(_flight_summary(args, geo, length * scale))
    if geo is not None and geo.hulled:
        fields = "; ".join(geo.hulled)
        print(
            f"planned through their convex hull (not convex; the flight covers more than each field): {fields}"
        )
    for path in [*texts, *([args.png] if args.png else [])]:
        print(f"wrote {path}")
    return 0
