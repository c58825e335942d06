"""Artificial potentials and the sampled-heading planner.

Reference
---------
*Formation Control and Obstacle Avoidance in Second-Order Multi-agent Systems*
(the report), §II.B (potential fields, eq. 9), §III.C (planner, eq. 19–21).
Equations are quoted with the report's typos corrected:

- eq. 20, attraction to the goal ``P_g``::

      U_a(P) = w_a * |P_g - P|**2

- eq. 21, Gaussian obstacle potential of an agent of radius ``R`` and an obstacle of
  radius ``r`` whose centres are ``d`` apart, summed over the obstacles::

      U_ob(P) = sum_m  w_2 * exp(-(d_m**2 - R**2 - r_m**2) / sigma**2)

- eq. 9, the classical repulsion, kept for comparison, with ``rho = d - R - r`` the
  distance between the two surfaces::

      U_rep(P) = sum_m  1/2 * eta * (1/rho_m - 1/rho_0)**2   if rho_m <= rho_0, else 0

- eq. 19 (§III.C), the planner: from the current position ``P`` evaluate the total
  potential ``U_a + U_ob`` at the K points ``P + lambda * (cos theta_k, sin theta_k)``,
  ``theta_k = 2 pi k / K``, and head for the smallest. The report's "360/9" is read as
  K = 9 headings 40 degrees apart; K is a parameter.

Conventions
-----------
Points ``p`` have shape ``(..., 2)``: ``(N, 2)`` for N agents, ``(N, K, 2)`` for the
planner's candidates, ``(2,)`` for one point. Obstacles are ``centers`` ``(M, 2)`` and
``radii`` ``(M,)``; M may be 0. Per-agent arrays (``agent_radius`` of shape ``(N,)``,
``goal`` of shape ``(N, 2)``) align with the *leading* axes of ``p``, so a radius per agent
is broadcast over the K candidates of that agent. Potentials have shape ``(...)`` and
gradients ``(..., 2)``; gradients are with respect to the agent position ``P``.

Everything is vectorized over agents × headings × obstacles; the largest temporaries are
``(..., M)`` (``(N, K, M)`` in the planner), never ``(N, K, M, 2)``.

Walls (an addition to the report) are line segments with a half-thickness ``r``; their
potential is eq. 21 or eq. 9 with ``d`` the distance from ``P`` to the nearest point of the
segment, i.e. that of a circular obstacle of radius ``r`` at that point.

Each obstacle potential (eq. 21, eq. 9, and any other) is a registered kind of
:mod:`pmform.core.kinds`, which states its per-pair formula once; this module sums a kind over
obstacles, walls and candidate points, and the compiled loops of :mod:`pmform.sim.kernels`
call the same formula.

The module reads top to bottom: parameters, geometry, eq. 20, eq. 21, eq. 9, dispatch,
walls, then the planner of eq. 19.
"""

from __future__ import annotations

import functools
import numbers
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from . import kinds
from .kinds.gaussian import EXP_MAX, EXP_MIN

__all__ = [
    "EXP_MAX",
    "EXP_MIN",
    "PotentialParams",
    "attraction",
    "attraction_gradient",
    "candidate_potentials",
    "classical_repulsion",
    "classical_repulsion_gradient",
    "gaussian_obstacle",
    "gaussian_obstacle_gradient",
    "heading_directions",
    "influence_distance",
    "nearest_wall_points",
    "obstacle_gradient",
    "obstacle_potential",
    "plan_headings",
    "segment_offsets",
    "surface_distance",
    "total_potential",
    "wall_distance",
    "wall_gradient",
    "wall_potential",
]


