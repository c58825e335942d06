"""Differential-drive (unicycle) robots driven as double integrators through a point ahead of
the axle: the near-identity transformation, made exact for the physics step, and its bounds.

A unicycle at ``x`` with heading ``θ``, forward speed ``v`` and turn rate ``ω`` moves as
``x' = v e(θ)``, ``θ' = ω`` with ``e(θ) = (cos θ, sin θ)`` and ``n(θ) = (-sin θ, cos θ)``.
The point a distance ``l`` (``agents.lookahead``) ahead of the axle,

    p = x + l e(θ),                                                          (U1)

moves as ``p' = v e + l ω n``, and ``p'' = (v' - l ω²) e + (v ω + l ω') n``, so asking
``p'' = u`` gives ``v' = u·e + l ω²``, ``ω' = (u·n - v ω) / l``: a unicycle whose point
``p`` is a double integrator, the near-identity diffeomorphism of Olfati-Saber [1]_ used
for formations by Lawton, Beard & Young [2]_.

pymunk integrates with semi-implicit Euler: in a step of ``dt`` a body first moves with its
velocity, ``x_{k+1} = x_k + v_k e(θ_k) dt``, ``θ_{k+1} = θ_k + ω_k dt``, then the forces
change the velocity. A point-mass agent follows ``x_{k+1} = x_k + q_k dt``,
``q_{k+1} = q_k + u dt``. The robot's point ``p`` follows the same update exactly when the
robot's velocity over step ``k + 1`` is chosen so that ``p`` moves by ``dt q_{k+1}``: with

    q_k = (p_{k+1} - p_k) / dt = v_k e(θ_k) + l (e(θ_{k+1}) - e(θ_k)) / dt      (U2)

(what moves ``p`` in the next step, known at step k: the velocity the controller sees) and
``(c_e, c_n)`` the displacement ``dt (q_k + u dt)`` in the frame of ``θ_{k+1}``,

    ω_{k+1} = asin(c_n / l) / dt,    v_{k+1} = (c_e + l (1 - cos(ω_{k+1} dt))) / dt.   (U3)

(with ``z = c_n / l``, ``l (1 - cos(asin z)) = l z² / (1 + sqrt(1 - z²))``, the form
computed, free of the cancellation of ``1 - cos`` for small turns)

As ``dt → 0`` (U2) tends to ``v e + l ω n`` and (U3) to the continuous law above. So
``p`` is a pymunk point mass under the same input, up to rounding, and everything the
theory says of the point-mass agents (§III.B, ``pmform check``) holds for it, while no
wheel saturates.

Wheels. A wheelbase ``b`` (``agents.wheelbase``) gives the wheel speeds
``v ± ω b / 2`` (U4); the faster one is ``|v| + |ω| b / 2``, and with a wheel-speed limit
``s`` (``agents.max_wheel_speed``) a command above it is scaled down as a whole (the
turning radius kept, as the Robotarium simulator does). In the robot's frame ``p'`` is
``(v, l ω)``, and the speeds reachable with both wheels within ``s`` form the rhombus of
vertices ``(±s, 0)`` and ``(0, ±2 l s / b)``, whose inscribed circle has the radius

    ρ = 2 l s / sqrt(b² + 4 l²).                                             (U5)

Whatever the heading, a point velocity of norm at most ``ρ`` needs no wheel above ``s``
(:func:`exact_tracking_speed`), so ``p`` tracks a double-integrator reference whose speed
stays below ``ρ`` exactly (to rounding, and to the ``O(dt)`` of (U3) near the bound).
Above it, a scaled command keeps the direction of ``p'`` (to first order in ``dt``) and
its norm is at least ``ρ`` (the scaled point lies on the rhombus), so the speed of ``p``
falls short of the reference's by at most ``max(0, |q| - ρ)`` (U6), and the distance to a
reference moving at constant velocity ``q`` grows no faster than that.

Contacts. The body is a disc of radius ``R`` around ``x``, which lies inside the disc of
radius ``R + l`` around ``p``: the controller, every avoidance method and the CBF filter
treat each robot as that larger disc at ``p``, so a gap kept between the larger discs is a
gap between the bodies.

References
----------
.. [1] R. Olfati-Saber, "Near-identity diffeomorphisms and exponential ε-tracking and
   ε-stabilization of first-order nonholonomic SE(2) vehicles", Proc. American Control
   Conference, 2002.
.. [2] J. R. T. Lawton, R. W. Beard and B. J. Young, "A decentralized approach to formation
   maneuvers", IEEE Transactions on Robotics and Automation 19(6), 2003.

Examples
--------
>>> f"{exact_tracking_speed(0.5, 1.6, 4.0):.4f}"      # 2 · 0.5 · 4 / sqrt(1.6² + 4 · 0.5²)
'2.1200'
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

MODELS = ("double-integrator", "unicycle")
"""The agent models of ``agents.model``."""


@dataclass(frozen=True)
class UnicycleParams:
    """The robots of ``agents.model = "unicycle"``.

    Attributes
    ----------
    lookahead : float
        Distance ``l`` of the controlled point ahead of the axle (m), eq. U1.
    wheelbase : float
        Distance ``b`` between the wheels (m), eq. U4.
    max_wheel_speed : float
        Largest speed of either wheel (m/s; inf for none).
    """

    lookahead: float
    wheelbase: float
    max_wheel_speed: float

    @property
    def exact_speed(self) -> float:
        """:func:`exact_tracking_speed` of these robots."""
        return exact_tracking_speed(self.lookahead, self.wheelbase, self.max_wheel_speed)


def exact_tracking_speed(lookahead: float, wheelbase: float, max_wheel_speed: float) -> float:
    """Largest speed of the point ``p`` that every heading reaches with both wheels within
    the limit, eq. U5: ``2 l s / sqrt(b² + 4 l²)``."""
    return 2.0 * lookahead * max_wheel_speed / math.sqrt(wheelbase ** 2 + 4.0 * lookahead ** 2)


def wheel_speeds(speed, turn_rate, wheelbase):  # noqa: ANN001, ANN201 - floats or arrays
    """Right and left wheel speeds ``v ± ω b / 2`` (eq. U4)."""
    half = 0.5 * wheelbase * turn_rate
    return speed + half, speed - half


def wheel_limit_scale(speed, turn_rate, wheelbase, max_wheel_speed):  # noqa: ANN001, ANN201
    """The factor in (0, 1] that brings the faster wheel of ``(v, ω)``, at
    ``|v| + |ω| b / 2``, within ``max_wheel_speed`` (1 when it is within)."""
    fastest = np.abs(speed) + 0.5 * wheelbase * np.abs(turn_rate)
    return np.minimum(1.0, max_wheel_speed / np.maximum(fastest, 1e-300))


def point_velocity(speed, cos0, sin0, cos1, sin1, lookahead, dt):  # noqa: ANN001, ANN201
    """The velocity ``q_k`` of the point ahead, eq. U2, from the forward speed ``v_k``, the
    heading now (``cos0, sin0``) and after the step (``cos1, sin1``)."""
    return (speed * cos0 + lookahead * (cos1 - cos0) / dt,
            speed * sin0 + lookahead * (sin1 - sin0) / dt)


def step_velocities(forward, lateral, lookahead, dt):  # noqa: ANN001, ANN201
    """``(v, ω)`` that move the point ahead by ``(forward, lateral)`` in the body frame in one
    step, eq. U3 (a lateral step beyond ``l`` is clipped to it)."""
    z = np.minimum(1.0, np.maximum(-1.0, lateral / lookahead))
    return (forward + lookahead * z * z / (1.0 + np.sqrt(1.0 - z * z))) / dt, np.arcsin(z) / dt


def points_ahead(x: np.ndarray, heading: np.ndarray, lookahead: float) -> np.ndarray:
    """The points ``p = x + l e(θ)`` (eq. U1), (N, 2), of robots at ``x`` (N, 2) with
    headings (N,)."""
    return x + lookahead * np.stack([np.cos(heading), np.sin(heading)], axis=1)


def control_points(x: np.ndarray, heading: np.ndarray, speed: np.ndarray,
                   turn_rate: np.ndarray, lookahead: float,
                   dt: float) -> tuple[np.ndarray, np.ndarray]:
    """The points ahead ``p`` (eq. U1) and their velocities ``q`` (eq. U2), two (N, 2) arrays,
    of robots at ``x`` (N, 2) with headings, forward speeds and turn rates (N,)."""
    after = heading + turn_rate * dt
    q = point_velocity(speed, np.cos(heading), np.sin(heading), np.cos(after), np.sin(after),
                       lookahead, dt)
    return points_ahead(x, heading, lookahead), np.stack(q, axis=1)
