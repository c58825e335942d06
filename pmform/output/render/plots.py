"""The summary plots of every run folder (``trajectory.png``, ``metrics.png``) and the
contact sheet of several frames.

``trajectory.png`` draws every obstacle the run ever had: standing ones filled, those that
stood somewhere for part of the run (added, removed or moved by script events) hatched and
labelled with their time window, moving ones as their path with their circle at a few
labelled times. Its axes hold the data with a small margin at equal aspect, and a run much
wider than high (or higher than wide) gets a figure of that shape; the legend sits below
the axes. ``metrics.png`` labels the clearance horizon on its line and keeps its legends to
the right of the axes. The contact sheet crops pmform frames to their map, gives each panel
one title and the sheet one legend, and centres a short last row.

Each function writes a PNG and returns its path when given one, and returns the
:class:`~matplotlib.figure.Figure` when not, for a notebook to show or a script to change
before saving::

    render.plot_trajectory(result, "trajectory.png")      # writes the file, returns its Path
    fig = render.plot_trajectory(result)                  # a Figure; Jupyter shows it inline

The figures are :class:`~matplotlib.figure.Figure` objects with an Agg canvas of their own
(:class:`NotebookFigure`, which IPython and Jupyter show as a PNG whatever the Matplotlib
backend): pyplot never holds them (nothing to close, nothing shown by ``plt.show``), so they
are freed like any object, and drawing one changes no global Matplotlib state.
"""

from __future__ import annotations

import io
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, overload

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import (
    LineCollection,
    PatchCollection,
)
from matplotlib.colors import ListedColormap, to_rgba
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Patch
from matplotlib.ticker import MaxNLocator
from matplotlib.transforms import blended_transform_factory
from PIL import Image

from ...core.modes import MODE_NAMES
from .scene import (
    CONTACT_COLOR,
    DETECTION_COLOR,
    FRAME_TEXT_KEY,
    MODE_COLORS,
    OBSTACLE_COLOR,
    PART_TIME_HATCH,
    ObstacleSpan,
    agent_color,
    camera,
    clearance_horizon,
    draw_obstacles_and_target,
    legend_handles,
    modes_shown,
    obstacle_spans,
    seconds,
)

if TYPE_CHECKING:
    from matplotlib.artist import Artist
    from matplotlib.axes import Axes

    from ..result import Result


TRAJECTORY_MARGIN = 0.03
"""Margin round the data of ``trajectory.png``, as a fraction of the larger side."""

FIT_ABOVE = 2.0
"""``trajectory.png`` keeps its ``figsize`` unless the data are more than this many times
wider than high (or higher than wide); then the short side shrinks to fit the axes."""

TIME_MARKS = 4
"""About this many labelled positions along the path of a moving obstacle."""

PART_TIME_FACE = "#c8c8c8"
"""Face of an obstacle that stood somewhere for only part of the run (hatched)."""

MOVING_FACE = to_rgba(OBSTACLE_COLOR, 0.35)
"""Face of a moving obstacle at its labelled times."""

LABEL_BOX = {"boxstyle": "round,pad=0.15", "facecolor": "white", "edgecolor": "none",
             "alpha": 0.75}
"""Backing of the obstacles' time labels, so that they read over the paths."""

PART_TIME = "obstacle for part of the run"
MOVING = "moving obstacle at labelled times"


class NotebookFigure(Figure):
    """A :class:`~matplotlib.figure.Figure` that IPython and Jupyter show as a PNG
    (``_repr_png_``), also when pyplot's inline backend was never loaded; drawing and
    saving are Matplotlib's own."""

    def _repr_png_(self) -> bytes:
        if not isinstance(self.canvas, FigureCanvasAgg):
            FigureCanvasAgg(self)
        picture = io.BytesIO()
        self.savefig(picture, format="png")
        return picture.getvalue()


@overload
def plot_trajectory(result: Result, path: None = None, *, dpi: int = 120,
                    figsize: tuple[float, float] = (6.0, 6.0)) -> Figure: ...
@overload
def plot_trajectory(result: Result, path: str | Path, *, dpi: int = 120,
                    figsize: tuple[float, float] = (6.0, 6.0)) -> Path: ...