def __getattr__(name: str) -> Any:
    """``KINDS``: the obstacle potentials understood by :func:`obstacle_potential`, read
    from the registry (:func:`pmform.core.kinds.names`) when asked, so it includes kinds
    registered later."""
    if name == "KINDS":
        return kinds.names()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# --------------------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PotentialParams:
    """Weights of the potentials (eq. 9, 20, 21) and of the planner (eq. 19).

    Parameters
    ----------
    kind : str
        Obstacle potential, a registered kind (:mod:`pmform.core.kinds`): ``"gaussian"``
        (eq. 21), ``"classical"`` (eq. 9), or one registered beside them.
    w_a : float
        Attraction weight ``w_a`` of eq. 20, ``>= 0``.
    w2 : float
        Gaussian weight ``w_2`` of eq. 21, ``>= 0``.
    sigma : float
        Gaussian width ``σ`` of eq. 21, ``> 0``.
    eta : float
        Repulsion gain ``η`` of eq. 9, ``>= 0``.
    rho0 : float
        Influence distance ``ρ₀`` of eq. 9 (between surfaces), ``> 0``.
    headings : int
        Number K of sampled headings of the planner (§III.C), ``>= 2``.
    step : float
        Look-ahead step ``λ`` of the planner (eq. 19), ``> 0``.
    rho_floor : float
        Floor applied to the surface distance ``ρ`` in eq. 9 so that the repulsion stays
        finite on contact or penetration (``ρ <= 0``), ``> 0``. An addition to the report.
    team_weight, team_sigma : float
        Weight ``>= 0`` and width ``> 0`` of the repulsion between two agents: eq. 21 with
        both agents' radii (an addition to the report, which avoids obstacles only).
    team_range : float
        Surface distance ``> 0`` within which two agents repel.
    options : mapping of str to float
        The parameters of a registered kind that are not fields here, by key name
        (checked against the kind's :class:`pmform.core.registry.NumberKey` ranges).

    Raises
    ------
    ValueError
        If a field is out of range; the message names the field, its value and what
        was expected, e.g. ``potential.sigma = -1.0: expected a positive number``.

    Examples
    --------
    >>> PotentialParams(sigma=2.0).sigma
    2.0
    >>> PotentialParams(sigma=-1.0)
    Traceback (most recent call last):
    ...
    ValueError: potential.sigma = -1.0: expected a positive number
    """

    kind: str = "gaussian"
    w_a: float = 1.0
    w2: float = 1.0
    sigma: float = 1.0
    eta: float = 1.0
    rho0: float = 5.0
    headings: int = 9
    step: float = 1.0
    rho_floor: float = 1e-3
    team_weight: float = 100.0
    team_sigma: float = 1.5
    team_range: float = 3.0
    options: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        kind = kinds.get(self.kind)
        options = dict(self.options)
        for name, key in kind.keys.items():
            if name in options and not key.accepts(options[name]):
                raise ValueError(f"potential.{name} = {options[name]!r}: "
                                 f"expected {key.expectation()}")
        missing = [name for name in kind.parameters
                   if name not in options and not hasattr(self, name)]
        for name in missing:
            if name not in kind.keys:
                raise ValueError(f"potential kind {self.kind!r} reads {name!r}, which is "
                                 "neither a PotentialParams field nor one of its keys")
            options[name] = float(kind.keys[name].default)
        object.__setattr__(self, "options", options)
        positive = {"sigma", "rho0", "step", "rho_floor", "team_sigma", "team_range"}
        non_negative = {"w_a", "w2", "eta", "team_weight"}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in positive | non_negative:
                strict = f.name in positive
                ok = (
                    isinstance(value, numbers.Real)
                    and not isinstance(value, bool)
                    and np.isfinite(value)
                    and (value > 0 if strict else value >= 0)
                )
                if not ok:
                    expected = "a positive number" if strict else "a non-negative number"
                    raise ValueError(f"potential.{f.name} = {value!r}: expected {expected}")
                object.__setattr__(self, f.name, float(value))
        k = self.headings
        if not isinstance(k, numbers.Integral) or isinstance(k, bool) or k < 2:
            raise ValueError(f"potential.headings = {k!r}: expected an integer >= 2")
        object.__setattr__(self, "headings", int(k))

    def __hash__(self) -> int:
        return hash((self.kind, self.w_a, self.w2, self.sigma, self.eta, self.rho0,
                     self.headings, self.step, self.rho_floor, self.team_weight,
                     self.team_sigma, self.team_range, tuple(sorted(self.options.items()))))

    def arguments(self) -> tuple[float, float, float]:
        """The parameters ``a, b, c`` its kind's functions take (zeros fill empty slots)."""
        values = [float(self.options[name]) if name in self.options else getattr(self, name)
                  for name in kinds.get(self.kind).parameters]
        return tuple(values + [0.0] * (kinds.SLOTS - len(values)))  # type: ignore[return-value]


# --------------------------------------------------------------------------------------
# Geometry: points, obstacles, per-agent arrays and centre distances
# --------------------------------------------------------------------------------------


def _points(p: ArrayLike) -> np.ndarray:
    """``p`` as a float array of shape ``(..., 2)``."""
    p = np.asarray(p, dtype=float)
    if p.ndim == 0 or p.shape[-1] != 2:
        raise ValueError(f"points must have shape (..., 2), got {p.shape}")
    return p


