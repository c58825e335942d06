"""What every picture of a run shares: colours, the frame style, the fixed camera over the
whole run, obstacles and target, where each obstacle was and when, the potential heat map,
the legend entries, and the communication graph's arrows in the direction information
flows."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import numpy as np
import scipy.sparse
from matplotlib.collections import (
    PatchCollection,
    PolyCollection,
)
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Patch
from matplotlib.path import Path as MplPath

from ...core.modes import AVOIDING, CUSTOM, FORMATION, LEADER, MODE_NAMES
from ...core.potentials import total_potential

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from numpy.typing import ArrayLike

    from ...scenario import Scenario
    from ..result import Result


MODE_COLORS = {FORMATION: "#1f77b4", AVOIDING: "#ff7f0e", LEADER: "#d62728", CUSTOM: "#2ca02c"}
"""Face colour of an agent in each mode (formation blue, avoiding orange, leader red, custom
controller green)."""


OBSTACLE_COLOR = "#737373"


CONTACT_COLOR = "#e7298a"


TRAIL_COLOR = "#404040"


BACKGROUND = "white"


AXES_RECT = (0.1, 0.1, 0.88, 0.8)
"""Where the map sits in a frame without a heat map (left, bottom, width, height as
fractions)."""


HEATMAP_AXES_RECT = (0.1, 0.1, 0.8, 0.8)
"""Where the map sits in a frame with the heat map, whose colour bar takes the right edge."""


COLORBAR_RECT = (0.915, 0.1, 0.018, 0.8)
"""Where the heat map's colour bar sits in a frame."""


DETECTION_COLOR = "#999999"
"""Edge colour of the dashed detection-radius rings."""


LEADER_AVOIDING = "leader avoiding"
"""Legend label of the leader while it avoids: leader red inside an avoiding-orange ring."""


PART_TIME_HATCH = "////"
"""Hatching of an obstacle that stood somewhere for only part of the run."""


FRAME_TEXT_KEY = "pmform-frame"
"""Keyword of the PNG text chunk of every frame: a JSON table of the frame's layout (the
pixel box of the map with its ticks and colour bar, ``"map"``: left, top, right, bottom)
and its legend entries (``"legend"``), which :func:`~pmform.output.render.contact_sheet`
uses to crop the frames and draw one legend for all of them."""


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
        Draw the communication graph, an arrow j -> i for every ``A[i, j] > 0``
        (``pmform render --no-graph`` turns it off).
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


def camera(result: Result, margin: float = 0.05) -> tuple[float, float, float, float]:
    """A box ``(xmin, xmax, ymin, ymax)`` that holds the whole run: every agent at every
    sample (with its radius), every obstacle wherever it was recorded (moving ones along
    their whole path, those added by script events too) with its detection radius, every
    wall, and the target with its tolerance, plus ``margin`` of the larger side all round.
    Non-finite positions (of a diverged run, or of an obstacle while absent) are left
    out."""
    sc = result.scenario
    pos, radius = result.positions.reshape(-1, 2), float(np.max(sc.radius))
    pos = pos[np.isfinite(pos).all(axis=1)]
    detection = sc.data["control"]["detection_radius"]
    tolerance = sc.data["goal"]["tolerance"]
    low = [sc.goal - tolerance, *(pos.min(axis=0, keepdims=True) - radius)]
    high = [sc.goal + tolerance, *(pos.max(axis=0, keepdims=True) + radius)]
    centers, radii = sc.obstacle_centers, sc.obstacle_radii
    lowest = highest = centers
    if result.obstacle_positions is not None and len(result.obstacle_radii):
        radii = result.obstacle_radii
        track = result.obstacle_positions               # nan while absent: fmin skips it
        lowest, highest = np.fmin.reduce(track, axis=0), np.fmax.reduce(track, axis=0)
        seen = np.isfinite(lowest).all(axis=1) & np.isfinite(highest).all(axis=1)
        lowest, highest, radii = lowest[seen], highest[seen], radii[seen]
    if len(radii):
        reach = (radii + detection)[:, None]
        low.append((lowest - reach).min(axis=0))
        high.append((highest + reach).max(axis=0))
    if sc.walls is not None:
        ends = np.concatenate(sc.walls[:2])
        low.append(ends.min(axis=0) - sc.walls[2].max())
        high.append(ends.max(axis=0) + sc.walls[2].max())
    low, high = np.min(low, axis=0), np.max(high, axis=0)
    pad = margin * float(np.max(high - low))
    return low[0] - pad, high[0] + pad, low[1] - pad, high[1] + pad


