"""Pictures of a run, drawn headless with Matplotlib's Agg backend from a Result's arrays.

Three kinds of picture:

* :func:`plot_trajectory` and :func:`plot_metrics`: the two summary plots of every output
  folder (``trajectory.png``, ``metrics.png``).
* :class:`FrameRenderer`: one frame of the run at a recorded sample, at a fixed camera that
  holds the whole run: potential heat map, obstacles with their detection radius, agents at
  their true radius coloured by mode, communication graph, target, fading trails, contact
  episodes, time and status.
* :func:`render_frames` and :func:`write_video`: every K-th sample as
  ``frames/frame_00000.png...``, split across worker processes, and optionally a GIF or MP4.

Frames are fast because nothing is rebuilt per frame: the static picture (axes, heat map,
obstacles, target, legend) is drawn once and kept as a pixel buffer; each frame restores it
and draws only the moving artists (a handful of collections whose offsets and colours are
updated in place). A frame is the same bytes whichever worker draws it, and PNGs carry no
time stamp or software tag, so two renders of one run are byte-identical.
"""

from __future__ import annotations

import math
import os
import struct
import zlib
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import numpy as np
import scipy.sparse
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import (
    EllipseCollection,
    LineCollection,
    PatchCollection,
    PolyCollection,
)
from matplotlib.colors import ListedColormap, to_rgba_array
from matplotlib.figure import Figure
from matplotlib.font_manager import FontProperties
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, PathPatch
from matplotlib.path import Path as MplPath
from matplotlib.textpath import TextPath
from matplotlib.transforms import IdentityTransform
from PIL import Image
from tqdm import tqdm

from ..core.modes import AVOIDING, CUSTOM, FORMATION, LEADER, MODE_NAMES
from ..core.potentials import total_potential
from .folders import check_file, record_file, write_folder

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from numpy.typing import ArrayLike

    from ..scenario import Scenario
    from .result import Result

MODE_COLORS = {FORMATION: "#1f77b4", AVOIDING: "#ff7f0e", LEADER: "#d62728", CUSTOM: "#2ca02c"}
"""Face colour of an agent in each mode (formation blue, avoiding orange, leader red, custom
controller green)."""
OBSTACLE_COLOR = "#737373"
CONTACT_COLOR = "#e7298a"
TRAIL_COLOR = "#404040"
BACKGROUND = "white"
PROGRESS_ABOVE = 8
"""Renders of more frames than this show a progress bar (when asked to)."""
VIDEO_SUFFIXES = (".gif", ".mp4")
AXES_RECT = (0.1, 0.1, 0.88, 0.8)
"""Where the map sits in a frame (left, bottom, width, height as fractions)."""


@dataclass(frozen=True)
class FrameStyle:
    """How frames look.

    Attributes
    ----------
    size : (int, int)
        Width and height of a frame in pixels (multiples of 16 suit MP4 encoders).
    dpi : float, optional
        Dots per inch: the size of text and line widths relative to the frame. Default: the
        shorter side / 8, so that a frame of any size is laid out like an 800 x 800 one at
        100 dpi.
    heatmap : bool
        Draw a faint heat map of the total potential (eq. 20 + 21) underneath.
    graph : bool
        Draw the communication graph, an arrow j -> i for every ``A[i, j] > 0``.
    max_edges : int
        Draw at most this many graph edges (an evenly spaced selection beyond that).
    trail : float
        Length of the fading trails in simulated seconds (0: no trails).
    trail_points : int
        Largest number of line segments per trail.
    compress_level : int
        zlib level of the PNG files (0-9): lower is faster and larger (see
        :func:`encode_png`).
    """

    size: tuple[int, int] = (800, 800)
    dpi: float | None = None
    heatmap: bool = True
    graph: bool = True
    max_edges: int = 4000
    trail: float = 5.0
    trail_points: int = 12
    compress_level: int = 3


# ----------------------------------------------------------------------------- the scene

