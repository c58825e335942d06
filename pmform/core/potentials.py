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

The module reads top to bottom: parameters, geometry, eq. 20, eq. 21, eq. 9, dispatch,
walls, then the planner of eq. 19.
"""

from __future__ import annotations

import functools
import numbers
from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    "EXP_MAX",
    "EXP_MIN",
    "KINDS",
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

#: Obstacle potentials understood by :func:`obstacle_potential`.
KINDS = ("gaussian", "classical")

#: Upper clip of the eq. 21 exponent. The exponent ``(R² + r² - d²)/σ²`` is large and
#: positive only on deep penetration with a small σ; clipping it keeps ``U`` below
#: ``w_2·e^600 ≈ w_2·3.8e260`` so that potential *and* gradient stay finite.
EXP_MAX = 600.0

#: Lower clip of the eq. 21 exponent. ``e^-700 ≈ 1e-304`` is negligible next to any other
#: term, and it keeps ``np.exp`` off its subnormal/underflow path, which is about 10–100
#: times slower than the normal one (far obstacles are the common case).
EXP_MIN = -700.0


# --------------------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PotentialParams:
    """Weights of the potentials (eq. 9, 20, 21) and of the planner (eq. 19).

    Parameters
    ----------
    kind : {"gaussian", "classical"}
        Obstacle potential: the Gaussian of eq. 21 or the classical repulsion of eq. 9.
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

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            expected = ", ".join(repr(k) for k in KINDS)
            raise ValueError(f"potential.kind = {self.kind!r}: expected one of {expected}")
        positive = {"sigma", "rho0", "step", "rho_floor"}
        non_negative = {"w_a", "w2", "eta"}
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


def _clipped_exp(a: np.ndarray) -> np.ndarray:
    """``exp(a)`` in place, with ``a`` first clipped to ``[EXP_MIN, EXP_MAX]``."""
    np.clip(a, EXP_MIN, EXP_MAX, out=a)
    return np.exp(a, out=a)


def _gaussian_terms(d2: np.ndarray, rr2: np.ndarray, sigma: float) -> np.ndarray:
    """Per-pair eq. 21 terms without the weight, ``exp(-(d² - R² - r²)/σ²)``."""
    a = rr2 - d2
    a *= 1.0 / sigma**2
    return _clipped_exp(a)


def _gaussian_sum(dx: np.ndarray, dy: np.ndarray, R: np.ndarray, r: np.ndarray, w2: float,
                  sigma: float) -> np.ndarray:
    """eq. 21 summed over the last axis, from the offsets ``(dx, dy)`` of ``P`` from each
    obstacle's nearest centre point."""
    return w2 * _gaussian_terms(dx * dx + dy * dy, R * R + r * r, sigma).sum(axis=-1)


def _gaussian_sum_gradient(dx: np.ndarray, dy: np.ndarray, R: np.ndarray, r: np.ndarray,
                           w2: float, sigma: float) -> np.ndarray:
    """Gradient of :func:`_gaussian_sum`, ``Σ -(2/σ²)·U_m·(dx, dy)``."""
    terms = _gaussian_terms(dx * dx + dy * dy, R * R + r * r, sigma)
    scale = -2.0 * w2 / sigma**2
    gx = np.einsum("...m,...m->...", terms, dx)
    gy = np.einsum("...m,...m->...", terms, dy)
    return scale * np.stack([gx, gy], axis=-1)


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
    return _gaussian_sum(*_geometry(p, centers, radii, agent_radius), w2, sigma)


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
    return _gaussian_sum_gradient(*_geometry(p, centers, radii, agent_radius), w2, sigma)


# --------------------------------------------------------------------------------------
# eq. 9: classical repulsion (for comparison)
# --------------------------------------------------------------------------------------


def _classical_factor(d: np.ndarray, rsum: np.ndarray, rho0: float, rho_floor: float,
                      out: np.ndarray | None = None) -> np.ndarray:
    """``(1/ρ - 1/ρ₀)⁺`` with ``ρ = max(d - R - r, ρ_floor)``, from the centre distance.

    Clipping the difference at zero switches the repulsion off beyond ``ρ₀``. Where the
    factor ``f`` is positive, ``1/ρ = f + 1/ρ₀``, which the gradient uses.
    """
    f = np.subtract(d, rsum, out=out)
    np.maximum(f, rho_floor, out=f)
    np.reciprocal(f, out=f)
    f -= 1.0 / rho0
    return np.maximum(f, 0.0, out=f)


def _classical_sum(dx: np.ndarray, dy: np.ndarray, R: np.ndarray, r: np.ndarray, eta: float,
                   rho0: float, rho_floor: float) -> np.ndarray:
    """eq. 9 summed over the last axis, from the offsets ``(dx, dy)`` of ``P`` from each
    obstacle's nearest centre point."""
    f = _classical_factor(np.sqrt(dx * dx + dy * dy), R + r, rho0, rho_floor)
    return 0.5 * eta * np.einsum("...m,...m->...", f, f)