def fit_aspect(box: tuple[float, float, float, float], width: float,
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


def modes_shown(result: Result) -> list[int]:
    """The modes a legend lists: the built-in three, and custom when some agent had it."""
    return [m for m in MODE_COLORS if m != CUSTOM or bool((result.modes == CUSTOM).any())]


def leader_avoids(result: Result) -> bool:
    """Whether the leader (if there is one) was avoiding at some recorded sample."""
    leader = result.scenario.leader
    return leader is not None and bool((result.modes[:, leader] == AVOIDING).any())


def legend_handles(labels: Sequence[str]) -> list[Line2D | Patch]:
    """Legend handles of the frames' entries, in the order of ``labels``.

    Parameters
    ----------
    labels : list of str
        Entries among the mode names (``MODE_NAMES``), :data:`LEADER_AVOIDING`,
        ``"contact"``, ``"target"``, ``"obstacle"`` and ``"detection radius"``; others are
        left out.

    Returns
    -------
    list of Line2D or Patch
    """
    dot = {"marker": "o", "linestyle": "", "markersize": 8, "markeredgecolor": "k"}
    known = {name: {**dot, "markerfacecolor": MODE_COLORS[mode]}
             for mode, name in enumerate(MODE_NAMES) if mode in MODE_COLORS}
    known[LEADER_AVOIDING] = {**dot, "markerfacecolor": MODE_COLORS[LEADER],
                              "markeredgecolor": MODE_COLORS[AVOIDING], "markeredgewidth": 2.5}
    known["contact"] = {**dot, "markerfacecolor": "none", "markeredgecolor": CONTACT_COLOR,
                        "markeredgewidth": 2}
    known["target"] = {**dot, "marker": "*", "markersize": 11, "markerfacecolor": "gold"}
    known["detection radius"] = {"color": DETECTION_COLOR, "linestyle": "--", "linewidth": 1.0}
    handles: list[Line2D | Patch] = []
    for label in labels:
        if label == "obstacle":
            handles.append(Patch(facecolor=OBSTACLE_COLOR, edgecolor="#333333", label=label))
        elif label in known:
            handles.append(Line2D([], [], label=label, **known[label]))
    return handles


@dataclass(frozen=True)
class ObstacleSpan:
    """One obstacle over a stretch of the run: standing at one place, or moving.

    Attributes
    ----------
    index : int
        The obstacle's number (the scenario's first, then those script events added).
    radius : float
    first, last : int
        First and last recorded sample of the stretch (inclusive).
    center : (2,) array or None
        Where it stood, or None for an obstacle that moves (its path is
        ``result.obstacle_positions[first:last + 1, index]``).
    whole_run : bool
        True when the stretch covers every recorded sample.
    """

    index: int
    radius: float
    first: int
    last: int
    center: np.ndarray | None
    whole_run: bool


def obstacle_spans(result: Result) -> list[ObstacleSpan]:
    """Every obstacle the run ever had, split where it appeared, disappeared or was moved.

    A standing obstacle gives one span per place it stood (a script event may move it), a
    moving one a span per stretch it was present. Without ``result.obstacle_positions``
    (every obstacle stood where the scenario puts it all along) there is one whole-run
    span per obstacle of the scenario.

    Parameters
    ----------
    result : Result

    Returns
    -------
    list of ObstacleSpan
        Ordered by obstacle, then time.
    """
    sc, end = result.scenario, len(result.t) - 1
    if result.obstacle_positions is None:
        return [ObstacleSpan(m, float(r), 0, end, np.asarray(c, dtype=float), True)
                for m, (c, r) in enumerate(zip(sc.obstacle_centers, sc.obstacle_radii,
                                               strict=True))]
    moving = np.zeros(len(result.obstacle_radii), dtype=bool)
    known = np.asarray(sc.obstacle_moving, dtype=bool)[:len(moving)]
    moving[:len(known)] = known
    spans = []
    for m, radius in enumerate(result.obstacle_radii):
        track = result.obstacle_positions[:, m]
        present = np.isfinite(track).all(axis=1)
        cut = np.flatnonzero(np.diff(present.astype(np.int8)) != 0) + 1
        if not moving[m]:                       # a standing obstacle moved by an event
            jumped = present[1:] & present[:-1] & (track[1:] != track[:-1]).any(axis=1)
            cut = np.union1d(cut, np.flatnonzero(jumped) + 1)
        for first, stop in zip(np.r_[0, cut], np.r_[cut, end + 1], strict=True):
            if not present[first]:
                continue
            center = None if moving[m] else track[first].astype(float)
            spans.append(ObstacleSpan(m, float(radius), int(first), int(stop - 1), center,
                                      bool(first == 0 and stop == end + 1)))
    return spans


def draw_obstacles_and_target(ax: Axes, scenario: Scenario, circles: bool = True) -> None:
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
                                          facecolor="none", edgecolor=DETECTION_COLOR,
                                          linestyle="--", linewidth=0.8, zorder=2))
    ax.add_patch(Circle(scenario.goal, scenario.data["goal"]["tolerance"], facecolor="none",
                        edgecolor="#b8860b", linestyle=":", linewidth=0.8, zorder=2))
    ax.scatter(*scenario.goal, marker="*", s=160, color="gold", edgecolor="k", zorder=6,
               label="target")


def seconds(t: float) -> str:
    """A time as a label shows it: to a tenth of a second, without trailing zeros
    (``"20"``, ``"5.1"``)."""
    return f"{round(float(t), 1):g}"


def clearance_horizon(scenario: Scenario) -> float:
    """Distance up to which clearances are measured (``simulation.clearance_horizon``; the
    recorded clearance never exceeds it), ``inf`` when the scenario has no such key."""
    return float(scenario.data["simulation"].get("clearance_horizon", math.inf))


def potential_image(result: Result, box: tuple[float, float, float, float],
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


def segment_paths(starts: np.ndarray, ends: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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
    return segment_paths(tail, base), (heads, codes)


_FOLLOWER_COLORS = ("C0", "C2", "C4", "C5", "C6", "C7", "C8", "C9")
"""Line colours of followers in the plots: the default cycle without orange and red."""


def agent_color(i: int, leader: int | None) -> str:
    """Line colour of agent ``i``: the leader's red, or a follower colour."""
    return MODE_COLORS[LEADER] if i == leader else _FOLLOWER_COLORS[i % len(_FOLLOWER_COLORS)]
