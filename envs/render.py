"""Drawing of missions and (partial) plans with matplotlib: the env's frames and ``rf_sb3.viz``'s pictures.

:func:`draw_areas` fills the areas, :func:`draw_visits` draws the visits made so far (each area's
coverage path coloured by pattern, the transit legs as dashed arrows, entry circles and exit
crosses); both take a ``to_axes`` function that maps unit-square points to axes coordinates
(``rf_sb3.viz`` passes a geographic frame's metres). :func:`render_frame` draws an episode in
progress into an ``(H, W, 3)`` uint8 array (the env's ``render_mode="rgb_array"``), and
:class:`HumanWindow` shows frames in a matplotlib window (``render_mode="human"``; with a
non-interactive backend, e.g. on a server, it draws without showing).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Polygon

from envs.costs import mode_geometry
from envs.heads import head_position
from envs.mission import Mission
from envs.waypoints import coverage_waypoints

PATTERN_COLORS: tuple[str, ...] = ("tab:blue", "tab:orange", "tab:purple")
AREA_FACE = "#dde8d0"
AREA_EDGE = "#4d5a40"
ToAxes = Callable[[np.ndarray], np.ndarray]


def _identity(points: np.ndarray) -> np.ndarray:
    return np.asarray(points, dtype=np.float64)


def draw_areas(
    ax: Axes,
    mission: Mission,
    to_axes: ToAxes = _identity,
    labels: Sequence[str] | None = None,
) -> None:
    """Fill every area; ``labels`` (one per area) are written at the areas' centers.

    :param ax: the axes
    :param mission: the mission
    :param to_axes: unit square ``(M, 2)`` -> axes coordinates ``(M, 2)``
    :param labels: text per area (``None``: none)
    """
    for i, poly in enumerate(mission.polygons()):  # real corners only (not the padded slots)
        pts = to_axes(poly)
        ax.add_patch(Polygon(pts, closed=True, facecolor=AREA_FACE, edgecolor=AREA_EDGE, lw=1.0, zorder=1))
        if labels is not None and labels[i]:
            ax.text(*pts.mean(axis=0), labels[i], ha="center", va="center", fontsize=7, zorder=6)


def draw_visits(
    ax: Axes,
    mission: Mission,
    order: Sequence[int],
    corners: Sequence[int],
    patterns: Sequence[int],
    to_axes: ToAxes = _identity,
    closed: bool = True,
) -> None:
    """Draw the visits ``order[t]`` entered at ``corners[t]`` with pattern ``patterns[t]``.

    :param order: ``(T,)`` area indices in visiting order (``T <= n``: a partial plan)
    :param corners: ``(T,)`` entry corners
    :param patterns: ``(T,)`` patterns (``0 = lawnmower_v``, ``1 = lawnmower_h``, ``2 = spiral``)
    :param to_axes: unit square -> axes coordinates
    :param closed: also draw the closing leg from the last exit back to the first entry
    """
    order, corners, patterns = (np.asarray(a, dtype=np.int64) for a in (order, corners, patterns))
    if order.size == 0:
        return
    entries, exits, _ = mode_geometry(mission, "mission")
    ent = to_axes(entries[order, corners, patterns])
    ext = to_axes(exits[order, corners, patterns])
    scale = float(np.ptp(to_axes(mission.corners.reshape(-1, 2)), axis=0).max())
    for i, k, z in zip(order.tolist(), corners.tolist(), patterns.tolist()):
        path = to_axes(coverage_waypoints(mission.polygon(i), k, z, mission.sweep_width))
        ax.plot(path[:, 0], path[:, 1], color=PATTERN_COLORS[z], lw=0.7, zorder=2)
    legs = [(t, t + 1) for t in range(order.size - 1)] + ([(order.size - 1, 0)] if closed else [])
    for a_t, b_t in legs:
        a, b = ext[a_t], ent[b_t]
        if np.linalg.norm(b - a) <= 1e-12 * max(scale, 1.0):
            continue
        ax.annotate(
            "",
            xy=tuple(b),
            xytext=tuple(a),
            arrowprops={"arrowstyle": "-|>", "color": "0.15", "lw": 1.1, "ls": "--", "mutation_scale": 9},
            zorder=4,
        )
    ax.scatter(ent[:, 0], ent[:, 1], s=22, c="tab:green", edgecolors="k", linewidths=0.5, zorder=5)
    ax.scatter(ext[:, 0], ext[:, 1], s=26, c="tab:red", marker="X", edgecolors="k", linewidths=0.4, zorder=5)


def fit_axes(ax: Axes, mission: Mission, to_axes: ToAxes = _identity, pad: float = 0.04) -> None:
    """Equal aspect, limits around the mission's areas."""
    pts = to_axes(mission.corners.reshape(-1, 2))
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    margin = pad * float((hi - lo).max())
    ax.set_aspect("equal")
    ax.set_xlim(lo[0] - margin, hi[0] + margin)
    ax.set_ylim(lo[1] - margin, hi[1] + margin)


