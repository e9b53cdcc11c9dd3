"""Pictures of a mission and its plan (matplotlib, no display needed: figures use the Agg canvas).

:func:`draw_plan` draws onto an ``Axes``: the areas (filled), each area's coverage pattern
(coloured by pattern), the transit legs between areas (dashed arrows, the closing leg included),
entry (circle) and exit (cross) markers and the visiting order (numbers). :func:`save_plan_figure`
writes a PNG or SVG (by the file's suffix) atomically. With a :class:`~rf_sb3.io.frame.GeoFrame`
the axes are metres east/north of the frame's center, whose latitude/longitude the x label gives,
with a scale bar in the lower-left corner and, when given, the home (launch and return point)
marked; otherwise unit-square coordinates.
"""

from __future__ import annotations

import io
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Polygon

from envs import PATTERN_NAMES, Mission, Plan
from envs.render import AREA_EDGE, AREA_FACE, PATTERN_COLORS, draw_areas, draw_visits, fit_axes
from rf_sb3.io.atomic import write_bytes_atomic
from rf_sb3.io.frame import GeoFrame

FORMATS = (".png", ".svg")


def _to_axes(points: np.ndarray, frame: GeoFrame | None) -> np.ndarray:
    if frame is None:
        return np.asarray(points, dtype=np.float64)
    return frame.unit_to_local(points)


def _mapper(frame: GeoFrame | None):
    return lambda points: _to_axes(points, frame)


def draw_plan(
    ax: Axes,
    mission: Mission,
    plan: Plan | None = None,
    frame: GeoFrame | None = None,
    title: str | None = None,
    numbers: bool = True,
    outlines: Sequence[np.ndarray] = (),
    names: Sequence[str] | None = None,
    home: tuple[float, float] | None = None,
) -> Axes:
    """Draw a mission and (optionally) a plan of it (the shapes are drawn by ``envs.render``).

    :param ax: the matplotlib axes to draw on
    :param mission: the mission
    :param plan: a plan of ``mission``; ``None`` draws the areas only (with their indices)
    :param frame: geographic frame: axes in metres instead of unit-square coordinates
    :param title: axes title (default: a summary of the plan)
    :param numbers: write the visiting order (or the area index without a plan) on each area
    :param outlines: source polygons (unit square) drawn dashed, e.g. the non-convex fields whose
        convex hull or bounding box was planned
    :param names: one name per area (e.g. the GeoJSON fields' names), written at its center
    :param home: ``(lat, lon)`` of the launch and return point, marked (needs ``frame``)
    :raises ValueError: for names that do not match the areas, or a home without a frame
    """
    if home is not None and frame is None:
        raise ValueError("home is a latitude/longitude: it needs a geographic frame")
    to_axes = _mapper(frame)
    labels = None
    if names is not None:
        if len(names) != mission.n_areas:
            raise ValueError(f"names: {len(names)} names for {mission.n_areas} areas")
        labels = [str(n) if n is not None else "" for n in names]
    elif plan is None and numbers:
        labels = [str(i) for i in range(mission.n_areas)]
    draw_areas(ax, mission, to_axes, labels)
    for ring in outlines:
        pts = _to_axes(ring, frame)
        ax.add_patch(Polygon(pts, closed=True, fill=False, edgecolor="0.35", lw=1.0, ls=":", zorder=3))
    home_xy = None
    if home is not None:
        home_xy = frame.lonlat_to_local(np.array([[home[1], home[0]]], dtype=np.float64))[0]
    if plan is not None:
        _draw_routes(ax, mission, plan, frame, numbers, outlined=len(outlines) > 0, home=home_xy is not None)
    fit_axes(ax, mission, to_axes)
    if home_xy is not None:
        ax.plot(*home_xy, marker="^", ms=10, mfc="gold", mec="k", ls="", zorder=8)
        ax.annotate(
            "H",
            xy=tuple(home_xy),
            xytext=(0, -14),
            textcoords="offset points",
            ha="center",
            fontsize=7,
            fontweight="bold",
            zorder=8,
        )
        _include(ax, home_xy)
    if frame is not None:
        ns, ew = "N" if frame.lat0 >= 0 else "S", "E" if frame.lon0 >= 0 else "W"
        ax.set_xlabel(f"east (m); origin {abs(frame.lat0):.6f}° {ns}, {abs(frame.lon0):.6f}° {ew} (WGS84)")
        ax.set_ylabel("north (m)")
        _scale_bar(ax)
    else:
        ax.set_xlabel("x")
        ax.set_ylabel("y")
    if title is None:
        title = _summary(mission, plan, frame)
    ax.set_title(title, fontsize=9)
    return ax


def _include(ax: Axes, xy: np.ndarray, pad: float = 0.04) -> None:
    """Widen the (equal-aspect) limits so that ``xy`` is inside them."""
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    margin = pad * max(x1 - x0, y1 - y0)
    ax.set_xlim(min(x0, xy[0] - margin), max(x1, xy[0] + margin))
    ax.set_ylim(min(y0, xy[1] - margin), max(y1, xy[1] + margin))


def scale_length(span: float) -> float:
    """A round length (1, 2 or 5 times a power of ten) of about a fifth of ``span``."""
    target = max(span, 1e-12) / 5.0
    power = 10.0 ** np.floor(np.log10(target))
    return float(max(m * power for m in (1.0, 2.0, 5.0) if m * power <= target))


