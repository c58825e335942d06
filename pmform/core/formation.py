"""Formation offset vectors ``h`` and the deviation from formation.

Reference: *Formation Control and Obstacle Avoidance in Second-Order Multi-agent Systems*,
§III.A, definition 2: agents with positions ``x_i`` are in formation ``h`` when

    ``x_i - x_j = h_i - h_j``  for all agents ``i, j``,

i.e. when every ``x_i - h_i`` equals one common reference point ``c``. Agent *i*'s *slot*
is then ``c + h_i``; which agent takes which offset is the scenario's choice
(:func:`assign` gives the slots nearest the agents' starts). Offsets are ``(N, 2)`` arrays;
only their differences matter, so :func:`offsets` fixes the free translation by centring
them (centroid at the origin) or, with a leader, by putting the leader's offset at the
origin.
"""

from __future__ import annotations

from numbers import Integral, Real

import numpy as np
from numpy.typing import ArrayLike

FORMATION_SHAPES = ("rectangle", "line", "wedge", "polygon", "grid", "offsets")


def _show(value: object) -> str:
    """``repr`` for messages, with numpy scalars shown as plain Python numbers."""
    return repr(value.item() if isinstance(value, np.generic) else value)


def _positive(value: object, name: str) -> float:
    """Validate a finite number > 0."""
    if (
        isinstance(value, bool)
        or not isinstance(value, Real)
        or not np.isfinite(value)
        or value <= 0
    ):
        raise ValueError(f"{name} must be a finite number > 0, got {_show(value)}")
    return float(value)


def _agent(value: object, n: int, name: str) -> int:
    """Validate that ``value`` is the index of one of the ``n`` agents."""
    if isinstance(value, bool) or not isinstance(value, Integral) or not 0 <= value < n:
        raise ValueError(
            f"{name} {_show(value)} is not an agent of the {n}-agent formation (0..{n - 1})"
        )
    return int(value)


def _rectangle_size(size: float | tuple[float, float] | None,
                    spacing: float) -> tuple[float, float]:
    """``(width, height)`` from ``size``: None (square of side ``spacing``), a number or a pair."""
    if size is None:
        return spacing, spacing
    if np.ndim(size) == 0:
        size = (size, size)
    if np.shape(size) != (2,):
        raise ValueError(f"rectangle size must be (width, height) or one number, got {_show(size)}")
    return _positive(size[0], "rectangle width"), _positive(size[1], "rectangle height")


def _rectangle(n: int, width: float, height: float) -> np.ndarray:
    """Corners (0,0), (w,0), (w,h), (0,h) for n = 4; else n points evenly along the perimeter."""
    corners = np.array([[0.0, 0.0], [width, 0.0], [width, height], [0.0, height]])
    if n == 4:
        return corners
    closed = np.vstack([corners, corners[:1]])
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(closed, axis=0).T))])
    s = arc[-1] * np.arange(n) / n
    return np.column_stack([np.interp(s, arc, closed[:, 0]), np.interp(s, arc, closed[:, 1])])


def _wedge(n: int, spacing: float) -> np.ndarray:
    """Apex at the origin, then agents alternately on the left and right arm, 45° behind."""
    i = np.arange(n)
    rank = (i + 1) // 2  # distance from the apex, in spacings
    side = np.where(i % 2 == 1, 1.0, -1.0)  # odd: left arm (+y), even: right arm (-y)
    return spacing * rank[:, None] * np.column_stack([-np.ones(n), side]) / np.sqrt(2.0)


def _polygon(n: int, radius: float) -> np.ndarray:
    """Regular n-gon of circumradius ``radius``, vertex i at angle 2πi/n."""
    angle = 2.0 * np.pi * np.arange(n) / n
    return radius * np.column_stack([np.cos(angle), np.sin(angle)])