def plot_trajectory(result: Result, path: str | Path | None = None, *, dpi: int = 120,
                    figsize: tuple[float, float] = (6.0, 6.0)) -> Figure | Path:
    """Plot every agent's path with start and end markers, every obstacle the run had at its
    true radius (detection radius dashed) and the target.

    Obstacles that stood all along are filled. One that stood somewhere for part of the run
    (added, removed or moved by a script event) is hatched and labelled with its time
    window (``from t = 5 s``, ``until t = 12 s``, ``t = 5-12 s``). A moving obstacle is
    drawn as its path, dotted, with its circle at a few times, each labelled
    (``t = 20 s``). The axes hold the data (paths, obstacles with their detection radius,
    walls, target) with a small margin at equal aspect; the legend sits below them.

    Parameters
    ----------
    result : Result
    path : str or Path, optional
        PNG file to write. Without it, nothing is written and the figure is returned.
    dpi : int
    figsize : (float, float)
        Width and height in inches. When the data are more than :data:`FIT_ABOVE` times
        wider than high (or higher than wide), the short side shrinks so that the figure
        fits the axes.

    Returns
    -------
    Path or Figure
        ``path`` when given (the figure is then closed), else the figure.

    Examples
    --------
    >>> fig = plot_trajectory(result)                       # doctest: +SKIP
    >>> fig.savefig("paths.svg")                            # doctest: +SKIP
    """
    sc = result.scenario
    fig = NotebookFigure(figsize=figsize, dpi=dpi, layout="constrained")
    ax = fig.add_subplot()
    history = result.obstacle_positions is not None
    draw_obstacles_and_target(ax, sc, circles=not history)
    kinds = _draw_obstacle_history(ax, result) if history else (
        {"obstacle"} if len(sc.obstacle_radii) else set())
    handles: list[Artist] = []
    if sc.n_agents > 20:
        ax.add_collection(LineCollection(result.positions.transpose(1, 0, 2), linewidths=0.5,
                                         colors="#1f77b4", alpha=0.5))
    else:
        for i in range(sc.n_agents):
            is_leader = i == sc.leader
            handles += ax.plot(*result.positions[:, i].T, lw=1.2,
                               color=agent_color(i, sc.leader),
                               label="leader" if is_leader else f"agent {i}")
    handles.append(ax.scatter(*result.positions[0].T, marker="o", s=12, facecolor="none",
                              edgecolor="k", label="start", zorder=3))
    handles.append(ax.scatter(*result.positions[-1].T, marker="s", s=12, color="k",
                              label="end", zorder=3))
    handles += legend_handles(["target"])
    handles += _obstacle_handles(kinds, sc.data["control"]["detection_radius"] > 0,
                                 sc.walls is not None)
    box = camera(result, margin=TRAJECTORY_MARGIN)
    ax.set_xlim(box[0], box[1])
    ax.set_ylim(box[2], box[3])
    ax.set_aspect("equal")
    ax.set_anchor("S")                          # spare room above the title, not in between
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{Path(sc.source).name}: {result.metrics.get('status', '')}")
    fig.legend(handles=handles, loc="outside lower center", fontsize=7, frameon=False,
               ncol=min(len(handles), 5), handlelength=1.8, columnspacing=1.2)
    _fit_figure(fig, ax, box)
    return _finish(fig, path)


def _obstacle_handles(kinds: set[str], detection: bool, walls: bool) -> list[Artist]:
    """Legend entries of the obstacle kinds drawn, of the detection radius and the walls."""
    handles: list[Artist] = []
    if "obstacle" in kinds:
        handles += legend_handles(["obstacle"])
    if PART_TIME in kinds:
        handles.append(Patch(facecolor=PART_TIME_FACE, edgecolor="#333333",
                             hatch=PART_TIME_HATCH, label=PART_TIME))
    if MOVING in kinds:
        handles.append(Line2D([], [], color=OBSTACLE_COLOR, ls=":", marker="o", markersize=7,
                              markerfacecolor=MOVING_FACE, markeredgecolor="#333333",
                              label=MOVING))
    if detection and kinds & {"obstacle", PART_TIME}:        # the rings of standing ones
        handles += legend_handles(["detection radius"])
    if walls:
        handles.append(Patch(facecolor=OBSTACLE_COLOR, edgecolor="#333333", label="wall"))
    return handles