def _scale_bar(ax: Axes) -> None:
    """A scale bar in metres (or km) in the lower-left corner of an axes in metres."""
    from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

    x0, x1 = ax.get_xlim()
    length = scale_length(x1 - x0)
    label = f"{length / 1000:g} km" if length >= 1000 else f"{length:g} m"
    bar = AnchoredSizeBar(
        ax.transData,
        length,
        label,
        "lower left",
        pad=0.4,
        sep=3,
        frameon=True,
        size_vertical=0,
        fontproperties={"size": 7},
    )
    bar.patch.set_alpha(0.8)
    bar.set_gid("scale-bar")
    ax.add_artist(bar)


def _draw_routes(
    ax: Axes,
    mission: Mission,
    plan: Plan,
    frame: GeoFrame | None,
    numbers: bool,
    outlined: bool = False,
    home: bool = False,
) -> None:
    draw_visits(ax, mission, plan.order, plan.corners, plan.patterns, _mapper(frame), closed=True)
    if numbers:
        for t, i in enumerate(plan.order):
            # just outside the area's top-right-most corner, so markers and patterns stay visible
            poly = _to_axes(mission.corners[i], frame)
            corner = poly[np.argmax(poly.sum(axis=1))]
            ax.annotate(
                str(t + 1),
                xy=tuple(corner),
                xytext=(2, 2),
                textcoords="offset points",
                ha="left",
                va="bottom",
                fontsize=7,
                fontweight="bold",
                zorder=7,
                bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "0.3", "lw": 0.5, "alpha": 0.85},
            )
    used = sorted({int(z) for z in plan.patterns})
    handles = [Line2D([], [], color=PATTERN_COLORS[z], lw=1.5, label=PATTERN_NAMES[z]) for z in used]
    handles += [
        Line2D([], [], color="0.15", lw=1.1, ls="--", label="transit"),
        Line2D([], [], ls="", marker="o", mfc="tab:green", mec="k", label="entry"),
        Line2D([], [], ls="", marker="X", mfc="tab:red", mec="k", label="exit"),
        Patch(facecolor=AREA_FACE, edgecolor=AREA_EDGE, label="area"),
    ]
    if outlined:
        handles.append(Line2D([], [], color="0.35", lw=1.0, ls=":", label="source outline"))
    if home:
        handles.append(Line2D([], [], ls="", marker="^", ms=8, mfc="gold", mec="k", label="home"))
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)


def _summary(mission: Mission, plan: Plan | None, frame: GeoFrame | None) -> str:
    if plan is None:
        return f"mission: {mission.n_areas} areas"
    method = plan.info.get("method")
    head = f"{method}: " if method else ""

    def length(x: float) -> str:
        if frame is None:
            return f"{x:.4f}"
        m = frame.to_metres(x)
        return f"{m / 1000:.2f} km" if m >= 10_000 else f"{m:.0f} m"

    return (
        f"{head}{mission.n_areas} areas, cost ({plan.cost_model}) {length(plan.cost)}"
        f"  [transit {length(plan.transit)}, coverage {length(plan.coverage)}]"
    )


def plan_figure(
    mission: Mission,
    plan: Plan | None = None,
    frame: GeoFrame | None = None,
    title: str | None = None,
    width: float = 9.0,
    outlines: Sequence[np.ndarray] = (),
    names: Sequence[str] | None = None,
    home: tuple[float, float] | None = None,
) -> Figure:
    """A new figure (Agg canvas) with :func:`draw_plan` on it, its height fitted to the mission's shape.

    :param width: figure width in inches (the legend takes about 1.8 of them)
    :param home: ``(lat, lon)`` of the launch and return point (see :func:`draw_plan`)
    """
    span = np.ptp(mission.corners.reshape(-1, 2), axis=0)
    aspect = float(span[1] / max(span[0], 1e-12))
    height = float(np.clip((width - 2.6) * aspect + 1.2, 3.5, 12.0))
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    draw_plan(fig.add_subplot(), mission, plan, frame, title, outlines=outlines, names=names, home=home)
    return fig


def render_plan_figure(
    mission: Mission,
    plan: Plan | None = None,
    frame: GeoFrame | None = None,
    title: str | None = None,
    fmt: str = "png",
    dpi: int = 150,
    outlines: Sequence[np.ndarray] = (),
    names: Sequence[str] | None = None,
    home: tuple[float, float] | None = None,
) -> bytes:
    """Draw a plan and return the encoded picture (``fmt`` ``"png"`` or ``"svg"``)."""
    if f".{fmt}" not in FORMATS:
        raise ValueError(f"picture format {fmt!r} not supported; use one of {[f[1:] for f in FORMATS]}")
    buf = io.BytesIO()
    fig = plan_figure(mission, plan, frame, title, outlines=outlines, names=names, home=home)
    fig.savefig(buf, dpi=dpi, format=fmt)
    return buf.getvalue()


def picture_format(path: str | os.PathLike) -> str:
    """``"png"`` or ``"svg"`` from a file name.

    :raises ValueError: for another suffix
    """
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        raise ValueError(
            f"{path}: picture format {suffix or '(none)'!r} not supported; use one of {list(FORMATS)}"
        )
    return suffix[1:]


def save_plan_figure(
    path: str | os.PathLike,
    mission: Mission,
    plan: Plan | None = None,
    frame: GeoFrame | None = None,
    title: str | None = None,
    dpi: int = 150,
    outlines: Sequence[np.ndarray] = (),
    names: Sequence[str] | None = None,
    home: tuple[float, float] | None = None,
) -> None:
    """Draw and write a PNG or SVG (by suffix) atomically (no file on error).

    :raises ValueError: for another suffix
    """
    data = render_plan_figure(mission, plan, frame, title, picture_format(path), dpi, outlines, names, home)
    write_bytes_atomic(path, data)
