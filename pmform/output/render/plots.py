"""The summary plots of every run folder (``trajectory.png``, ``metrics.png``) and the
contact sheet of several frames.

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
import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, overload

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import (
    LineCollection,
)
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from PIL import Image

from ...core.modes import MODE_NAMES
from .scene import (
    CONTACT_COLOR,
    MODE_COLORS,
    OBSTACLE_COLOR,
    agent_color,
    camera,
    clearance_horizon,
    draw_obstacles_and_target,
    modes_shown,
)

if TYPE_CHECKING:

    from ..result import Result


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
    """Plot every agent's path with start and end markers, the obstacles at their true radius
    (detection radius dashed) and the target.

    Parameters
    ----------
    result : Result
    path : str or Path, optional
        PNG file to write. Without it, nothing is written and the figure is returned.
    dpi : int
    figsize : (float, float)
        Width and height in inches.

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
    fig = NotebookFigure(figsize=figsize, dpi=dpi)
    ax = fig.add_subplot()
    draw_obstacles_and_target(ax, sc)
    if result.obstacle_positions is not None:          # where moving obstacles went
        for track in result.obstacle_positions.transpose(1, 0, 2):
            ax.plot(*track.T, ls=":", lw=1.0, color=OBSTACLE_COLOR)
    many = sc.n_agents > 20
    if many:
        ax.add_collection(LineCollection(result.positions.transpose(1, 0, 2), linewidths=0.5,
                                         colors="#1f77b4", alpha=0.5))
    else:
        for i in range(sc.n_agents):
            is_leader = i == sc.leader
            ax.plot(*result.positions[:, i].T, lw=1.2, color=agent_color(i, sc.leader),
                    label="leader" if is_leader else f"agent {i}")
    ax.scatter(*result.positions[0].T, marker="o", s=12, facecolor="none", edgecolor="k",
               label="start", zorder=3)
    ax.scatter(*result.positions[-1].T, marker="s", s=12, color="k", label="end", zorder=3)
    xmin, xmax, ymin, ymax = camera(result)
    ax.set_xlim(xmin, xmax)
    ax.set_ylim(ymin, ymax)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{Path(sc.source).name}: {result.metrics.get('status', '')}")
    ax.legend(loc="upper left", fontsize=7)
    fig.tight_layout()
    return _finish(fig, path)


@overload
def plot_metrics(result: Result, path: None = None, *, dpi: int = 120) -> Figure: ...
@overload
def plot_metrics(result: Result, path: str | Path, *, dpi: int = 120) -> Path: ...
def plot_metrics(result: Result, path: str | Path | None = None, *,
                 dpi: int = 120) -> Figure | Path:
    """Plot the run's measurements against time on shared axes: formation error, minimum
    clearance (zero line, contact episodes shaded), speed of every agent, mode timeline.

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

    error_ax.plot(t, result.formation_error, color="k", lw=1.0)
    error_ax.axhline(sc.data["goal"]["formation_tolerance"], color="0.5", ls="--", lw=0.8,
                     label="formation tolerance")
    error_ax.set_ylabel("formation error (m)")
    error_ax.legend(loc="upper right", fontsize=7)

    gap_ax.plot(t, result.clearance_obstacle, lw=1.0, label="agent-obstacle")
    if sc.n_agents > 1:
        gap_ax.plot(t, result.clearance_agents, lw=1.0, label="agent-agent")
    if result.clearance_walls is not None:
        gap_ax.plot(t, result.clearance_walls, lw=1.0, label="agent-wall")
    gap_ax.axhline(0.0, color="k", lw=0.8)
    horizon = clearance_horizon(sc)
    if math.isfinite(horizon):
        gap_ax.axhline(horizon, color="0.5", ls=":", lw=0.8,
                       label="horizon (larger gaps are not measured)")
    end = t[-1]
    spans = [(c.begin, (end if math.isnan(c.end) else c.end) - c.begin)
             for c in result.contacts]
    if spans:
        gap_ax.broken_barh(spans, (0, 1), transform=gap_ax.get_xaxis_transform(),
                           color=CONTACT_COLOR, alpha=0.3, label="contact")
    gap_ax.set_ylabel("min clearance (m)")
    gap_ax.legend(loc="upper right", fontsize=7)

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
    speed_ax.legend(loc="upper right", fontsize=7, ncol=2)

    modes = ListedColormap([MODE_COLORS[m] for m in sorted(MODE_COLORS)])
    mode_ax.imshow(result.modes.T, aspect="auto", interpolation="nearest", cmap=modes,
                   vmin=-0.5, vmax=len(MODE_COLORS) - 0.5, origin="lower",
                   extent=(t[0], t[-1] if len(t) > 1 else t[0] + 1, -0.5, sc.n_agents - 0.5))
    mode_ax.set_ylabel("agent")
    mode_ax.set_xlabel("t (s)")
    mode_ax.legend(handles=[Line2D([], [], color=MODE_COLORS[m], lw=6, label=MODE_NAMES[m])
                            for m in modes_shown(result)],
                   loc="upper right", fontsize=7, ncol=4)
    error_ax.set_title(f"{Path(sc.source).name}: {result.metrics.get('status', '')}")
    fig.align_ylabels()
    fig.tight_layout()
    return _finish(fig, path)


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

    Parameters
    ----------
    images : list of str or Path
    captions : list of str
    path : str or Path, optional
        PNG file to write. Without it, nothing is written and the figure is returned.
    columns : int
        Panels per row.
    panel : float
        Width of one panel in inches.
    dpi : int

    Returns
    -------
    Path or Figure
        ``path`` when given (the figure is then closed), else the figure.
    """
    rows = math.ceil(len(images) / columns)
    fig = NotebookFigure(figsize=(columns * panel, rows * (panel + 0.35)), dpi=dpi)
    axes = np.atleast_1d(fig.subplots(rows, columns, squeeze=False)).ravel()
    for ax in axes:
        ax.set_axis_off()
    for ax, image, caption in zip(axes[:len(images)], images, captions, strict=True):
        with Image.open(image) as picture:
            ax.imshow(np.asarray(picture.convert("RGB")), interpolation="antialiased")
        ax.set_title(caption, fontsize=9)
    fig.tight_layout(pad=0.4)
    return _finish(fig, path)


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