def camera(result: Result, margin: float = 0.05) -> tuple[float, float, float, float]:
    """A box ``(xmin, xmax, ymin, ymax)`` that holds the whole run: every agent at every
    sample (with its radius), every obstacle (where it starts) with its detection radius,
    every wall, and the target with its tolerance, plus ``margin`` of the larger side all
    round. Non-finite positions (of a diverged run) are left out."""
    sc = result.scenario
    pos, radius = result.positions.reshape(-1, 2), float(np.max(sc.radius))
    pos = pos[np.isfinite(pos).all(axis=1)]
    detection = sc.data["control"]["detection_radius"]
    tolerance = sc.data["goal"]["tolerance"]
    low = [sc.goal - tolerance, *(pos.min(axis=0, keepdims=True) - radius)]
    high = [sc.goal + tolerance, *(pos.max(axis=0, keepdims=True) + radius)]
    if len(sc.obstacle_radii):
        reach = (sc.obstacle_radii + detection)[:, None]
        low.append((sc.obstacle_centers - reach).min(axis=0))
        high.append((sc.obstacle_centers + reach).max(axis=0))
    if sc.walls is not None:
        ends = np.concatenate(sc.walls[:2])
        low.append(ends.min(axis=0) - sc.walls[2].max())
        high.append(ends.max(axis=0) + sc.walls[2].max())
    low, high = np.min(low, axis=0), np.max(high, axis=0)
    pad = margin * float(np.max(high - low))
    return low[0] - pad, high[0] + pad, low[1] - pad, high[1] + pad


def _fit_aspect(box: tuple[float, float, float, float], width: float,
                height: float) -> tuple[float, float, float, float]:
    """Grow ``box`` along one axis so that one metre is as wide as it is high in an axes of
    ``width`` x ``height`` pixels."""
    xmin, xmax, ymin, ymax = box
    dx, dy = xmax - xmin, ymax - ymin
    if dx / dy < width / height:
        grow = (dy * width / height - dx) / 2
        return xmin - grow, xmax + grow, ymin, ymax
    grow = (dx * height / width - dy) / 2
    return xmin, xmax, ymin - grow, ymax + grow


def _modes_shown(result: Result) -> list[int]:
    """The modes a legend lists: the built-in three, and custom when some agent had it."""
    return [m for m in MODE_COLORS if m != CUSTOM or bool((result.modes == CUSTOM).any())]


def _draw_obstacles_and_target(ax: Axes, scenario: Scenario, circles: bool = True) -> None:
    """The static scene: walls and obstacles filled at their true size, the detection radius
    dashed around the obstacles, the target as a star inside its tolerance circle.
    ``circles=False`` leaves the obstacles out (a run whose obstacles move draws them
    frame by frame)."""
    if scenario.walls is not None:
        a, b, r = scenario.walls
        side = np.stack([a[:, 1] - b[:, 1], b[:, 0] - a[:, 0]], axis=1)
        side *= (r / np.linalg.norm(side, axis=1))[:, None]
        ax.add_collection(PolyCollection(np.stack([a + side, b + side, b - side, a - side], 1),
                                         facecolor=OBSTACLE_COLOR, edgecolor="#333333",
                                         linewidth=0.8, zorder=2))
    detection = scenario.data["control"]["detection_radius"]
    obstacles = list(zip(scenario.obstacle_centers, scenario.obstacle_radii, strict=True))
    obstacles = obstacles if circles else []
    ax.add_collection(PatchCollection([Circle(c, r) for c, r in obstacles],
                                      facecolor=OBSTACLE_COLOR, edgecolor="#333333",
                                      linewidth=0.8, zorder=2))
    if detection > 0:
        ax.add_collection(PatchCollection([Circle(c, r + detection) for c, r in obstacles],
                                          facecolor="none", edgecolor="#999999",
                                          linestyle="--", linewidth=0.8, zorder=2))
    ax.add_patch(Circle(scenario.goal, scenario.data["goal"]["tolerance"], facecolor="none",
                        edgecolor="#b8860b", linestyle=":", linewidth=0.8, zorder=2))
    ax.scatter(*scenario.goal, marker="*", s=160, color="gold", edgecolor="k", zorder=6,
               label="target")


def clearance_horizon(scenario: Scenario) -> float:
    """Distance up to which clearances are measured (``simulation.clearance_horizon``; the
    recorded clearance never exceeds it), ``inf`` when the scenario has no such key."""
    return float(scenario.data["simulation"].get("clearance_horizon", math.inf))


def _potential_image(result: Result, box: tuple[float, float, float, float],
                     pixels: int = 128) -> np.ndarray:
    """``log(1 + U)`` of the total potential on a ``pixels`` x ``pixels`` grid over ``box``
    (rows from ``ymin`` up), for an agent of the median radius."""
    sc = result.scenario
    xmin, xmax, ymin, ymax = box
    grid = np.stack(np.meshgrid(np.linspace(xmin, xmax, pixels),
                                np.linspace(ymin, ymax, pixels)), axis=-1)
    standing = ~sc.obstacle_moving      # moving obstacles are nowhere in particular
    u = total_potential(grid, sc.goal, sc.obstacle_centers[standing],
                        sc.obstacle_radii[standing], float(np.median(sc.radius)),
                        sc.potential, walls=sc.walls)
    return np.log1p(np.maximum(u, 0.0))