def _window(result: Result, span: ObstacleSpan) -> str:
    """The time window of a span that covers part of the run, as its label says it."""
    begin, end = seconds(result.t[span.first]), seconds(result.t[span.last])
    late, early = span.first > 0, span.last < len(result.t) - 1
    if late and early:
        return f"t = {begin}\u2013{end} s"
    return f"from t = {begin} s" if late else f"until t = {end} s"


def _draw_obstacle_history(ax: Axes, result: Result) -> set[str]:
    """Draw every obstacle of ``result.obstacle_positions`` over the whole run (see
    :func:`plot_trajectory`); return the kinds drawn (legend labels)."""
    detection = result.scenario.data["control"]["detection_radius"]
    whole, kinds, places = [], set(), {}
    for span in obstacle_spans(result):
        if span.center is not None and span.whole_run:
            whole.append(span)
            continue
        if span.center is not None:
            kinds.add(PART_TIME)
            _obstacle_circle(ax, span, span.center, detection, PART_TIME_FACE,
                             hatch=PART_TIME_HATCH)
            below = places.setdefault(span.index, 0) % 2    # a moved one: above, below, ...
            places[span.index] += 1
            ax.annotate(_window(result, span), xy=span.center,
                        xytext=(span.center[0],
                                span.center[1] + (-1.15 if below else 1.15) * span.radius),
                        textcoords="data", ha="center", va="top" if below else "bottom",
                        fontsize=6.5, color="#333333", zorder=6, bbox=LABEL_BOX,
                        gid=f"obstacle {span.index} window")
            continue
        kinds.add(MOVING)
        _draw_moving(ax, result, span)
    if whole:
        kinds.add("obstacle")
        ax.add_collection(PatchCollection([Circle(s.center, s.radius) for s in whole],
                                          facecolor=OBSTACLE_COLOR, edgecolor="#333333",
                                          linewidth=0.8, zorder=2))
        if detection > 0:
            ax.add_collection(PatchCollection(
                [Circle(s.center, s.radius + detection) for s in whole], facecolor="none",
                edgecolor=DETECTION_COLOR, linestyle="--", linewidth=0.8, zorder=2))
    return kinds


def _obstacle_circle(ax: Axes, span: ObstacleSpan, center: np.ndarray, detection: float,
                     face: str | tuple, hatch: str | None = None) -> None:
    """One obstacle circle (a patch with the gid ``obstacle <index>``) and, for a standing
    one, its detection radius dashed."""
    ax.add_patch(Circle(center, span.radius, facecolor=face, edgecolor="#333333",
                        linewidth=0.8, hatch=hatch, zorder=2, gid=f"obstacle {span.index}"))
    if detection > 0 and span.center is not None:
        ax.add_patch(Circle(center, span.radius + detection, facecolor="none",
                            edgecolor=DETECTION_COLOR, linestyle="--", linewidth=0.8,
                            zorder=2))


