"""Frames of a run: :class:`FrameRenderer` draws one recorded sample over a static
picture kept as a pixel buffer; :func:`render_frames` writes every K-th sample as
``frame_00000.png...``, in chunks handed to worker processes."""

from __future__ import annotations

import dataclasses
import json
import math
import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

from .png import encode_png
from .scene import (
    AXES_RECT,
    BACKGROUND,
    COLORBAR_RECT,
    CONTACT_COLOR,
    DETECTION_COLOR,
    FRAME_TEXT_KEY,
    HEATMAP_AXES_RECT,
    LEADER_AVOIDING,
    MODE_COLORS,
    OBSTACLE_COLOR,
    TRAIL_COLOR,
    FrameStyle,
    arrow_paths,
    camera,
    clearance_horizon,
    draw_obstacles_and_target,
    edge_arrows,
    fit_aspect,
    graph_edges,
    leader_avoids,
    legend_handles,
    modes_shown,
    potential_image,
    segment_paths,
)

matplotlib.use("Agg")
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import (
    EllipseCollection,
    LineCollection,
    PolyCollection,
)
from matplotlib.colors import to_rgba_array
from matplotlib.figure import Figure
from matplotlib.font_manager import FontProperties
from matplotlib.patches import PathPatch
from matplotlib.path import Path as MplPath
from matplotlib.textpath import TextPath
from matplotlib.transforms import IdentityTransform
from tqdm import tqdm

from ...core.modes import AVOIDING, LEADER, MODE_NAMES
from ..folders import write_folder

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from ..result import Result


PROGRESS_ABOVE = 8
"""Renders of more frames than this show a progress bar (when asked to)."""

LEADER_RING_WIDTH = 2.0
"""Width (points) of the avoiding-orange ring drawn round the leader while it avoids."""


class _HeaderLine:
    """A line of monospace text at the left of a frame, its top at ``top`` (a fraction of
    the height), drawn as a filled path.

    A path costs about half of what a ``Text`` artist costs to draw again every frame (no
    glyph bitmaps are laid out and rasterised); at these sizes the two look alike.
    """

    def __init__(self, fig: Figure, *, top: float, fontsize: float,
                 weight: str = "normal") -> None:
        width, height = fig.canvas.get_width_height()
        self.size = fontsize * fig.dpi / 72                  # pixels
        self.origin = (0.01 * width, top * height - 0.8 * self.size)     # baseline, left
        self.font = FontProperties(family="monospace", weight=weight)
        self.patch = PathPatch(MplPath(np.zeros((1, 2))), transform=IdentityTransform(),
                               facecolor="k", edgecolor="none")
        fig.add_artist(self.patch)

    def show(self, text: str) -> None:
        self.patch.set_path(TextPath(self.origin, text, size=self.size, prop=self.font))


