"""Pictures of a mission and its plan (matplotlib, no display needed: figures use the Agg canvas).

:func:`draw_plan` draws onto an ``Axes``: the areas (filled), each area's coverage pattern
(coloured by pattern), the transit legs between areas (dashed arrows, the closing leg included),
entry (circle) and exit (cross) markers and the visiting order (numbers). :func:`save_plan_figure`
writes a PNG or SVG (by the file's suffix) atomically. With a :class:`~rf_sb3.io.frame.GeoFrame`
the axes are metres east/north of the frame's center, otherwise unit-square coordinates.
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
    """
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
    if plan is not None:
        _draw_routes(ax, mission, plan, frame, numbers, outlined=len(outlines) > 0)
    fit_axes(ax, mission, to_axes)
    ax.set_xlabel("east (m)" if frame is not None else "x")
    ax.set_ylabel("north (m)" if frame is not None else "y")
    if title is None:
        title = _summary(mission, plan, frame)
    ax.set_title(title, fontsize=9)
    return ax


def _draw_routes(
    ax: Axes, mission: Mission, plan: Plan, frame: GeoFrame | None, numbers: bool, outlined: bool = False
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
) -> Figure:
    """A new figure (Agg canvas) with :func:`draw_plan` on it, its height fitted to the mission's shape.

    :param width: figure width in inches (the legend takes about 1.8 of them)
    """
    span = np.ptp(mission.corners.reshape(-1, 2), axis=0)
    aspect = float(span[1] / max(span[0], 1e-12))
    height = float(np.clip((width - 2.6) * aspect + 1.2, 3.5, 12.0))
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    draw_plan(fig.add_subplot(), mission, plan, frame, title, outlines=outlines, names=names)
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
) -> bytes:
    """Draw a plan and return the encoded picture (``fmt`` ``"png"`` or ``"svg"``)."""
    if f".{fmt}" not in FORMATS:
        raise ValueError(f"picture format {fmt!r} not supported; use one of {[f[1:] for f in FORMATS]}")
    buf = io.BytesIO()
    plan_figure(mission, plan, frame, title, outlines=outlines, names=names).savefig(buf, dpi=dpi, format=fmt)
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
) -> None:
    """Draw and write a PNG or SVG (by suffix) atomically (no file on error).

    :raises ValueError: for another suffix
    """
    data = render_plan_figure(mission, plan, frame, title, picture_format(path), dpi, outlines, names)
    write_bytes_atomic(path, data)