def _draw_moving(ax: Axes, result: Result, span: ObstacleSpan) -> None:
    """A moving obstacle: its path dotted, its circle at about :data:`TIME_MARKS` round
    times of the span (and where it was added or removed), each labelled beside the path."""
    t = result.t[span.first:span.last + 1]
    track = result.obstacle_positions[span.first:span.last + 1, span.index]
    ax.plot(*track.T, ls=":", lw=1.0, color=OBSTACLE_COLOR, zorder=2)
    ticks = MaxNLocator(nbins=TIME_MARKS, steps=[1, 2, 2.5, 5, 10]).tick_values(t[0], t[-1])
    spacing = ticks[1] - ticks[0] if len(ticks) > 1 else max(t[-1] - t[0], 1.0)
    ends = [(0, "added")] if span.first > 0 else []
    ends += [(len(t) - 1, "removed")] if span.last < len(result.t) - 1 else []
    keep = (ticks >= t[0]) & (ticks <= t[-1])
    for k, _ in ends:                   # room for the marks where it came and went
        keep &= np.abs(ticks - t[k]) > 0.4 * spacing
    marks = [(int(np.argmin(np.abs(t - tick))), "") for tick in ticks[keep]]
    for k, note in sorted(marks + ends):
        _obstacle_circle(ax, span, track[k], 0.0, MOVING_FACE)
        ahead, behind = track[min(k + 1, len(t) - 1)], track[max(k - 1, 0)]
        step = ahead - behind
        norm = float(np.hypot(*step))
        side = np.array([-step[1], step[0]]) / norm if norm > 0 else np.array([0.0, 1.0])
        side = -side if side[1] < 0 or (side[1] == 0 and side[0] < 0) else side
        ha = "left" if side[0] > 0.35 else "right" if side[0] < -0.35 else "center"
        va = "bottom" if side[1] > 0.35 else "center"
        label = f"t = {seconds(t[k])} s" + (f", {note}" if note else "")
        ax.annotate(label, xy=track[k], xytext=track[k] + 1.2 * span.radius * side,
                    textcoords="data", ha=ha, va=va, fontsize=6.5, color="#333333",
                    zorder=6, bbox=LABEL_BOX, gid=f"obstacle {span.index} at t")


def _fit_figure(fig: Figure, ax: Axes, box: tuple[float, float, float, float]) -> None:
    """Shrink the short side of a figure whose data are more than :data:`FIT_ABOVE` times
    wider than high (or higher than wide), so that its axes, at equal aspect, fill the
    room the layout gives them (title, labels and legend keep their size; a narrowed
    figure stays as wide as its title and its legend)."""
    width, height = box[1] - box[0], box[3] - box[2]
    if max(width / height, height / width) <= FIT_ABOVE:
        return
    short = 1 if width > height else 0          # the side that shrinks: 0 width, 1 height
    ax.set_aspect("auto")                       # while measuring: the axes fill the room
    floor = 0.0
    if short == 0:
        legend = fig.legends[0]
        fig.draw_without_rendering()
        floor = (max(legend.get_window_extent().width, ax.title.get_window_extent().width)
                 / fig.dpi + 0.3)
    for _ in range(3):
        fig.draw_without_rendering()
        room = ax.get_position(original=True)
        inches = fig.get_size_inches()
        room_inches = np.array([room.width, room.height]) * inches
        wanted = (room_inches[0] * height / width if short
                  else room_inches[1] * width / height)
        spare = room_inches[short] - wanted
        if abs(spare) < 0.005 or inches[short] - spare < floor:
            inches[short] = max(inches[short] - spare, floor)
            fig.set_size_inches(*inches)
            break
        inches[short] -= spare
        fig.set_size_inches(*inches)
    ax.set_aspect("equal")