def _obstacles(centers: ArrayLike, radii: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Obstacle centres ``(M, 2)`` and radii ``(M,)`` as float arrays (M may be 0)."""
    c = np.asarray(centers, dtype=float)
    if c.size == 0:
        c = c.reshape(0, 2)
    if c.ndim != 2 or c.shape[1] != 2:
        raise ValueError(f"centers must have shape (M, 2), got {c.shape}")
    r = np.asarray(radii, dtype=float)
    if r.shape not in ((), c.shape[:1]):
        raise ValueError(f"radii must have shape ({c.shape[0]},), got {r.shape}")
    return c, np.broadcast_to(r, c.shape[:1])


def _per_agent(value: ArrayLike, batch_ndim: int, name: str,
               point: bool = False) -> np.ndarray:
    """Align a per-agent array with the leading axes of points of ``batch_ndim`` axes.

    A radius of shape ``(N,)`` used with points ``(N, K, 2)`` becomes ``(N, 1)``; a goal of
    shape ``(N, 2)`` used with points ``(N, K, 2)`` becomes ``(N, 1, 2)``.
    """
    a = np.asarray(value, dtype=float)
    lead = a.shape[:-1] if point else a.shape
    if point and (a.ndim == 0 or a.shape[-1] != 2):
        raise ValueError(f"{name} must have shape (..., 2), got {a.shape}")
    if len(lead) > batch_ndim:
        raise ValueError(f"{name} has shape {a.shape}, too many axes for the points")
    pad = (1,) * (batch_ndim - len(lead))
    return a.reshape(lead + pad + ((2,) if point else ()))


def _offsets(p: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Components ``(dx, dy)`` of ``P - c_m``, each of shape ``(..., M)``."""
    return p[..., 0, None] - c[:, 0], p[..., 1, None] - c[:, 1]


def _geometry(p: ArrayLike, centers: ArrayLike, radii: ArrayLike,
              agent_radius: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(dx, dy, R, r)``: offsets ``P - c_m`` (each ``(..., M)``), the agent radius aligned
    with them (``(..., 1)``) and the obstacle radii ``(M,)``: what every obstacle term needs."""
    p = _points(p)
    c, r = _obstacles(centers, radii)
    R = _per_agent(agent_radius, p.ndim - 1, "agent_radius")[..., None]
    dx, dy = _offsets(p, c)
    return dx, dy, R, r


def surface_distance(p: ArrayLike, centers: ArrayLike, radii: ArrayLike,
                     agent_radius: ArrayLike) -> np.ndarray:
    """Distance between the agent's and each obstacle's surface, ``ρ = d - R - r``.

    Parameters
    ----------
    p : array_like, shape (..., 2)
        Agent positions (or candidate positions).
    centers : array_like, shape (M, 2)
        Obstacle centres.
    radii : array_like, shape (M,)
        Obstacle radii.
    agent_radius : float or array_like, shape (N,)
        Agent radius, per agent along the first axis of ``p``.

    Returns
    -------
    ndarray, shape (..., M)
        ``ρ`` of eq. 9; negative on penetration.

    Examples
    --------
    >>> surface_distance([[0.0, 0.0]], [[5.0, 0.0]], [1.0], 0.5).tolist()
    [[3.5]]
    """
    dx, dy, R, r = _geometry(p, centers, radii, agent_radius)
    return np.sqrt(dx * dx + dy * dy) - R - r


# --------------------------------------------------------------------------------------
# eq. 20: attraction to the goal
# --------------------------------------------------------------------------------------


def attraction(p: ArrayLike, goal: ArrayLike, w_a: float) -> np.ndarray:
    """Attractive potential of eq. 20, ``U_a = w_a·|P_g - P|²``.

    Parameters
    ----------
    p : array_like, shape (..., 2)
        Positions ``P``.
    goal : array_like, shape (2,) or (N, 2)
        Goal ``P_g``, shared or per agent (aligned with the first axis of ``p``).
    w_a : float
        Weight ``w_a``.

    Returns
    -------
    ndarray, shape (...)

    Examples
    --------
    >>> float(attraction([0.0, 0.0], [3.0, 4.0], w_a=2.0))
    50.0
    """
    p = _points(p)
    e = _per_agent(goal, p.ndim - 1, "goal", point=True) - p
    return w_a * np.einsum("...j,...j->...", e, e)


def attraction_gradient(p: ArrayLike, goal: ArrayLike, w_a: float) -> np.ndarray:
    """Gradient of eq. 20 with respect to ``P``, ``∇U_a = -2·w_a·(P_g - P)``.

    Parameters
    ----------
    p, goal, w_a
        As in :func:`attraction`.

    Returns
    -------
    ndarray, shape (..., 2)

    Examples
    --------
    >>> attraction_gradient([0.0, 0.0], [3.0, 4.0], w_a=1.0).tolist()
    [-6.0, -8.0]
    """
    p = _points(p)
    goal = _per_agent(goal, p.ndim - 1, "goal", point=True)
    return -2.0 * w_a * (goal - p)


# --------------------------------------------------------------------------------------
# eq. 21: Gaussian obstacle potential
# --------------------------------------------------------------------------------------


GAUSSIAN = kinds.get("gaussian")
"""eq. 21 (:mod:`pmform.core.kinds.gaussian`)."""

CLASSICAL = kinds.get("classical")
"""eq. 9 (:mod:`pmform.core.kinds.classical`)."""


def _pair_sum(geometry: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
              kind: kinds.PotentialKind, arguments: tuple[float, float, float]) -> np.ndarray:
    """A kind's potential summed over the last axis, from ``(dx, dy, R, r)``: the offsets
    of ``P`` from each obstacle's nearest centre point and the radii."""
    dx, dy, R, r = geometry
    return np.sum(kind.value(dx * dx + dy * dy, R, r, *arguments), axis=-1)


def _pair_sum_gradient(geometry: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
                       kind: kinds.PotentialKind,
                       arguments: tuple[float, float, float]) -> np.ndarray:
    """Gradient of :func:`_pair_sum` with respect to ``P``: ``Σ 2·slope·(dx, dy)``."""
    dx, dy, R, r = geometry
    twice = 2.0 * np.broadcast_to(kind.slope(dx * dx + dy * dy, R, r, *arguments), dx.shape)
    gx = np.einsum("...m,...m->...", twice, dx)
    gy = np.einsum("...m,...m->...", twice, dy)
    return np.stack([gx, gy], axis=-1)


def gaussian_obstacle(p: ArrayLike, centers: ArrayLike, radii: ArrayLike,
                      agent_radius: ArrayLike, w2: float, sigma: float) -> np.ndarray:
    """Gaussian obstacle potential of eq. 21, summed over the obstacles.

    ``U_ob = Σ_m w_2·exp(-(d_m² - R² - r_m²)/σ²)``, with ``d_m = |P - c_m|``.

    Parameters
    ----------
    p : array_like, shape (..., 2)
        Agent positions ``P``.
    centers : array_like, shape (M, 2)
        Obstacle centres ``c_m``.
    radii : array_like, shape (M,)
        Obstacle radii ``r_m``.
    agent_radius : float or array_like, shape (N,)
        Agent radius ``R``, per agent along the first axis of ``p``.
    w2 : float
        Weight ``w_2``.
    sigma : float
        Width ``σ``.

    Returns
    -------
    ndarray, shape (...)
        Zero when there is no obstacle. The exponent is clipped to
        ``[EXP_MIN, EXP_MAX]`` so the value is always finite.

    Examples
    --------
    With ``d² - R² - r² = σ²`` the potential is ``w_2/e``:

    >>> round(float(gaussian_obstacle([0.0, 0.0], [[3.0, 0.0]], [2.0], 2.0, 1.0, 1.0)), 6)
    0.367879
    """
    return _pair_sum(_geometry(p, centers, radii, agent_radius), GAUSSIAN, (w2, sigma, 0.0))


def gaussian_obstacle_gradient(p: ArrayLike, centers: ArrayLike, radii: ArrayLike,
                               agent_radius: ArrayLike, w2: float,
                               sigma: float) -> np.ndarray:
    """Gradient of eq. 21 with respect to ``P``.

    ``∇U_ob = Σ_m -(2/σ²)·U_m·(P - c_m)``, with ``U_m`` the term of obstacle m. It points
    toward the obstacle centre, so ``-∇U_ob`` pushes the agent away. Where the exponent
    is clipped at ``EXP_MAX`` (deep penetration) the magnitude saturates and the
    direction stays exact.

    Parameters
    ----------
    p, centers, radii, agent_radius, w2, sigma
        As in :func:`gaussian_obstacle`.

    Returns
    -------
    ndarray, shape (..., 2)

    Examples
    --------
    >>> g = gaussian_obstacle_gradient([0.0, 0.0], [[3.0, 0.0]], [2.0], 2.0, 1.0, 1.0)
    >>> round(float(g[0]), 6), float(abs(g[1]))  # -(2/σ²)·e^-1·(0 - 3, 0 - 0)
    (2.207277, 0.0)
    """
    return _pair_sum_gradient(_geometry(p, centers, radii, agent_radius), GAUSSIAN,
                              (w2, sigma, 0.0))


# --------------------------------------------------------------------------------------
# eq. 9: classical repulsion (for comparison)
# --------------------------------------------------------------------------------------


def classical_repulsion(p: ArrayLike, centers: ArrayLike, radii: ArrayLike,
                        agent_radius: ArrayLike, eta: float, rho0: float, *,
                        rho_floor: float = 1e-3) -> np.ndarray:
    """Classical repulsive potential of eq. 9, summed over the obstacles.

    ``U_rep = Σ_m ½·η·(1/ρ_m - 1/ρ₀)²`` where ``ρ_m = d_m - R - r_m <= ρ₀``, else 0.

    Parameters
    ----------
    p : array_like, shape (..., 2)
        Agent positions ``P``.
    centers : array_like, shape (M, 2)
        Obstacle centres.
    radii : array_like, shape (M,)
        Obstacle radii.
    agent_radius : float or array_like, shape (N,)
        Agent radius ``R``, per agent along the first axis of ``p``.
    eta : float
        Gain ``η``.
    rho0 : float
        Influence distance ``ρ₀`` between the surfaces.
    rho_floor : float, optional
        ``ρ`` is clipped to at least this value, so the potential is finite on contact
        and penetration (``ρ <= 0``): there it is held at ``½·η·(1/ρ_floor - 1/ρ₀)²``.

    Returns
    -------
    ndarray, shape (...)

    Examples
    --------
    ``ρ = 2``, ``ρ₀ = 4``: ``½·(1/2 - 1/4)² = 1/32``; beyond ``ρ₀`` it is exactly zero.

    >>> float(classical_repulsion([0.0, 0.0], [[3.0, 0.0]], [0.5], 0.5, 1.0, 4.0))
    0.03125
    >>> float(classical_repulsion([0.0, 0.0], [[9.0, 0.0]], [0.5], 0.5, 1.0, 4.0))
    0.0
    """
    return _pair_sum(_geometry(p, centers, radii, agent_radius), CLASSICAL,
                     (eta, rho0, rho_floor))


def classical_repulsion_gradient(p: ArrayLike, centers: ArrayLike, radii: ArrayLike,
                                 agent_radius: ArrayLike, eta: float, rho0: float, *,
                                 rho_floor: float = 1e-3) -> np.ndarray:
    """Gradient of eq. 9 with respect to ``P``.

    ``∇U_rep = Σ_m -η·(1/ρ_m - 1/ρ₀)·(1/ρ_m²)·(P - c_m)/d_m`` inside ``ρ₀``, else 0.
    It vanishes continuously at ``ρ = ρ₀``. Below ``rho_floor`` the magnitude is held at
    its value there and the direction (away from the obstacle under ``-∇``) stays exact;
    an agent exactly at an obstacle centre gets a zero gradient.

    Parameters
    ----------
    p, centers, radii, agent_radius, eta, rho0, rho_floor
        As in :func:`classical_repulsion`.

    Returns
    -------
    ndarray, shape (..., 2)

    Examples
    --------
    ``ρ = 2``, ``ρ₀ = 4``: ``dU/dρ = -(1/2 - 1/4)/4 = -1/16`` along ``(P - c)/d = (-1, 0)``.

    >>> g = classical_repulsion_gradient([0.0, 0.0], [[3.0, 0.0]], [0.5], 0.5, 1.0, 4.0)
    >>> g.tolist()
    [0.0625, 0.0]
    """
    return _pair_sum_gradient(_geometry(p, centers, radii, agent_radius), CLASSICAL,
                              (eta, rho0, rho_floor))


# --------------------------------------------------------------------------------------
# Dispatch on the kind of obstacle potential, and the total potential
# --------------------------------------------------------------------------------------


def obstacle_potential(p: ArrayLike, centers: ArrayLike, radii: ArrayLike,
                       agent_radius: ArrayLike, params: PotentialParams) -> np.ndarray:
    """Obstacle potential of the kind ``params.kind``: eq. 21, eq. 9 or a registered one.

    Parameters
    ----------
    p, centers, radii, agent_radius
        As in :func:`gaussian_obstacle`.
    params : PotentialParams

    Returns
    -------
    ndarray, shape (...)
    """
    return _kind_sum(_geometry(p, centers, radii, agent_radius), params)


def obstacle_gradient(p: ArrayLike, centers: ArrayLike, radii: ArrayLike,
                      agent_radius: ArrayLike, params: PotentialParams) -> np.ndarray:
    """Gradient of :func:`obstacle_potential` with respect to ``P``.

    Parameters
    ----------
    p, centers, radii, agent_radius
        As in :func:`gaussian_obstacle`.
    params : PotentialParams

    Returns
    -------
    ndarray, shape (..., 2)
    """
    return _kind_sum_gradient(_geometry(p, centers, radii, agent_radius), params)


def _kind_sum(geometry: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
              params: PotentialParams) -> np.ndarray:
    """The potential of ``params.kind`` summed over the last axis, from ``(dx, dy, R, r)``."""
    return _pair_sum(geometry, kinds.get(params.kind), params.arguments())


def _kind_sum_gradient(geometry: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
                       params: PotentialParams) -> np.ndarray:
    """Gradient of :func:`_kind_sum`."""
    return _pair_sum_gradient(geometry, kinds.get(params.kind), params.arguments())


# --------------------------------------------------------------------------------------
# Walls: the same potentials measured from the nearest point of a line segment
# --------------------------------------------------------------------------------------


def _walls(starts: ArrayLike, ends: ArrayLike,
           radii: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Wall end points ``(W, 2)`` twice and half-thicknesses ``(W,)`` as float arrays."""
    a, r = _obstacles(starts, radii)
    b, _ = _obstacles(ends, r)
    if b.shape != a.shape:
        raise ValueError(f"ends must have shape {a.shape} like starts, got {b.shape}")
    return a, b, r


def segment_offsets(ax: np.ndarray | float, ay: np.ndarray | float, ex: np.ndarray | float,
                    ey: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """Offset ``(dx, dy) = P - q`` of a point from the nearest point ``q`` of a segment.

    The segment runs from ``A`` to ``A + E``; ``(ax, ay) = P - A`` and ``(ex, ey) = E`` are
    given as components, broadcast against each other (points x walls, or pairs), and
    ``q = A + t·E`` with ``t = clip((P - A)·E / |E|², 0, 1)``.

    Returns
    -------
    dx, dy : ndarray
        Components, of the broadcast shape.

    Examples
    --------
    >>> dx, dy = segment_offsets(np.array([2.0, -1.0]), np.array([3.0, 1.0]), 4.0, 0.0)
    >>> dx.tolist(), dy.tolist()      # beside the segment, and beyond its start
    ([0.0, -1.0], [3.0, 1.0])
    """
    length2 = ex * ex + ey * ey
    t = np.divide(ax * ex + ay * ey, length2, out=np.zeros(np.broadcast(ax, ex).shape),
                  where=length2 > 0)
    np.clip(t, 0.0, 1.0, out=t)
    return ax - t * ex, ay - t * ey


def _segment_geometry(
    p: ArrayLike, starts: ArrayLike, ends: ArrayLike, radii: ArrayLike, agent_radius: ArrayLike,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(dx, dy, R, r)`` as :func:`_geometry`, with ``(dx, dy) = P - q_w`` the offset of
    ``P`` from the nearest point ``q_w`` of each wall's centre line (see
    :func:`segment_offsets`)."""
    p = _points(p)
    a, b, r = _walls(starts, ends, radii)
    R = _per_agent(agent_radius, p.ndim - 1, "agent_radius")[..., None]
    ax, ay = _offsets(p, a)                                   # P - a_w, each (..., W)
    ex, ey = (b - a).T
    return *segment_offsets(ax, ay, ex, ey), R, r


def nearest_wall_points(p: ArrayLike, starts: ArrayLike, ends: ArrayLike) -> np.ndarray:
    """The nearest point of each segment ``[a_w, b_w]`` to each point ``P``.

    Parameters
    ----------
    p : array_like, shape (..., 2)
    starts, ends : array_like, shape (W, 2)
        End points ``a_w`` and ``b_w`` of the segments.

    Returns
    -------
    ndarray, shape (..., W, 2)

    Examples
    --------
    >>> nearest_wall_points([[1.0, 3.0], [-2.0, 1.0]], [[0.0, 0.0]], [[4.0, 0.0]]).tolist()
    [[[1.0, 0.0]], [[0.0, 0.0]]]
    """
    p = _points(p)
    dx, dy, _, _ = _segment_geometry(p, starts, ends, np.zeros(len(np.asarray(starts))), 0.0)
    return np.stack([p[..., 0, None] - dx, p[..., 1, None] - dy], axis=-1)


def wall_distance(p: ArrayLike, starts: ArrayLike, ends: ArrayLike, radii: ArrayLike,
                  agent_radius: ArrayLike) -> np.ndarray:
    """Distance between the agent's surface and each wall's, ``ρ = d - R - r``.

    ``d`` is the distance from ``P`` to the nearest point of the wall's centre line and
    ``r`` the wall's half-thickness: a wall is the set of points within ``r`` of a segment
    (a pymunk ``Segment`` of that radius).

    Parameters
    ----------
    p : array_like, shape (..., 2)
        Agent positions.
    starts, ends : array_like, shape (W, 2)
        End points of the walls' centre lines.
    radii : array_like, shape (W,)
        Half-thicknesses ``r``.
    agent_radius : float or array_like, shape (N,)

    Returns
    -------
    ndarray, shape (..., W)

    Examples
    --------
    >>> wall_distance([[1.0, 3.0]], [[0.0, 0.0]], [[4.0, 0.0]], [0.5], 1.0).tolist()
    [[1.5]]
    """
    dx, dy, R, r = _segment_geometry(p, starts, ends, radii, agent_radius)
    return np.sqrt(dx * dx + dy * dy) - R - r


def wall_potential(p: ArrayLike, starts: ArrayLike, ends: ArrayLike, radii: ArrayLike,
                   agent_radius: ArrayLike, params: PotentialParams) -> np.ndarray:
    """Obstacle potential of walls: eq. 21 or eq. 9 (by ``params.kind``) with ``d`` the
    distance from ``P`` to the nearest point of each wall, summed over the walls.

    Gaussian: ``U_w = Σ_w w_2·exp(-(d_w² - R² - r_w²)/σ²)``; classical:
    ``U_w = Σ_w ½·η·(1/ρ_w - 1/ρ₀)²`` inside ``ρ₀``, with ``ρ_w = d_w - R - r_w``. A wall
    acts on an agent like a circular obstacle of radius ``r_w`` centred at the wall's
    nearest point.

    Parameters
    ----------
    p : array_like, shape (..., 2)
        Agent positions ``P``.
    starts, ends : array_like, shape (W, 2)
        End points of the walls' centre lines.
    radii : array_like, shape (W,)
        Half-thicknesses ``r_w``.
    agent_radius : float or array_like, shape (N,)
    params : PotentialParams

    Returns
    -------
    ndarray, shape (...)

    Examples
    --------
    Beside a wall the potential is that of a circle at the foot of the perpendicular:

    >>> params = PotentialParams(w2=1.0, sigma=1.0)
    >>> wall = float(wall_potential([2.0, 3.0], [[0.0, 0.0]], [[4.0, 0.0]], [1.0], 1.0, params))
    >>> circle = float(obstacle_potential([2.0, 3.0], [[2.0, 0.0]], [1.0], 1.0, params))
    >>> wall == circle
    True
    """
    return _kind_sum(_segment_geometry(p, starts, ends, radii, agent_radius), params)


def wall_gradient(p: ArrayLike, starts: ArrayLike, ends: ArrayLike, radii: ArrayLike,
                  agent_radius: ArrayLike, params: PotentialParams) -> np.ndarray:
    """Gradient of :func:`wall_potential` with respect to ``P``.

    The distance to a segment has gradient ``(P - q_w)/d_w`` (the nearest point moves along
    the segment, perpendicular to ``P - q_w``, or sits at an end), so the gradient is that
    of a circular obstacle centred at ``q_w``; ``-∇U_w`` points away from the wall.

    Parameters
    ----------
    p, starts, ends, radii, agent_radius, params
        As in :func:`wall_potential`.

    Returns
    -------
    ndarray, shape (..., 2)
    """
    return _kind_sum_gradient(_segment_geometry(p, starts, ends, radii, agent_radius), params)


def influence_distance(params: PotentialParams, agent_radius: float,
                       obstacle_radius: float) -> float:
    """Surface distance ``d - R - r`` beyond which an obstacle's potential is negligible.

    The kind's ``reach`` says it: for the classical repulsion (eq. 9) the potential is
    exactly zero beyond ``ρ₀``; for the Gaussian (eq. 21), ``w2·exp(-(d² - R² - r²)/σ²) <
    w2·e^-30`` once ``d² > R² + r² + 30σ²``, and the returned gap is a safe bound for the
    largest radii given.

    Parameters
    ----------
    params : PotentialParams
    agent_radius, obstacle_radius : float
        Largest agent and obstacle radius.

    Returns
    -------
    float

    Examples
    --------
    >>> influence_distance(PotentialParams(kind="classical", rho0=5.0), 1.0, 3.0)
    5.0
    """
    return float(kinds.get(params.kind).reach(*params.arguments(), float(agent_radius),
                                              float(obstacle_radius)))


def total_potential(p: ArrayLike, goal: ArrayLike, centers: ArrayLike, radii: ArrayLike,
                    agent_radius: ArrayLike, params: PotentialParams, *,
                    walls: tuple[ArrayLike, ArrayLike, ArrayLike] | None = None) -> np.ndarray:
    """Total potential of the planner, ``U = U_a + U_ob`` (eq. 20 + eq. 21 or eq. 9), plus
    :func:`wall_potential` when there are walls.

    Parameters
    ----------
    p : array_like, shape (..., 2)
        Positions.
    goal : array_like, shape (2,) or (N, 2)
        Goal, shared or per agent.
    centers, radii, agent_radius
        As in :func:`gaussian_obstacle`.
    params : PotentialParams
    walls : tuple of (starts, ends, radii), optional
        Wall segments, as in :func:`wall_potential`.

    Returns
    -------
    ndarray, shape (...)

    Examples
    --------
    >>> params = PotentialParams()
    >>> float(total_potential([0.0, 0.0], [1.0, 0.0], np.empty((0, 2)), [], 0.5, params))
    1.0
    """
    total = attraction(p, goal, params.w_a) + obstacle_potential(p, centers, radii,
                                                                 agent_radius, params)
    if walls is not None:
        total += wall_potential(p, *walls, agent_radius, params)
    return total


# --------------------------------------------------------------------------------------
# §III.C, eq. 19: the sampled-heading planner
# --------------------------------------------------------------------------------------


@functools.lru_cache(maxsize=16)
def heading_directions(k: int) -> np.ndarray:
    """The K unit headings ``(cos θ_k, sin θ_k)``, ``θ_k = 2πk/K``, k = 0..K-1 (§III.C).

    The array is computed once per K and returned read-only.

    Heading ``K - k`` is built as the exact mirror ``(x, -y)`` of heading ``k``, so a
    situation symmetric about the x axis gives bit-identical candidate potentials and the
    planner's tie-break (lowest k) is deterministic. Components within 1e-15 of zero
    (``cos π/2``, ``sin π``) are set to exactly zero.

    Parameters
    ----------
    k : int
        Number of headings K, ``>= 1``.

    Returns
    -------
    ndarray, shape (K, 2)

    Examples
    --------
    >>> heading_directions(4).tolist()
    [[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]]
    """
    if not isinstance(k, numbers.Integral) or isinstance(k, bool) or k < 1:
        raise ValueError(f"headings = {k!r}: expected an integer >= 1")
    idx = np.arange(k)
    theta = 2.0 * np.pi * np.minimum(idx, k - idx) / k      # angle in [0, π]
    sign = np.where(2 * idx > k, -1.0, 1.0)                  # lower half-plane for k > K/2
    u = np.stack([np.cos(theta), sign * np.sin(theta)], axis=-1)
    u[np.abs(u) < 1e-15] = 0.0                               # exact axis headings
    u.flags.writeable = False
    return u


def candidate_potentials(p: ArrayLike, goal: ArrayLike, centers: ArrayLike, radii: ArrayLike,
                         agent_radius: ArrayLike, params: PotentialParams, *,
                         walls: tuple[ArrayLike, ArrayLike, ArrayLike] | None = None) -> np.ndarray:
    """Total potential at the K candidate points ``P + λ·u_k`` of eq. 19.

    ``total_potential(p[..., None, :] + λ·u, ...)``, with the agent's radius and goal
    aligned with its K candidates; the largest temporaries are ``(..., K, M)``.

    Parameters
    ----------
    p : array_like, shape (..., 2)
        Current positions, typically ``(N, 2)``.
    goal : array_like, shape (2,) or (N, 2)
        Goal, shared or per agent.
    centers, radii, agent_radius
        As in :func:`gaussian_obstacle`.
    params : PotentialParams
        ``headings`` (K), ``step`` (λ) and the potential weights.
    walls : tuple of (starts, ends, radii), optional
        Wall segments, as in :func:`wall_potential`; their potential is evaluated at the
        candidates directly (walls are few).

    Returns
    -------
    ndarray, shape (..., K)
        Column k is the total potential one step along heading k.
    """
    p = _points(p)
    cand = p[..., None, :] + params.step * heading_directions(params.headings)  # (..., K, 2)
    return total_potential(cand, goal, centers, radii, agent_radius, params, walls=walls)


def plan_headings(p: ArrayLike, goal: ArrayLike, centers: ArrayLike, radii: ArrayLike,
                  agent_radius: ArrayLike, params: PotentialParams, *,
                  walls: tuple[ArrayLike, ArrayLike, ArrayLike] | None = None) -> np.ndarray:
    """Heading of least total potential for each agent: the planner of §III.C, eq. 19.

    Of the K candidates ``P + λ·(cos θ_k, sin θ_k)``, ``θ_k = 2πk/K``, the one with the
    smallest ``U_a + U_ob`` wins; ties go to the lowest k. Like any potential-field
    method this can settle in a local minimum; detecting that is the controller's job
    (compare :func:`candidate_potentials` with the potential at ``P``).

    Parameters
    ----------
    p : array_like, shape (N, 2)
        Current positions (any ``(..., 2)`` works).
    goal : array_like, shape (2,) or (N, 2)
        Goal, shared or per agent.
    centers, radii, agent_radius
        As in :func:`gaussian_obstacle`.
    params : PotentialParams
    walls : tuple of (starts, ends, radii), optional
        Wall segments, as in :func:`wall_potential`.

    Returns
    -------
    ndarray, shape (N, 2)
        One unit heading vector per agent.

    Examples
    --------
    No obstacle, goal straight ahead, K = 4:

    >>> params = PotentialParams(headings=4)
    >>> h = plan_headings([[0.0, 0.0]], [10.0, 0.0], np.empty((0, 2)), [], 0.5, params)
    >>> h.tolist()
    [[1.0, 0.0]]
    """
    totals = candidate_potentials(p, goal, centers, radii, agent_radius, params, walls=walls)
    return heading_directions(params.headings)[np.argmin(totals, axis=-1)]
