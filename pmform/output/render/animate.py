"""An animation of a run for a notebook: :func:`animate` returns a Matplotlib
:class:`~matplotlib.animation.FuncAnimation` of the agents, the obstacles and the paths so
far, drawn from a Result's arrays with the helpers of :mod:`~pmform.output.render.scene`.

For files (frames, GIF, MP4) use :func:`~pmform.output.render.render_frames` and
:func:`~pmform.output.render.write_video`, which are faster and byte-identical between runs.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.animation import FuncAnimation
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import EllipseCollection, LineCollection
from matplotlib.colors import to_rgba_array
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from ...core.modes import MODE_NAMES
from .scene import (
    BACKGROUND,
    CONTACT_COLOR,
    MODE_COLORS,
    OBSTACLE_COLOR,
    agent_color,
    camera,
    draw_obstacles_and_target,
    modes_shown,
    potential_image,
)

if TYPE_CHECKING:
    from matplotlib.artist import Artist

    from ..result import Result


FRAMES = 60
"""About this many frames when :func:`animate` is given no ``every``."""

TRAIL_POINTS = 200
"""Largest number of points of each agent's path drawn in a frame."""


def animation_samples(n_samples: int, every: int) -> list[int]:
    """The recorded samples an animation shows: 0, K, 2K, ... and the last sample.

    Parameters
    ----------
    n_samples : int
        Length of ``result.t``.
    every : int
        K >= 1.

    Returns
    -------
    list of int
    """
    if isinstance(every, bool) or not isinstance(every, int | np.integer) or every < 1:
        raise ValueError(f"every = {every!r}: expected an integer >= 1")
    samples = list(range(0, n_samples, int(every)))
    if samples and samples[-1] != n_samples - 1:
        samples.append(n_samples - 1)
    return samples