def _classical_sum_gradient(dx: np.ndarray, dy: np.ndarray, R: np.ndarray, r: np.ndarray,
                            eta: float, rho0: float, rho_floor: float) -> np.ndarray:
    """Gradient of :func:`_classical_sum`."""
    d = np.sqrt(dx * dx + dy * dy)
    f = _classical_factor(d, R + r, rho0, rho_floor)
    inv_rho = f + 1.0 / rho0
    du_drho = -eta * f * inv_rho * inv_rho                   # dU/dρ, bounded by the floor
    # ∂ρ/∂P = (P - c)/d, a unit vector; zero where P = c (no defined direction).
    inv_d = np.divide(1.0, d, out=np.zeros_like(d), where=d > 0)
    gx = np.einsum("...m,...m,...m->...", du_drho, dx, inv_d)
    gy = np.einsum("...m,...m,...m->...", du_drho, dy, inv_d)
    return np.stack([gx, gy], axis=-1)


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
    return _classical_sum(*_geometry(p, centers, radii, agent_radius), eta, rho0, rho_floor)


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
    return _classical_sum_gradient(*_geometry(p, centers, radii, agent_radius), eta, rho0,
                                   rho_floor)


# --------------------------------------------------------------------------------------
# Dispatch on the kind of obstacle potential, and the total potential
# --------------------------------------------------------------------------------------


def obstacle_potential(p: ArrayLike, centers: ArrayLike, radii: ArrayLike,
                       agent_radius: ArrayLike, params: PotentialParams) -> np.ndarray:
    """Obstacle potential chosen by ``params.kind``: eq. 21 or eq. 9.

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
    """eq. 21 or eq. 9 (by ``params.kind``) from ``(dx, dy, R, r)``."""
    if params.kind == "gaussian":
        return _gaussian_sum(*geometry, params.w2, params.sigma)
    return _classical_sum(*geometry, params.eta, params.rho0, params.rho_floor)


def _kind_sum_gradient(geometry: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
                       params: PotentialParams) -> np.ndarray:
    """Gradient of :func:`_kind_sum`."""
    if params.kind == "gaussian":
        return _gaussian_sum_gradient(*geometry, params.w2, params.sigma)
    return _classical_sum_gradient(*geometry, params.eta, params.rho0, params.rho_floor)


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


NEGLIGIBLE_EXPONENT = 30.0
"""Beyond :func:`influence_distance` an obstacle's Gaussian term is below ``w2·e^-30``."""


def influence_distance(params: PotentialParams, agent_radius: float,
                       obstacle_radius: float) -> float:
    """Surface distance ``d - R - r`` beyond which an obstacle's potential is negligible.

    For the classical repulsion (eq. 9) the potential is exactly zero beyond ``ρ₀``. For the
    Gaussian (eq. 21), ``w2·exp(-(d² - R² - r²)/σ²) < w2·e^-30`` once
    ``d² > R² + r² + 30σ²``; the returned gap is a safe bound for the largest radii given.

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
    if params.kind == "classical":
        return float(params.rho0)
    return float(np.sqrt(agent_radius**2 + obstacle_radius**2
                         + NEGLIGIBLE_EXPONENT * params.sigma**2))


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

    Equal (to rounding) to ``total_potential(p[..., None, :] + λ·u, ...)``, but the
    candidates' squared centre distances are expanded as
    ``|P + λu_k - c|² = |P - c|² + 2λ·u_k·(P - c) + λ²``: one ``(..., K, M)`` matrix
    product, no ``(..., K, M, 2)`` temporary.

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
    c, r = _obstacles(centers, radii)
    u = heading_directions(params.headings)                              # (K, 2)
    lam = params.step
    R = _per_agent(agent_radius, p.ndim - 1, "agent_radius")[..., None]  # (..., 1)

    cand = p[..., None, :] + lam * u                                     # (..., K, 2)
    goal = _per_agent(goal, p.ndim - 1, "goal", point=True)[..., None, :]
    U_a = attraction(cand, goal, params.w_a)                             # (..., K), eq. 20

    # Candidate-obstacle geometry from the (..., M) offsets at P, expanded as
    # |P + λu_k - c|² = |P - c|² + 2λ·u_k·(P - c) + λ²: one (..., K, M) product.
    dx, dy = _offsets(p, c)                                              # (..., M)
    offsets = np.stack([dx, dy], axis=-2)                                # (..., 2, M)
    base = dx * dx + dy * dy + lam * lam                                 # (..., M)
    if params.kind == "gaussian":
        # eq. 21 exponent (R² + r² - d²)/σ², linear in d², built in the same product.
        inv_s2 = 1.0 / params.sigma**2
        a = (-2.0 * lam * inv_s2 * u) @ offsets                          # (..., K, M)
        a += ((R * R + r * r - base) * inv_s2)[..., None, :]
        U_ob = params.w2 * _clipped_exp(a).sum(axis=-1)
    else:
        d = (2.0 * lam * u) @ offsets                                    # (..., K, M)
        d += base[..., None, :]
        np.maximum(d, 0.0, out=d)                                        # rounding near c
        np.sqrt(d, out=d)
        f = _classical_factor(d, (R + r)[..., None, :], params.rho0, params.rho_floor, out=d)
        U_ob = 0.5 * params.eta * np.einsum("...m,...m->...", f, f)    # eq. 9
    if walls is not None:
        U_ob += wall_potential(cand, *walls, agent_radius, params)     # (..., K, W) inside
    return U_a + U_ob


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