def _grid(n: int, spacing: float) -> np.ndarray:
    """ceil(sqrt(n)) columns, filled row by row (x along a row, rows going +y)."""
    columns = int(np.ceil(np.sqrt(n)))
    i = np.arange(n)
    return spacing * np.column_stack([i % columns, i // columns]).astype(float)


def offsets(shape: str, n: int, *, size: float | tuple[float, float] | None = None,
            spacing: float = 1.0, rotation: float = 0.0, leader: int | None = None,
            points: ArrayLike | None = None) -> np.ndarray:
    """Formation offset vectors ``h_i`` (§III.A, definition 2).

    Parameters
    ----------
    shape : {"rectangle", "line", "wedge", "polygon", "grid", "offsets"}
        - ``"rectangle"``: for ``n = 4`` the corners ``(0,0), (w,0), (w,h), (0,h)``; for
          other ``n``, agents evenly spaced along the perimeter, counter-clockwise from
          ``(0, 0)``.
        - ``"line"``: along the x axis, ``spacing`` apart.
        - ``"wedge"``: a V opening backwards (towards -x): agent 0 at the apex, then agents
          alternately on the left (+y) and right (-y) arm at 45° behind, ``spacing`` apart
          along each arm.
        - ``"polygon"``: regular n-gon of circumradius ``size``, vertex i at angle 2πi/n.
        - ``"grid"``: ``ceil(sqrt(n))`` columns, row-major, ``spacing`` apart.
        - ``"offsets"``: the explicit ``points``.
    n : int
        Number of agents, ``n >= 1``.
    size : float or (float, float), optional
        ``"rectangle"``: ``(width, height)``, or one number for a square; default
        ``(spacing, spacing)``. ``"polygon"``: circumradius; default ``spacing``. Not used by
        the other shapes.
    spacing : float
        Distance between neighbouring agents, > 0.
    rotation : float
        Counter-clockwise rotation in radians about the origin, applied to every shape.
    leader : int, optional
        When given, the offsets are shifted so that ``h[leader] = (0, 0)``; otherwise so that
        their centroid is ``(0, 0)``.
    points : array_like, shape (n, 2), optional
        Finite offsets for ``shape="offsets"`` (required there, not used by other shapes).

    Returns
    -------
    numpy.ndarray
        ``(n, 2)`` float offsets.

    Examples
    --------
    >>> offsets("rectangle", 4, size=(2.0, 1.0))
    array([[-1. , -0.5],
           [ 1. , -0.5],
           [ 1. ,  0.5],
           [-1. ,  0.5]])
    >>> offsets("line", 3, leader=0)
    array([[0., 0.],
           [1., 0.],
           [2., 0.]])
    """
    if not isinstance(shape, str) or shape not in FORMATION_SHAPES:
        raise ValueError(
            f"unknown formation shape {shape!r}; expected one of {', '.join(FORMATION_SHAPES)}"
        )
    if isinstance(n, bool) or not isinstance(n, Integral) or n < 1:
        raise ValueError(f"n must be an integer >= 1, got {_show(n)}")
    spacing = _positive(spacing, "spacing")
    if isinstance(rotation, bool) or not isinstance(rotation, Real) or not np.isfinite(rotation):
        raise ValueError(f"rotation must be a finite angle in radians, got {_show(rotation)}")
    if size is not None and shape not in ("rectangle", "polygon"):
        raise ValueError(f"size applies to shapes 'rectangle' and 'polygon' only, not {shape!r}")
    if points is not None and shape != "offsets":
        raise ValueError(f"points applies to shape 'offsets' only, not {shape!r}")

    if shape == "rectangle":
        width, height = _rectangle_size(size, spacing)
        h = _rectangle(n, width, height)
    elif shape == "line":
        h = np.column_stack([spacing * np.arange(n), np.zeros(n)])
    elif shape == "wedge":
        h = _wedge(n, spacing)
    elif shape == "polygon":
        h = _polygon(n, spacing if size is None else _positive(size, "polygon size (circumradius)"))
    elif shape == "grid":
        h = _grid(n, spacing)
    else:
        if points is None:
            raise ValueError("shape 'offsets' needs points, an (n, 2) array of offsets")
        try:
            h = np.array(points, dtype=float)
        except (TypeError, ValueError) as error:
            raise ValueError(
                f"points must be a ({n}, 2) array of numbers, got {str(points)[:80]}"
            ) from error
        if h.shape != (n, 2):
            raise ValueError(f"points must have shape ({n}, 2) for n = {n} agents, got {h.shape}")
        if not np.isfinite(h).all():
            raise ValueError("points must be finite")

    cos, sin = np.cos(rotation), np.sin(rotation)
    R = np.array([[cos, -sin], [sin, cos]])
    h = h @ R.T  # h_i <- R h_i for every row h_i
    reference = h.mean(axis=0) if leader is None else h[_agent(leader, n, "leader")]
    return h - reference


def _reference(positions: ArrayLike, h: ArrayLike,
               leader: int | None) -> tuple[np.ndarray, np.ndarray]:
    """Validate shapes and return ``e = x - h`` and the formation's reference point ``c``."""
    x = np.asarray(positions, dtype=float)
    h = np.asarray(h, dtype=float)
    if h.ndim != 2 or h.shape[1] != 2:
        raise ValueError(f"offsets h must have shape (N, 2), got {h.shape}")
    if x.shape[-2:] != h.shape:
        raise ValueError(
            f"positions must have shape (..., {h.shape[0]}, 2) to match h, got {x.shape}"
        )
    e = x - h
    if leader is None:
        return e, e.mean(axis=-2, keepdims=True)
    leader = _agent(leader, h.shape[0], "leader")
    return e, e[..., leader : leader + 1, :]


def reference(positions: ArrayLike, h: ArrayLike, leader: int | None = None) -> np.ndarray:
    """The formation's reference point ``c`` (see :func:`formation_error`): where the
    formation is placed, ``x_leader - h_leader`` with a leader, else ``mean_i (x_i - h_i)``.

    Parameters
    ----------
    positions : array_like, shape (..., N, 2)
    h : array_like, shape (N, 2)
    leader : int, optional

    Returns
    -------
    numpy.ndarray, shape (..., 2)
    """
    return _reference(positions, h, leader)[1][..., 0, :]


def formation_error(positions: ArrayLike, h: ArrayLike,
                    leader: int | None = None) -> float | np.ndarray:
    """Deviation from formation ``h`` (§III.A, definition 2).

    With ``e_i = x_i - h_i`` and the reference point ``c = e_leader`` (with a leader) or
    ``c = mean_i e_i`` (without), the error is the root mean square over all N agents of the
    distance to their slot,

        ``sqrt( (1/N) * sum_i |e_i - c|^2 )``,

    which is 0 exactly when the agents are in formation. With a leader, the leader's own
    term is 0 but it still counts in N. Used for the goal tolerance and the metrics.

    Parameters
    ----------
    positions : array_like, shape (..., N, 2)
        Agent positions, optionally with leading axes (e.g. time).
    h : array_like, shape (N, 2)
        Formation offsets.
    leader : int, optional
        Index of the leader.

    Returns
    -------
    float or numpy.ndarray
        A float for ``(N, 2)`` positions, else an array of the leading shape, e.g. ``(T,)``.

    Examples
    --------
    >>> h = offsets("line", 2)
    >>> formation_error(h + 5.0, h)
    0.0
    """
    e, c = _reference(positions, h, leader)
    d = e - c
    error = np.sqrt(np.einsum("...ij,...ij->...", d, d) / d.shape[-2])
    return float(error) if error.ndim == 0 else error


def slots(positions: ArrayLike, h: ArrayLike, leader: int | None = None) -> np.ndarray:
    """Formation slot ``c + h_i`` of every agent, with ``c`` as in :func:`formation_error`.

    Parameters
    ----------
    positions : array_like, shape (..., N, 2)
        Agent positions.
    h : array_like, shape (N, 2)
        Formation offsets.
    leader : int, optional
        Index of the leader; its slot is its own position.

    Returns
    -------
    numpy.ndarray
        Slots, same shape as ``positions``.
    """
    _, c = _reference(positions, h, leader)
    return c + np.asarray(h, dtype=float)


ASSIGN_BLOCK = 128
"""Largest number of agents :func:`assign` assigns exactly at once (under 1 ms for 128 on
the project's machine; the exact assignment costs O(N³) time and O(N²) memory)."""


def assign(positions: ArrayLike, h: ArrayLike, fixed: int | None = None,
           block: int = ASSIGN_BLOCK) -> np.ndarray:
    """The slot of each agent that makes forming up cross no paths: the assignment of the
    offsets to the agents that minimises the sum of squared distances from each agent's
    start to its slot (Turpin, Michael & Kumar, "CAPT: Concurrent assignment and planning
    of trajectories for multiple robots", IJRR 33(1), 2014).

    For any placement ``c`` of the formation, ``sum_i |x_i - c - h_s(i)|^2`` differs from
    ``-2 sum_i x_i . h_s(i)`` by a constant, so the assignment is the same wherever the
    formation stands (and however it is scaled). Moving every agent in a straight line to
    its slot in the same time, as the consensus law does on a complete graph (each
    ``x_i - h_i - c`` decays by the same scalar law), agents of radius ``R`` so assigned
    never touch when every two starts and every two slots are at least ``2 sqrt(2) R``
    apart (Turpin et al.). On other graphs the paths bend and the guarantee is
    lost, but the crossings of an arbitrary assignment are still gone (``docs/avoidance.md``
    measures it on 1000 agents forming up).

    Up to ``block`` agents (the fixed one aside) are assigned exactly
    (:func:`scipy.optimize.linear_sum_assignment`). A larger team is halved, and its slots
    with it, along the axis on which the slots spread wider: the half of the agents with the
    smaller coordinates takes the half of the slots with the smaller ones (ties by index),
    and so on until each part has at most ``block`` agents, each then assigned exactly.
    O(N log N + N·block²) time, O(N + block²) memory: 0.02 s for 1000 agents, 1.5 s for
    100 000. For 1000 agents forming a grid from a random box the summed squared distance
    comes within 0.2 % of the optimum (0.3 s to compute exactly).

    Parameters
    ----------
    positions : array_like, shape (N, 2)
        Start positions.
    h : array_like, shape (N, 2)
        Formation offsets.
    fixed : int, optional
        An agent that keeps its own slot (the leader, whose slot the target places).
    block : int
        The largest part assigned exactly (>= 1).

    Returns
    -------
    numpy.ndarray, shape (N,)
        ``slot[i]``: the index of agent ``i``'s offset, a permutation of ``0..N-1``; agent
        ``i``'s new offset is ``h[slot[i]]``.

    Examples
    --------
    >>> assign([[4.0, 0.0], [0.0, 0.0]], [[0.0, 0.0], [1.0, 0.0]]).tolist()
    [1, 0]
    >>> assign([[4.0, 0.0], [0.0, 0.0]], [[0.0, 0.0], [1.0, 0.0]], fixed=0).tolist()
    [0, 1]
    """
    from scipy.optimize import linear_sum_assignment
    from scipy.spatial.distance import cdist

    _reference(positions, h, None)  # checks the shapes
    if isinstance(block, bool) or not isinstance(block, Integral) or block < 1:
        raise ValueError(f"block must be an integer >= 1, got {_show(block)}")
    x, h = np.asarray(positions, dtype=float), np.asarray(h, dtype=float)
    n = len(h)
    free = np.arange(n) if fixed is None else np.delete(np.arange(n), _agent(fixed, n, "fixed"))
    slot = np.arange(n)
    parts = [(free, free)]                      # agents and the slots they share
    while parts:
        agents, slots = parts.pop()
        if len(agents) <= block:
            rows, columns = linear_sum_assignment(cdist(x[agents], h[slots], "sqeuclidean"))
            slot[agents[rows]] = slots[columns]
            continue
        axis = int(np.ptp(h[slots, 1]) > np.ptp(h[slots, 0]))
        agents = agents[np.argsort(x[agents, axis], kind="stable")]
        slots = slots[np.argsort(h[slots, axis], kind="stable")]
        half = len(agents) // 2
        parts += [(agents[:half], slots[:half]), (agents[half:], slots[half:])]
    return slot