def render_frame(
    mission: Mission,
    order: Sequence[int],
    corners: Sequence[int],
    patterns: Sequence[int],
    current: Sequence[float] | None = None,
    title: str | None = None,
    size: tuple[int, int] = (480, 480),
) -> np.ndarray:
    """An episode in progress as an image: areas, the visits so far, the drone's position.

    :param mission: the mission
    :param order: ``(T,)`` areas visited so far, in order (all ``n``: the closing leg is drawn)
    :param corners: ``(T,)`` their entry corners
    :param patterns: ``(T,)`` their patterns
    :param current: the drone's position ``(2,)`` (unit square), drawn as a black triangle
    :param title: the frame's title
    :param size: ``(width, height)`` in pixels
    :return: ``(height, width, 3)`` uint8 RGB
    """
    dpi = 100
    fig = Figure(figsize=(size[0] / dpi, size[1] / dpi), dpi=dpi, layout="constrained")
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    draw_areas(ax, mission)
    draw_visits(ax, mission, order, corners, patterns, closed=len(order) == mission.n_areas)
    if current is not None and len(order) < mission.n_areas:
        ax.scatter([current[0]], [current[1]], s=40, c="k", marker="^", zorder=8)
    fit_axes(ax, mission)
    ax.set_xticks([])
    ax.set_yticks([])
    if title:
        ax.set_title(title, fontsize=9)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()


def batch_frame(batch, row: int, size: tuple[int, int] = (480, 480)) -> np.ndarray:
    """:func:`render_frame` of row ``row`` of an :class:`envs.batch.CoverageBatch` (the visits so far)."""
    s = batch.state
    done = int(s.step[row])
    decided = s.decisions[row, :done]
    order, corners, patterns = (
        decided[:, head_position(k, batch.names)] for k in ("area", "start", "pattern")
    )
    mission = batch.mission(row)
    title = f"{done}/{mission.n_areas} areas visited"
    return render_frame(mission, order, corners, patterns, current=s.current[row], title=title, size=size)


class HumanWindow:
    """A matplotlib window that shows frames (``render_mode="human"``).

    :param title: the window's title
    :param fps: frames per second (the pause after each frame)
    """

    def __init__(self, title: str = "RouteFormer/CoverageRouting-v0", fps: float = 4.0) -> None:
        self.title = title
        self.fps = float(fps)
        self._fig = None
        self._image = None

    def show(self, frame: np.ndarray) -> None:
        """Display ``frame`` (an ``(H, W, 3)`` array); without an interactive backend nothing is shown."""
        import matplotlib
        import matplotlib.pyplot as plt

        interactive = matplotlib.get_backend().lower() not in ("agg", "pdf", "ps", "svg", "cairo", "template")
        if self._fig is None or not plt.fignum_exists(self._fig.number):
            self._fig = plt.figure(self.title)
            ax = self._fig.add_axes((0, 0, 1, 1))
            ax.set_axis_off()
            self._image = ax.imshow(frame)
        else:
            self._image.set_data(frame)
        if interactive:
            self._fig.canvas.draw_idle()
            plt.pause(1.0 / self.fps)
        else:
            self._fig.canvas.draw()

    def close(self) -> None:
        if self._fig is not None:
            import matplotlib.pyplot as plt

            plt.close(self._fig)
            self._fig = None