class FrameRenderer:
    """Draws frames of one run into one reused figure.

    Parameters
    ----------
    result : Result
    style : FrameStyle, optional
    graph : bool, optional
        Draw the communication graph's arrows; default: as ``style.graph`` says.

    Attributes
    ----------
    colorbar : Colorbar or None
        The heat map's colour bar (None without the heat map).
    map_box : (int, int, int, int)
        Pixel box (left, top, right, bottom) of the map with its ticks, labels and colour
        bar.
    legend_labels : list of str
        The legend's entries.

    Examples
    --------
    >>> renderer = FrameRenderer(result)                      # doctest: +SKIP
    >>> renderer.save(len(result.t) - 1, "last.png")          # doctest: +SKIP
    """

    def __init__(self, result: Result, style: FrameStyle | None = None, *,
                 graph: bool | None = None) -> None:
        self.result = result
        style = style or FrameStyle()
        if graph is not None:
            style = dataclasses.replace(style, graph=graph)
        self.style = style
        sc = result.scenario
        width, height = style.size
        dpi = style.dpi or min(width, height) / 8
        self.figure = fig = Figure(figsize=(width / dpi, height / dpi), dpi=dpi,
                                   facecolor=BACKGROUND)
        self.canvas = FigureCanvasAgg(fig)
        rect = HEATMAP_AXES_RECT if style.heatmap else AXES_RECT
        self.axes = ax = fig.add_axes(rect)
        box = fit_aspect(camera(result), rect[2] * width, rect[3] * height)
        ax.set_xlim(box[0], box[1])
        ax.set_ylim(box[2], box[3])
        ax.set_aspect("equal", adjustable="box")
        ax.set_facecolor(BACKGROUND)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        self.colorbar = None
        if style.heatmap:
            heat = ax.imshow(potential_image(result, box), extent=box, origin="lower",
                             cmap="viridis", alpha=0.22, interpolation="bilinear", zorder=0)
            self.colorbar = fig.colorbar(heat, cax=fig.add_axes(COLORBAR_RECT))
            self.colorbar.set_label("potential  ln(1 + U)", fontsize=8, labelpad=2)
            self.colorbar.ax.tick_params(labelsize=7, length=2, pad=1)
            self.colorbar.outline.set_linewidth(0.5)
        moving = result.obstacle_positions is not None
        draw_obstacles_and_target(ax, sc, circles=not moving)
        self.legend_labels = self._legend()

        self._palette = to_rgba_array([MODE_COLORS[m] for m in sorted(MODE_COLORS)])
        self._radius = np.asarray(sc.radius, dtype=float)
        metre = rect[2] * width / (box[1] - box[0])                      # pixels per metre
        agent_points = 2 * float(np.median(self._radius)) * metre * 72 / dpi
        self._pixel = 1.0 / metre
        self._leader = sc.leader

        self._trails = PolyCollection([], closed=False, facecolors="none", linewidths=1.6,
                                      zorder=3)
        self._receivers, self._senders, self._edge_total = graph_edges(
            sc.adjacency, style.max_edges if style.graph else 0)
        crowded = len(self._receivers) > 200
        edge_color = to_rgba_array("#555555", alpha=0.3 if crowded else 0.7)[0]
        self._graph = PolyCollection([], closed=False, zorder=4,
                                     facecolors=[(0, 0, 0, 0), edge_color],
                                     edgecolors=[edge_color, (0, 0, 0, 0)],
                                     linewidths=[0.5 if crowded else 1.0, 0.0])
        self._graph.set_gid("graph")
        self._agents = EllipseCollection(2 * self._radius, 2 * self._radius, 0.0, units="xy",
                                         offsets=result.positions[0],
                                         offset_transform=ax.transData,
                                         edgecolors="k", linewidths=0.6, zorder=5)
        self._agents.set_gid("agents")
        self._headings = None
        if result.headings is not None:     # unicycle robots: a line from centre to rim
            self._headings = LineCollection([], colors="k", linewidths=1.2, zorder=5.5)
            self._headings.set_gid("headings")
        self._leader_ring = ax.scatter([], [], marker="o", s=max(agent_points + 5, 10.0) ** 2,
                                       facecolor="none", edgecolor=MODE_COLORS[AVOIDING],
                                       linewidths=LEADER_RING_WIDTH, zorder=6)
        self._leader_ring.set_gid(LEADER_AVOIDING)
        ring = max(1.6 * agent_points, 6.0) ** 2
        self._contacts_past = ax.scatter([], [], marker="x", s=0.4 * ring, color=CONTACT_COLOR,
                                         alpha=0.35, linewidths=1.0, zorder=7)
        self._contacts_now = ax.scatter([], [], marker="o", s=ring, facecolor="none",
                                        edgecolor=CONTACT_COLOR, linewidths=2.0, zorder=7)
        self._obstacles = self._detection = None
        if moving:                          # obstacles that move or come and go, per frame
            size = 2 * result.obstacle_radii
            self._obstacles = EllipseCollection(size, size, 0.0, units="xy",
                                                offsets=np.zeros((len(size), 2)),
                                                offset_transform=ax.transData,
                                                facecolors=OBSTACLE_COLOR,
                                                edgecolors="#333333", linewidths=0.8, zorder=2)
            self._obstacles.set_gid("obstacles")
            detection = sc.data["control"]["detection_radius"]
            if detection > 0:               # their detection radius, as the standing ones'
                reach = size + 2 * detection
                self._detection = EllipseCollection(reach, reach, 0.0, units="xy",
                                                    offsets=np.zeros((len(size), 2)),
                                                    offset_transform=ax.transData,
                                                    facecolors="none",
                                                    edgecolors=DETECTION_COLOR,
                                                    linestyles="--", linewidths=0.8, zorder=2)
                self._detection.set_gid("detection")
        for collection in (self._trails, self._graph, self._agents, self._headings,
                           self._obstacles, self._detection):
            if collection is not None:
                ax.add_collection(collection)
        self._clock = _HeaderLine(fig, top=0.985, fontsize=11, weight="bold")
        self._status = _HeaderLine(fig, top=0.95, fontsize=9)
        self._dynamic = [self._trails, self._graph, self._agents, self._leader_ring,
                         self._contacts_past, self._contacts_now, self._clock.patch,
                         self._status.patch]
        self._dynamic[:0] = [c for c in (self._detection, self._obstacles) if c is not None]
        if self._headings is not None:
            self._dynamic.insert(self._dynamic.index(self._agents) + 1, self._headings)
        for artist in self._dynamic:
            artist.set_animated(True)

        contacts = result.contacts
        self._contact_begin = np.array([c.begin for c in contacts], dtype=float)
        self._contact_end = np.array([np.inf if math.isnan(c.end) else c.end
                                      for c in contacts], dtype=float)
        self._contact_xy = np.array([(c.x, c.y) for c in contacts], dtype=float).reshape(-1, 2)

        self.canvas.draw()
        self._background = self.canvas.copy_from_bbox(fig.bbox)
        self.map_box = self._map_box()

    def _legend(self) -> list[str]:
        """Draw the legend below the map; return its entries."""
        labels = [MODE_NAMES[m] for m in modes_shown(self.result)]
        if leader_avoids(self.result):
            labels.append(LEADER_AVOIDING)
        labels += ["contact", "target", "obstacle"]
        sc = self.result.scenario
        if sc.data["control"]["detection_radius"] > 0 and (
                len(sc.obstacle_radii) or self.result.obstacle_positions is not None):
            labels.append("detection radius")
        handles = legend_handles(labels)
        self.figure.legend(handles=handles, loc="lower center", ncol=len(handles),
                           frameon=False, fontsize=8, handlelength=1.5, columnspacing=1.2)
        return labels

    def _map_box(self) -> tuple[int, int, int, int]:
        """Pixel box (left, top, right, bottom; rows from the top) of the map with its tick
        labels, axis labels and colour bar: the frame without its header and legend."""
        renderer = self.canvas.get_renderer()
        boxes = [self.axes.get_tightbbox(renderer)]
        if self.colorbar is not None:
            boxes.append(self.colorbar.ax.get_tightbbox(renderer))
        width, height = self.canvas.get_width_height()
        x0 = min(b.x0 for b in boxes) - 2
        x1 = max(b.x1 for b in boxes) + 2
        y0 = min(b.y0 for b in boxes) - 2
        y1 = max(b.y1 for b in boxes) + 2
        return (max(0, math.floor(x0)), max(0, math.floor(height - y1)),
                min(width, math.ceil(x1)), min(height, math.ceil(height - y0)))

    def layout(self) -> str:
        """The frame's layout as the JSON text every PNG frame carries (see
        :data:`FRAME_TEXT_KEY`)."""
        return json.dumps({"map": list(self.map_box), "legend": self.legend_labels},
                          separators=(",", ":"))

    def _graph_paths(
        self, k: int,
    ) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
        r = float(np.min(self._radius))
        tail, vector = edge_arrows(self.result.positions[k], self._radius, self._receivers,
                                   self._senders, shift=0.25 * r)
        head = max(1.2 * r, 5 * self._pixel)
        return arrow_paths(tail, vector, head_length=head, head_width=0.75 * head)

    def _trail_paths(self, k: int) -> tuple[list[np.ndarray], list[np.ndarray], np.ndarray]:
        """One path per age step of the trails over the last ``style.trail`` seconds before
        sample ``k``, and their colours, fading with age."""
        t, style = self.result.t, self.style
        first = int(np.searchsorted(t, t[k] - style.trail)) if style.trail > 0 else k
        if first >= k:
            return [], [], np.empty((0, 4))
        picks = np.unique(np.linspace(first, k, style.trail_points + 1).round().astype(int))
        path = self.result.positions[picks]                      # (P, N, 2)
        verts, codes = zip(*(segment_paths(a, b) for a, b in zip(path[:-1], path[1:],
                                                                strict=True)), strict=True)
        age = (t[k] - t[picks[1:]]) / style.trail
        colors = np.tile(to_rgba_array(TRAIL_COLOR), (len(age), 1))
        colors[:, 3] = 0.9 * (1.0 - np.clip(age, 0.0, 1.0))
        return list(verts), list(codes), colors

    def _status_line(self, k: int, contacts_so_far: int) -> str:
        r = self.result
        gap = min(r.clearance_obstacle[k], r.clearance_agents[k])
        horizon = clearance_horizon(r.scenario)
        shown = f">= {horizon:.2f}" if gap >= horizon else f"{gap:.2f}"
        avoiding = int(np.count_nonzero(r.modes[k] == AVOIDING))
        return (f"formation error {r.formation_error[k]:.2f} m | min clearance {shown} m | "
                f"contacts {contacts_so_far} | avoiding {avoiding}")

    def draw(self, k: int, *, since: int | None = None, title: str | None = None) -> None:
        """Draw the frame of sample ``k``.

        Parameters
        ----------
        k : int
            Index into ``result.t``.
        since : int, optional
            Sample of the previous frame: contact episodes that touched any time in
            ``(t[since], t[k]]`` are marked as happening, so that a contact shorter than the
            frame interval still shows. Default ``k`` (only contacts ongoing at ``t[k]``).
        title : str, optional
            Words shown after the time.
        """
        r = self.result
        t = r.t[k]
        t_since = r.t[k if since is None else since]
        verts, codes, colors = self._trail_paths(k)
        self._trails.set_verts_and_codes(verts, codes)
        self._trails.set_edgecolor(colors)
        if len(self._receivers):
            shafts, heads = self._graph_paths(k)
            self._graph.set_verts_and_codes([shafts[0], heads[0]], [shafts[1], heads[1]])
        self._agents.set_offsets(r.positions[k])
        if self._headings is not None:
            self._headings.set_segments(heading_segments(r.positions[k], r.headings[k],
                                                         self._radius))
        if self._obstacles is not None:     # absent ones (nan) are put far out of view
            where = np.nan_to_num(r.obstacle_positions[k], nan=1e12)
            self._obstacles.set_offsets(where)
            if self._detection is not None:
                self._detection.set_offsets(where)
        self._color_agents(r.modes[k], r.positions[k])
        begun = self._contact_begin <= t
        now = begun & (self._contact_end >= t_since)
        self._contacts_now.set_offsets(self._contact_xy[now])
        self._contacts_past.set_offsets(self._contact_xy[begun & ~now])
        words = [f"t = {t:.2f} s"] + ([title] if title else [])
        if self.style.graph and len(self._receivers) < self._edge_total:
            words.append(f"(graph: {len(self._receivers)} of {self._edge_total} edges drawn)")
        self._clock.show("   ".join(words))
        self._status.show(self._status_line(k, int(np.count_nonzero(begun))))

        self.canvas.restore_region(self._background)
        for artist in self._dynamic:
            self.figure.draw_artist(artist)

    def _color_agents(self, modes: np.ndarray, x: np.ndarray) -> None:
        """Faces by mode, except that the leader keeps the leader's red while it avoids,
        with an avoiding-orange ring round it."""
        faces = self._palette[modes]
        leader = self._leader
        avoiding = leader is not None and modes[leader] == AVOIDING
        if avoiding:
            faces[leader] = self._palette[LEADER]
        self._leader_ring.set_offsets(x[[leader]] if avoiding else np.empty((0, 2)))
        self._agents.set_facecolor(faces)

    def image(self) -> np.ndarray:
        """The frame last drawn, as a ``(height, width, 3)`` uint8 array."""
        return np.asarray(self.canvas.buffer_rgba())[..., :3].copy()

    def pixel(self, xy: ArrayLike) -> tuple[int, int]:
        """Row and column of the frame's pixel at world point ``xy``."""
        x, y = self.axes.transData.transform(np.asarray(xy, dtype=float))
        return int(self.style.size[1] - y), int(x)

    def save(self, k: int, path: str | Path, *, since: int | None = None,
             title: str | None = None) -> Path:
        """Draw the frame of sample ``k`` (see :meth:`draw`) and write it as a PNG, which
        carries the frame's layout as a text chunk (see :data:`FRAME_TEXT_KEY`)."""
        self.draw(k, since=since, title=title)
        rgb = np.asarray(self.canvas.buffer_rgba())[..., :3]
        Path(path).write_bytes(encode_png(rgb, self.style.compress_level,
                                          text={FRAME_TEXT_KEY: self.layout()}))
        return Path(path)