def graph_edges(adjacency: ArrayLike | scipy.sparse.sparray | scipy.sparse.spmatrix,
                max_edges: int) -> tuple[np.ndarray, np.ndarray, int]:
    """Receivers ``i`` and senders ``j`` of the edges ``A[i, j] > 0`` (dense or sparse ``A``),
    an evenly spaced selection of at most ``max_edges`` of them, and the total count."""
    if scipy.sparse.issparse(adjacency):
        coo = scipy.sparse.coo_array(adjacency)
        keep = coo.data > 0
        i, j = coo.row[keep], coo.col[keep]
        order = np.lexsort((j, i))
        i, j = i[order], j[order]
    else:
        i, j = np.nonzero(np.asarray(adjacency) > 0)
    total = len(i)
    if total > max_edges:
        pick = np.linspace(0, total - 1, max_edges).round().astype(int)
        i, j = i[pick], j[pick]
    return i, j, total


def edge_arrows(x: np.ndarray, radius: np.ndarray, receivers: np.ndarray, senders: np.ndarray,
                shift: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Arrows in the direction information flows, from each sender's surface to its
    receiver's.

    Parameters
    ----------
    x : (N, 2) array
        Positions.
    radius : (N,) array
    receivers, senders : (E,) int arrays
        Edge e carries information from ``senders[e]`` to ``receivers[e]`` (``A[i, j] > 0``).
    shift : float
        Move every arrow this far to its right, so that the two directions of a pair stay
        apart.

    Returns
    -------
    tail, vector : (E, 2) arrays
        Arrow e runs from ``tail[e]`` to ``tail[e] + vector[e]``; zero length when the two
        agents overlap.
    """
    d = x[receivers] - x[senders]
    length = np.sqrt(np.einsum("ij,ij->i", d, d))
    unit = d / np.maximum(length, 1e-12)[:, None]
    start = np.minimum(radius[senders], length)
    stop = np.maximum(length - radius[receivers], start)
    right = np.stack([unit[:, 1], -unit[:, 0]], axis=1) * shift
    return x[senders] + unit * start[:, None] + right, unit * (stop - start)[:, None]


def _segments(starts: np.ndarray, ends: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and codes of one compound path made of the segments ``starts -> ends``."""
    verts = np.stack([starts, ends], axis=1).reshape(-1, 2)
    codes = np.array([MplPath.MOVETO, MplPath.LINETO], dtype=MplPath.code_type)
    return verts, np.tile(codes, len(starts))


def arrow_paths(
    tail: np.ndarray, vector: np.ndarray, head_length: float, head_width: float,
) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """Two compound paths for a set of arrows: the shafts and the closed triangular heads.

    Drawing thousands of arrows as two paths (instead of a path each) keeps a frame's cost
    nearly independent of the number of edges.

    Parameters
    ----------
    tail, vector : (E, 2) arrays
        See :func:`edge_arrows`.
    head_length, head_width : float
        Size of the heads in data units; an arrow shorter than ``head_length`` is all head,
        narrowed in proportion.

    Returns
    -------
    (verts, codes), (verts, codes)
        The shafts' and the heads' path vertices and codes.
    """
    length = np.sqrt(np.einsum("ij,ij->i", vector, vector))
    unit = vector / np.maximum(length, 1e-12)[:, None]
    head = np.minimum(head_length, length)[:, None]
    tip = tail + vector
    base = tip - unit * head
    side = np.stack([-unit[:, 1], unit[:, 0]], axis=1) * (0.5 * head_width / head_length) * head
    heads = np.stack([tip, base + side, base - side, tip], axis=1).reshape(-1, 2)
    codes = np.tile(np.array([MplPath.MOVETO, MplPath.LINETO, MplPath.LINETO, MplPath.CLOSEPOLY],
                             dtype=MplPath.code_type), len(tail))
    return _segments(tail, base), (heads, codes)


# ----------------------------------------------------------------------------- frames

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

    Examples
    --------
    >>> renderer = FrameRenderer(result)                      # doctest: +SKIP
    >>> renderer.save(len(result.t) - 1, "last.png")          # doctest: +SKIP
    """

    def __init__(self, result: Result, style: FrameStyle | None = None) -> None:
        self.result = result
        self.style = style = style or FrameStyle()
        sc = result.scenario
        width, height = style.size
        dpi = style.dpi or min(width, height) / 8
        self.figure = fig = Figure(figsize=(width / dpi, height / dpi), dpi=dpi,
                                   facecolor=BACKGROUND)
        self.canvas = FigureCanvasAgg(fig)
        self.axes = ax = fig.add_axes(AXES_RECT)
        box = _fit_aspect(camera(result), AXES_RECT[2] * width, AXES_RECT[3] * height)
        ax.set_xlim(box[0], box[1])
        ax.set_ylim(box[2], box[3])
        ax.set_aspect("equal", adjustable="box")
        ax.set_facecolor(BACKGROUND)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        if style.heatmap:
            ax.imshow(_potential_image(result, box), extent=box, origin="lower",
                      cmap="viridis", alpha=0.22, interpolation="bilinear", zorder=0)
        moving = result.obstacle_positions is not None
        _draw_obstacles_and_target(ax, sc, circles=not moving)
        self._legend()

        self._palette = to_rgba_array([MODE_COLORS[m] for m in sorted(MODE_COLORS)])
        self._radius = np.asarray(sc.radius, dtype=float)
        metre = AXES_RECT[2] * width / (box[1] - box[0])                 # pixels per metre
        agent_points = 2 * float(np.median(self._radius)) * metre * 72 / dpi
        self._pixel = 1.0 / metre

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
        self._agents = EllipseCollection(2 * self._radius, 2 * self._radius, 0.0, units="xy",
                                         offsets=result.positions[0],
                                         offset_transform=ax.transData,
                                         edgecolors="k", linewidths=0.6, zorder=5)
        ring = max(1.6 * agent_points, 6.0) ** 2
        self._contacts_past = ax.scatter([], [], marker="x", s=0.4 * ring, color=CONTACT_COLOR,
                                         alpha=0.35, linewidths=1.0, zorder=7)
        self._contacts_now = ax.scatter([], [], marker="o", s=ring, facecolor="none",
                                        edgecolor=CONTACT_COLOR, linewidths=2.0, zorder=7)
        self._obstacles = None
        if moving:                          # obstacles that move or come and go, per frame
            size = 2 * result.obstacle_radii
            self._obstacles = EllipseCollection(size, size, 0.0, units="xy",
                                                offsets=np.zeros((len(size), 2)),
                                                offset_transform=ax.transData,
                                                facecolors=OBSTACLE_COLOR,
                                                edgecolors="#333333", linewidths=0.8, zorder=2)
        for collection in (self._trails, self._graph, self._agents, self._obstacles):
            if collection is not None:
                ax.add_collection(collection)
        self._clock = _HeaderLine(fig, top=0.985, fontsize=11, weight="bold")
        self._status = _HeaderLine(fig, top=0.95, fontsize=9)
        self._dynamic = [self._trails, self._graph, self._agents, self._contacts_past,
                         self._contacts_now, self._clock.patch, self._status.patch]
        if self._obstacles is not None:
            self._dynamic.insert(0, self._obstacles)
        for artist in self._dynamic:
            artist.set_animated(True)

        contacts = result.contacts
        self._contact_begin = np.array([c.begin for c in contacts], dtype=float)
        self._contact_end = np.array([np.inf if math.isnan(c.end) else c.end
                                      for c in contacts], dtype=float)
        self._contact_xy = np.array([(c.x, c.y) for c in contacts], dtype=float).reshape(-1, 2)

        self.canvas.draw()
        self._background = self.canvas.copy_from_bbox(fig.bbox)

    def _legend(self) -> None:
        handles = [Line2D([], [], marker="o", linestyle="", markersize=8,
                          markerfacecolor=MODE_COLORS[m], markeredgecolor="k",
                          label=MODE_NAMES[m]) for m in _modes_shown(self.result)]
        handles += [
            Line2D([], [], marker="o", linestyle="", markersize=8, markerfacecolor="none",
                   markeredgecolor=CONTACT_COLOR, markeredgewidth=2, label="contact"),
            Line2D([], [], marker="*", linestyle="", markersize=11, markerfacecolor="gold",
                   markeredgecolor="k", label="target"),
            Line2D([], [], color=OBSTACLE_COLOR, linewidth=6, label="obstacle"),
        ]
        self.figure.legend(handles=handles, loc="lower center", ncol=len(handles),
                           frameon=False, fontsize=8, handlelength=1.5, columnspacing=1.2)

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
        verts, codes = zip(*(_segments(a, b) for a, b in zip(path[:-1], path[1:],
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
        if self._obstacles is not None:     # absent ones (nan) are put far out of view
            self._obstacles.set_offsets(np.nan_to_num(r.obstacle_positions[k], nan=1e12))
        self._agents.set_facecolor(self._palette[r.modes[k]])
        begun = self._contact_begin <= t
        now = begun & (self._contact_end >= t_since)
        self._contacts_now.set_offsets(self._contact_xy[now])
        self._contacts_past.set_offsets(self._contact_xy[begun & ~now])
        words = [f"t = {t:.2f} s"] + ([title] if title else [])
        if len(self._receivers) < self._edge_total:
            words.append(f"(graph: {len(self._receivers)} of {self._edge_total} edges drawn)")
        self._clock.show("   ".join(words))
        self._status.show(self._status_line(k, int(np.count_nonzero(begun))))

        self.canvas.restore_region(self._background)
        for artist in self._dynamic:
            self.figure.draw_artist(artist)

    def image(self) -> np.ndarray:
        """The frame last drawn, as a ``(height, width, 3)`` uint8 array."""
        return np.asarray(self.canvas.buffer_rgba())[..., :3].copy()

    def pixel(self, xy: ArrayLike) -> tuple[int, int]:
        """Row and column of the frame's pixel at world point ``xy``."""
        x, y = self.axes.transData.transform(np.asarray(xy, dtype=float))
        return int(self.style.size[1] - y), int(x)

    def save(self, k: int, path: str | Path, *, since: int | None = None,
             title: str | None = None) -> Path:
        """Draw the frame of sample ``k`` (see :meth:`draw`) and write it as a PNG."""
        self.draw(k, since=since, title=title)
        rgb = np.asarray(self.canvas.buffer_rgba())[..., :3]
        Path(path).write_bytes(encode_png(rgb, self.style.compress_level))
        return Path(path)


def _png_chunk(tag: bytes, body: bytes) -> bytes:
    return (struct.pack(">I", len(body)) + tag + body
            + struct.pack(">I", zlib.crc32(tag + body)))


def encode_png(rgb: np.ndarray, level: int = 3) -> bytes:
    """An RGB image as PNG bytes: 8-bit truecolour, rows unfiltered, zlib at ``level``.

    Frames are large flat areas, where unfiltered rows compress as well as Pillow's adaptive
    filters at a third of the time. The file holds no time stamp or text, so equal pixels
    give equal bytes.

    Parameters
    ----------
    rgb : (H, W, 3) uint8 array
    level : int
        zlib level, 0-9.
    """
    height, width, _ = rgb.shape
    rows = np.empty((height, 1 + 3 * width), dtype=np.uint8)
    rows[:, 0] = 0                                          # filter type "none"
    rows[:, 1:].reshape(height, width, 3)[...] = rgb         # one strided copy, no temporary
    header = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + _png_chunk(b"IHDR", header)
            + _png_chunk(b"IDAT", zlib.compress(rows.tobytes(), level))
            + _png_chunk(b"IEND", b""))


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
                  progress: bool = False) -> list[Path]:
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

    Returns
    -------
    list of Path
        The frames, in order.
    """
    style = style or FrameStyle()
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


def video_support(path: str | Path) -> str | None:
    """Why a video cannot be written to ``path`` (wrong suffix, missing optional extra), or
    None when it can."""
    suffix = Path(path).suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        return f"video {path}: expected a file name ending in {' or '.join(VIDEO_SUFFIXES)}"
    needed = ["imageio"] + (["imageio_ffmpeg"] if suffix == ".mp4" else [])
    for module in needed:
        try:
            __import__(module)
        except ImportError:
            return (f"video {path}: needs the optional extra 'video' "
                    f"(pip install 'pmform[video]', i.e. imageio and imageio-ffmpeg); "
                    f"{module} is not installed")
    return None


def write_video(frames: list[Path], path: str | Path, *, fps: float = 20.0,
                owner: str | Path | None = None) -> Path:
    """Encode PNG frames as a GIF or an MP4 (H.264 through imageio-ffmpeg's own ffmpeg).

    Frames are read one at a time; an MP4 is streamed to the encoder, a GIF is assembled by
    Pillow in memory (keep GIFs short). The video is written under a temporary name and
    renamed into place. An existing file at ``path`` is replaced only when it is the video
    pmform wrote there from the run folder ``owner`` (see :func:`pmform.output.folders.check_file`);
    the new one is recorded there.

    Raises
    ------
    RuntimeError
        When the optional extra ``pmform[video]`` is missing or the suffix is not supported.
    OutputError
        When ``path`` holds a file pmform did not write, or cannot be written.
    """
    problem = video_support(path)
    if problem:
        raise RuntimeError(problem)
    check_file(path, owner=owner)
    import imageio.v2 as imageio

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp-{os.getpid()}{path.suffix}")
    options = ({"duration": 1000.0 / fps, "loop": 0} if path.suffix.lower() == ".gif"  # ms
               else {"fps": fps, "codec": "libx264", "pixelformat": "yuv420p",
                     "macro_block_size": 16})
    try:
        with imageio.get_writer(tmp, **options) as writer:
            for frame in frames:
                writer.append_data(imageio.imread(frame))
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    if owner is not None:
        record_file(owner, path)
    return path


# ----------------------------------------------------------------------------- plots

_FOLLOWER_COLORS = ("C0", "C2", "C4", "C5", "C6", "C7", "C8", "C9")
"""Line colours of followers in the plots: the default cycle without orange and red."""


def _agent_color(i: int, leader: int | None) -> str:
    """Line colour of agent ``i``: the leader's red, or a follower colour."""
    return MODE_COLORS[LEADER] if i == leader else _FOLLOWER_COLORS[i % len(_FOLLOWER_COLORS)]


def plot_trajectory(result: Result, path: str | Path, *, dpi: int = 120) -> Path:
    """Save a plot of every agent's path with start and end markers, the obstacles at their
    true radius (detection radius dashed) and the target.

    Parameters
    ----------
    result : Result
    path : str or Path
        PNG file to write.
    dpi : int
    """
    sc = result.scenario
    fig = Figure(figsize=(6, 6), dpi=dpi)
    ax = fig.add_subplot()
    _draw_obstacles_and_target(ax, sc)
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
            ax.plot(*result.positions[:, i].T, lw=1.2, color=_agent_color(i, sc.leader),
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
    _save_figure(fig, path)
    return Path(path)


def plot_metrics(result: Result, path: str | Path, *, dpi: int = 120) -> Path:
    """Save the run's measurements against time on shared axes: formation error, minimum
    clearance (zero line, contact episodes shaded), speed of every agent, mode timeline.

    Parameters
    ----------
    result : Result
    path : str or Path
        PNG file to write.
    dpi : int
    """
    sc, t = result.scenario, result.t
    fig = Figure(figsize=(8, 9), dpi=dpi)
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
            speed_ax.plot(t, speed[:, i], lw=1.0, color=_agent_color(i, sc.leader),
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
                            for m in _modes_shown(result)],
                   loc="upper right", fontsize=7, ncol=4)
    error_ax.set_title(f"{Path(sc.source).name}: {result.metrics.get('status', '')}")
    fig.align_ylabels()
    fig.tight_layout()
    _save_figure(fig, path)
    return Path(path)


def contact_sheet(images: Sequence[str | Path], captions: Sequence[str], path: str | Path, *,
                  columns: int = 5,
                  panel: float = 3.2, dpi: int = 150) -> Path:
    """Save PNG images side by side, each under its caption, as one PNG.

    Parameters
    ----------
    images : list of str or Path
    captions : list of str
    path : str or Path
        PNG file to write.
    columns : int
        Panels per row.
    panel : float
        Width of one panel in inches.
    dpi : int
    """
    rows = math.ceil(len(images) / columns)
    fig = Figure(figsize=(columns * panel, rows * (panel + 0.35)), dpi=dpi)
    axes = np.atleast_1d(fig.subplots(rows, columns, squeeze=False)).ravel()
    for ax in axes:
        ax.set_axis_off()
    for ax, image, caption in zip(axes[:len(images)], images, captions, strict=True):
        with Image.open(image) as picture:
            ax.imshow(np.asarray(picture.convert("RGB")), interpolation="antialiased")
        ax.set_title(caption, fontsize=9)
    fig.tight_layout(pad=0.4)
    _save_figure(fig, path)
    return Path(path)


def _save_figure(fig: Figure, path: str | Path) -> None:
    """Write a figure as a PNG without the software tag, so equal figures are equal files."""
    FigureCanvasAgg(fig)
    fig.savefig(path, metadata={"Software": None})