def animate(result: Result, every: int | None = None, *, fps: float = 10.0,
            figsize: tuple[float, float] = (5.0, 5.0), dpi: float = 80.0,
            heatmap: bool = False, repeat: bool = True) -> FuncAnimation:
    """An animation of the run: agents at their true radius coloured by mode, the obstacles
    (where they are, for moving ones), every agent's path so far, contacts that have begun,
    the target, and the time.

    The figure is not registered with pyplot (nothing to close, nothing shown by
    ``plt.show``); show the animation in a Jupyter notebook as JavaScript frames::

        from IPython.display import HTML
        anim = pmform.render.animate(result, every=200, fps=10)
        HTML(anim.to_jshtml())

    or write it with ``anim.save("run.gif", writer="pillow")``. Every frame is embedded in
    the notebook as a PNG (about 20 kB each at the default size), so keep the frames to a
    few hundred at most: raise ``every`` for a long run.

    Parameters
    ----------
    result : Result
    every : int, optional
        Frame f shows recorded sample ``f * every``; the last sample ends the animation
        (see :func:`animation_samples`). Default: about :data:`FRAMES` frames.
    fps : float
        Frames per second when played.
    figsize : (float, float)
        Width and height in inches.
    dpi : float
    heatmap : bool
        Draw a faint heat map of the total potential underneath.
    repeat : bool
        Play in a loop.

    Returns
    -------
    matplotlib.animation.FuncAnimation
        Its figure already shows the first frame.

    Raises
    ------
    ValueError
        When ``every`` is not an integer >= 1 or ``fps`` is not positive.
    """
    if not (isinstance(fps, int | float) and math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps = {fps!r}: expected a positive number")
    n_samples = len(result.t)
    if every is None:
        every = max(1, math.ceil(n_samples / FRAMES))
    samples = animation_samples(n_samples, every)
    draw = _Drawing(result, figsize, dpi, heatmap)
    draw(samples[0])
    return FuncAnimation(draw.figure, draw, frames=samples, interval=1000.0 / fps,
                         repeat=repeat, blit=False, cache_frame_data=False)


class _Drawing:
    """The figure of an animation and the function that moves it to a recorded sample."""

    def __init__(self, result: Result, figsize: tuple[float, float], dpi: float,
                 heatmap: bool) -> None:
        self.result = result
        sc = result.scenario
        self.figure = fig = Figure(figsize=figsize, dpi=dpi, facecolor=BACKGROUND)
        FigureCanvasAgg(fig)
        self.axes = ax = fig.add_subplot()
        box = camera(result)
        ax.set_xlim(box[0], box[1])
        ax.set_ylim(box[2], box[3])
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        if heatmap:
            ax.imshow(potential_image(result, box), extent=box, origin="lower",
                      cmap="viridis", alpha=0.22, interpolation="bilinear", zorder=0)
        moving = result.obstacle_positions is not None
        draw_obstacles_and_target(ax, sc, circles=not moving)

        n = sc.n_agents
        colors = ([agent_color(i, sc.leader) for i in range(n)] if n <= 20
                  else ["#1f77b4"] * n)
        self.paths = LineCollection([], colors=colors, linewidths=1.0 if n <= 20 else 0.5,
                                    alpha=0.8 if n <= 20 else 0.4, zorder=3)
        ax.add_collection(self.paths)
        self.palette = to_rgba_array([MODE_COLORS[m] for m in sorted(MODE_COLORS)])
        size = 2 * np.asarray(sc.radius, dtype=float) * np.ones(n)
        self.agents = EllipseCollection(size, size, 0.0, units="xy",
                                        offsets=result.positions[0],
                                        offset_transform=ax.transData, edgecolors="k",
                                        linewidths=0.5, zorder=5)
        ax.add_collection(self.agents)
        self.obstacles = None
        if moving:
            size = 2 * np.asarray(result.obstacle_radii, dtype=float)
            self.obstacles = EllipseCollection(size, size, 0.0, units="xy",
                                               offsets=np.zeros((len(size), 2)),
                                               offset_transform=ax.transData,
                                               facecolors=OBSTACLE_COLOR,
                                               edgecolors="#333333", linewidths=0.8,
                                               zorder=2)
            ax.add_collection(self.obstacles)
        self.contacts = ax.scatter(np.empty(0), np.empty(0), marker="x", s=30,
                                   color=CONTACT_COLOR, linewidths=1.2, zorder=7)
        self.contact_begin = np.array([c.begin for c in result.contacts], dtype=float)
        self.contact_xy = np.array([(c.x, c.y) for c in result.contacts],
                                   dtype=float).reshape(-1, 2)
        handles = [Line2D([], [], marker="o", linestyle="", markersize=6,
                          markerfacecolor=MODE_COLORS[m], markeredgecolor="k",
                          label=MODE_NAMES[m]) for m in modes_shown(result)]
        ax.legend(handles=handles, loc="upper left", fontsize=7)
        self.title = ax.set_title("", fontsize=9)
        self.status = str(result.metrics.get("status", ""))
        fig.tight_layout()

    def __call__(self, k: int) -> list[Artist]:
        """Show recorded sample ``k``; return the artists that changed."""
        r = self.result
        picks = np.unique(np.linspace(0, k, min(k + 1, TRAIL_POINTS)).round().astype(int))
        self.paths.set_segments(list(r.positions[picks].transpose(1, 0, 2)))
        self.agents.set_offsets(r.positions[k])
        self.agents.set_facecolor(self.palette[r.modes[k]])
        changed: list[Artist] = [self.paths, self.agents, self.contacts, self.title]
        if self.obstacles is not None:      # absent ones (nan) are put far out of view
            self.obstacles.set_offsets(np.nan_to_num(r.obstacle_positions[k], nan=1e12))
            changed.append(self.obstacles)
        begun = self.contact_begin <= r.t[k]
        self.contacts.set_offsets(self.contact_xy[begun])
        self.title.set_text(f"{Path(r.scenario.source).name}: t = {r.t[k]:.2f} s"
                            f"   contacts {int(np.count_nonzero(begun))}"
                            + (f"   ({self.status})" if k == len(r.t) - 1 else ""))
        return changed