@overload
def plot_metrics(result: Result, path: None = None, *, dpi: int = 120) -> Figure: ...
@overload
def plot_metrics(result: Result, path: str | Path, *, dpi: int = 120) -> Path: ...
def plot_metrics(result: Result, path: str | Path | None = None, *,
                 dpi: int = 120) -> Figure | Path:
    """Plot the run's measurements against time on shared axes: formation error, minimum
    clearance (zero line, the measuring horizon labelled on its line, contact episodes
    shaded), speed of every agent, mode timeline. The legends sit to the right of the axes.

    Parameters
    ----------
    result : Result
    path : str or Path, optional
        PNG file to write. Without it, nothing is written and the figure is returned.
    dpi : int

    Returns
    -------
    Path or Figure
        ``path`` when given (the figure is then closed), else the figure.
    """
    sc, t = result.scenario, result.t
    fig = NotebookFigure(figsize=(8, 9), dpi=dpi)
    error_ax, gap_ax, speed_ax, mode_ax = fig.subplots(
        4, 1, sharex=True, gridspec_kw={"height_ratios": [1, 1, 1, 0.8]})
    beside = {"loc": "upper left", "bbox_to_anchor": (1.01, 1.0), "borderaxespad": 0.0,
              "fontsize": 7, "frameon": False, "handlelength": 1.6}

    error_ax.plot(t, result.formation_error, color="k", lw=1.0, label="formation error")
    error_ax.axhline(sc.data["goal"]["formation_tolerance"], color="0.5", ls="--", lw=0.8,
                     label="formation\ntolerance")
    error_ax.set_ylabel("formation error (m)")
    error_ax.legend(**beside)

    gap_ax.plot(t, result.clearance_obstacle, lw=1.0, label="agent-obstacle")
    if sc.n_agents > 1:
        gap_ax.plot(t, result.clearance_agents, lw=1.0, label="agent-agent")
    if result.clearance_walls is not None:
        gap_ax.plot(t, result.clearance_walls, lw=1.0, label="agent-wall")
    gap_ax.axhline(0.0, color="k", lw=0.8)
    end = t[-1]
    spans = [(c.begin, (end if math.isnan(c.end) else c.end) - c.begin)
             for c in result.contacts]
    if spans:
        gap_ax.broken_barh(spans, (0, 1), transform=gap_ax.get_xaxis_transform(),
                           color=CONTACT_COLOR, alpha=0.3, label="contact")
    horizon = clearance_horizon(sc)
    if math.isfinite(horizon):
        _label_horizon(gap_ax, horizon)
    gap_ax.set_ylabel("min clearance (m)")
    gap_ax.legend(**beside)

    speed = np.linalg.norm(result.velocities, axis=2)
    if sc.n_agents > 20:
        lines = np.stack([np.broadcast_to(t, speed.T.shape), speed.T], axis=-1)
        speed_ax.add_collection(LineCollection(lines, linewidths=0.4, colors="0.6", alpha=0.5))
        speed_ax.plot(t, speed.mean(axis=1), color="k", lw=1.0, label="mean")
        speed_ax.autoscale_view()
    else:
        for i in range(sc.n_agents):
            speed_ax.plot(t, speed[:, i], lw=1.0, color=agent_color(i, sc.leader),
                          label="leader" if i == sc.leader else f"agent {i}")
    speed_ax.set_ylabel("speed (m/s)")
    speed_ax.legend(**beside, ncol=math.ceil(min(sc.n_agents, 20) / 10),
                    labelspacing=0.3, columnspacing=1.0)

    modes = ListedColormap([MODE_COLORS[m] for m in sorted(MODE_COLORS)])
    mode_ax.imshow(result.modes.T, aspect="auto", interpolation="nearest", cmap=modes,
                   vmin=-0.5, vmax=len(MODE_COLORS) - 0.5, origin="lower",
                   extent=(t[0], t[-1] if len(t) > 1 else t[0] + 1, -0.5, sc.n_agents - 0.5))
    mode_ax.set_ylabel("agent")
    mode_ax.set_xlabel("t (s)")
    mode_ax.legend(handles=[Line2D([], [], color=MODE_COLORS[m], lw=6, label=MODE_NAMES[m])
                            for m in modes_shown(result)], **beside)
    error_ax.set_title(f"{Path(sc.source).name}: {result.metrics.get('status', '')}")
    fig.align_ylabels()
    fig.tight_layout()
    return _finish(fig, path)


def _label_horizon(ax: Axes, horizon: float) -> None:
    """The clearance horizon as a dotted line with its meaning written on it, and room
    above it for the words (a curve on the line is a gap of at least the horizon)."""
    ax.axhline(horizon, color="0.45", ls=":", lw=1.0, gid="horizon")
    low, high = ax.get_ylim()
    ax.set_ylim(low, max(high, horizon + 0.16 * (horizon - low)))
    words = (f"clearance horizon {horizon:g} m: a curve on this line means "
             f"\u2265 {horizon:g} m (larger gaps are not measured)")
    ax.text(0.005, horizon, words, transform=blended_transform_factory(ax.transAxes, ax.transData),
            ha="left", va="bottom", fontsize=7, color="0.3", gid="horizon label")


@overload
def contact_sheet(images: Sequence[str | Path], captions: Sequence[str], path: None = None, *,
                  columns: int = 5, panel: float = 3.2, dpi: int = 150) -> Figure: ...
