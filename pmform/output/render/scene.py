"""What every picture of a run shares: colours, the frame style, the fixed camera over the
whole run, obstacles and target, the potential heat map, and the communication graph's
arrows in the direction information flows."""

from __future__ import annotations

import math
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
from matplotlib.patches import Circle
from matplotlib.path import Path as MplPath

from ...core.modes import AVOIDING, CUSTOM, FORMATION, LEADER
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