def heading_segments(x: np.ndarray, heading: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """``(N, 2, 2)`` segments from each robot's centre ``x`` to its rim along its heading."""
    tip = x + radius[:, None] * np.stack([np.cos(heading), np.sin(heading)], axis=1)
    return np.stack([x, tip], axis=1)


def frame_samples(n_samples: int, every: int) -> range:
    """Samples that get a frame when every ``every``-th one does: 0, K, 2K, ... < T."""
    if every < 1:
        raise ValueError(f"every = {every!r}: expected an integer >= 1")
    return range(0, n_samples, every)


def frame_path(folder: Path, number: int) -> Path:
    """``folder / frame_00000.png`` for frame ``number``."""
    return folder / f"frame_{number:05d}.png"


_WORKER: FrameRenderer | None = None


def _start_worker(result: Result, style: FrameStyle) -> None:
    global _WORKER
    _WORKER = FrameRenderer(result, style)


def _render_chunk(folder: Path, every: int, first: int, stop: int,
                  renderer: FrameRenderer | None = None) -> int:
    """Render frames ``first .. stop - 1`` (frame f shows sample ``f * every``)."""
    renderer = renderer or _WORKER
    for number in range(first, stop):
        k = number * every
        renderer.save(k, frame_path(folder, number), since=max(k - every, 0))
    return stop - first


def default_workers() -> int:
    """The number of CPU cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on every platform
        return os.cpu_count() or 1


def render_frames(result: Result, folder: str | Path, *, every: int = 1,
                  style: FrameStyle | None = None, workers: int | None = None,
                  progress: bool = False, graph: bool | None = None) -> list[Path]:
    """Write ``frame_00000.png...`` for every ``every``-th recorded sample into ``folder``.

    Parameters
    ----------
    result : Result
    folder : str or Path
        New, empty, or an earlier frames folder of pmform's, which is replaced (see
        :mod:`pmform.output.folders`); written complete under a temporary name, then renamed.
    every : int
        Frame f shows sample ``f * every`` (see :func:`frame_samples`).
    style : FrameStyle, optional
    workers : int, optional
        Worker processes (default: the usable cores; 1 renders in this process). Each takes
        contiguous chunks of frames and keeps one figure for all of them.
    progress : bool
        Show a progress bar on stderr when there are more than :data:`PROGRESS_ABOVE` frames.
    graph : bool, optional
        Draw the communication graph's arrows; default: as ``style.graph`` says
        (``pmform render --no-graph`` passes False).

    Returns
    -------
    list of Path
        The frames, in order.
    """
    style = style or FrameStyle()
    if graph is not None:
        style = dataclasses.replace(style, graph=graph)
    n_frames = len(frame_samples(len(result.t), every))
    workers = max(1, min(workers or default_workers(), n_frames))
    chunk = max(1, min(32, math.ceil(n_frames / (4 * workers))))
    chunks = [(first, min(first + chunk, n_frames)) for first in range(0, n_frames, chunk)]

    def fill(tmp: Path) -> None:
        with tqdm(total=n_frames, unit="frame", leave=False,
                  disable=not progress or n_frames <= PROGRESS_ABOVE) as bar:
            if workers == 1:
                renderer = FrameRenderer(result, style)
                for first, stop in chunks:
                    bar.update(_render_chunk(tmp, every, first, stop, renderer))
            else:
                with ProcessPoolExecutor(workers, initializer=_start_worker,
                                         initargs=(result, style)) as pool:
                    jobs = [pool.submit(_render_chunk, tmp, every, first, stop)
                            for first, stop in chunks]
                    for job in as_completed(jobs):
                        bar.update(job.result())

    folder = write_folder(folder, "frames", fill, source="render", field="frames folder")
    return [frame_path(folder, number) for number in range(n_frames)]