@overload
def contact_sheet(images: Sequence[str | Path], captions: Sequence[str], path: str | Path, *,
                  columns: int = 5, panel: float = 3.2, dpi: int = 150) -> Path: ...
def contact_sheet(images: Sequence[str | Path], captions: Sequence[str],
                  path: str | Path | None = None, *, columns: int = 5,
                  panel: float = 3.2, dpi: int = 150) -> Figure | Path:
    """Put PNG images side by side, each under its caption, in one picture.

    Frames pmform drew (see :class:`~pmform.output.render.FrameRenderer`) are cropped to
    their map, so that the caption is each panel's one title, and their legends become one
    legend below the sheet. The grid is chosen from the count: at most ``columns`` panels a
    row, the rows as even as they can be, and a shorter last row centred, so no slot is
    left empty.

    Parameters
    ----------
    images : list of str or Path
    captions : list of str
        One for each image.
    path : str or Path, optional
        PNG file to write. Without it, nothing is written and the figure is returned.
    columns : int
        Most panels per row.
    panel : float
        Width of one panel in inches.
    dpi : int

    Returns
    -------
    Path or Figure
        ``path`` when given (the figure is then closed), else the figure.
    """
    if len(images) != len(captions) or not images:
        raise ValueError(f"{len(images)} images and {len(captions)} captions: expected "
                         "as many captions as images, and at least one")
    pictures, legend = [], []
    for image in images:
        with Image.open(image) as picture:
            layout = _frame_layout(picture)
            rgb = picture.convert("RGB")
        if layout is not None:
            rgb = rgb.crop(tuple(layout["map"]))
            legend += [label for label in layout["legend"] if label not in legend]
        pictures.append(np.asarray(rgb))
    count = len(pictures)
    per_row = max(1, min(columns, count))
    rows = math.ceil(count / per_row)
    per_row = math.ceil(count / rows)
    below = 0.35 if legend else 0.0
    height = rows * (panel + 0.35) + below
    fig = NotebookFigure(figsize=(per_row * panel, height), dpi=dpi)
    grid = fig.add_gridspec(rows, 2 * per_row)
    for number, (picture, caption) in enumerate(zip(pictures, captions, strict=True)):
        row, column = divmod(number, per_row)
        first = per_row - min(per_row, count - row * per_row) + 2 * column   # centred
        ax = fig.add_subplot(grid[row, first:first + 2])
        ax.set_axis_off()
        ax.imshow(picture, interpolation="antialiased")
        ax.set_title(caption, fontsize=10)
    if legend:
        handles = legend_handles(legend)
        fig.legend(handles=handles, loc="lower center", ncol=len(handles), frameon=False,
                   fontsize=9, handlelength=1.5, columnspacing=1.4)
    fig.tight_layout(pad=0.4, rect=(0.0, below / height, 1.0, 1.0))
    return _finish(fig, path)


def _frame_layout(picture: Image.Image) -> dict | None:
    """The layout a pmform frame carries (see :data:`FRAME_TEXT_KEY`), or None for any
    other image."""
    text = picture.info.get(FRAME_TEXT_KEY)
    if not isinstance(text, str):
        return None
    try:
        layout = json.loads(text)
        box = [int(v) for v in layout["map"]]
        labels = [str(label) for label in layout["legend"]]
    except (ValueError, TypeError, KeyError):
        return None
    width, height = picture.size
    if len(box) != 4 or not (0 <= box[0] < box[2] <= width and 0 <= box[1] < box[3] <= height):
        return None
    return {"map": box, "legend": labels}


def _finish(fig: Figure, path: str | Path | None) -> Figure | Path:
    """Give a finished figure an Agg canvas; write it to ``path`` and close it (returning
    the path), or return it when there is no path."""
    if path is None:
        FigureCanvasAgg(fig)
        return fig
    _save_figure(fig, path)
    fig.clear()             # closed: pyplot never held it, so nothing else refers to it
    return Path(path)


def _save_figure(fig: Figure, path: str | Path) -> None:
    """Write a figure as a PNG without the software tag, so equal figures are equal files."""
    FigureCanvasAgg(fig)
    fig.savefig(path, metadata={"Software": None})
