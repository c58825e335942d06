"""The per-step work of unicycle robots as compiled loops (Numba), and the controller's view
of them.

The maths is :mod:`pmform.core.unicycle`; this module compiles its scalar formulas into the
passes :class:`pmform.sim.world.UnicycleIO` makes over pymunk's batch rows every physics
step. Wheels that do not slip sideways are enforced in the force: pymunk moves a body with
its velocity first and applies forces after, so a force that turns the velocity onto the
heading the body has just taken leaves no sideways velocity for the next move (its sideways
part is the wheels' lateral friction). Only a contact can leave some, and then one velocity
write takes it out:

* :func:`read_state`, after a step: the heading, the forward speed (the velocity along the
  heading), the turn rate, both scaled back within the wheel-speed limit if a contact pushed
  them beyond, the wheel speeds (eq. U4), the points ahead and their velocities (eq. U1,
  U2), and whether some body's velocity must be written back (:data:`SLIP_TOLERANCE`);
* :func:`velocity_rows`, only then: every body's velocity, the robots' as just computed (the
  impulse ``-m (v·n) n`` of wheels that do not slip, and the limit);
* :func:`drive`, before a step: the force and the torque that give the robot, at the end of
  the step, the velocity of eq. U3 along its new heading for the held acceleration ``u`` of
  its point ahead, scaled within the wheel-speed limit.

:class:`ControlPoints` hands any controller the points ahead and their velocities (eq. U1,
U2) in place of the bodies' centres, so the formation law, the avoidance methods and the
safety filter drive robots as they drive point masses.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
from numba import njit

from ..core import unicycle

if TYPE_CHECKING:
    from .world import World

_point_velocity = njit(cache=True)(unicycle.point_velocity)
_step_velocities = njit(cache=True)(unicycle.step_velocities)
_wheel_limit_scale = njit(cache=True)(unicycle.wheel_limit_scale)
_wheel_speeds = njit(cache=True)(unicycle.wheel_speeds)


SLIP_TOLERANCE = 1e-9
"""Largest sideways speed (m/s), and largest excess over the wheel-speed limit, that a body
may carry into a step; beyond it (after a contact) the velocity is written back."""


@njit(cache=True)
def read_state(rows: np.ndarray, agent_rows: np.ndarray, lookahead: float, wheelbase: float,
               max_wheel_speed: float, dt: float, x: np.ndarray, v: np.ndarray,
               points: np.ndarray, point_velocities: np.ndarray, motion: np.ndarray,
               wheels: np.ndarray) -> bool:
    """The robots' state from pymunk's rows, without sideways slip and within the limits.

    ``rows`` are the ``(angle, x, y, vx, vy, ω)`` rows of every body; robot ``i`` is row
    ``agent_rows[i]``. Writes

    * the centre ``x[i]``, the point ahead ``points[i] = x[i] + l e(θ)`` (eq. U1) and its
      velocity ``point_velocities[i]`` over the next step of ``dt`` (eq. U2;
      :func:`pmform.core.unicycle.control_points` states both in NumPy);
    * ``motion[i]``: the heading ``θ``, the forward speed ``(vx, vy)·e(θ)`` and the turn rate
      ``ω``, both scaled by :func:`pmform.core.unicycle.wheel_limit_scale`; ``cos θ``,
      ``sin θ``, ``cos θ₁``, ``sin θ₁`` of the heading now and after the step,
      ``θ₁ = θ + ω dt``; the body's velocity ``(vx, vy, ω)`` as read, for :func:`drive`;
      and ``θ₁`` itself: when the next read finds the angle equal to it (pymunk moved the
      angle by the turn rate, as it does between contacts), its cos and sin are reused;
    * the velocity ``v[i] = speed·e(θ)`` and the wheel speeds ``wheels[i]`` (eq. U4).

    Returns whether some robot's velocity as read is more than :data:`SLIP_TOLERANCE` from
    ``(v[i], ω)`` (sideways, or beyond the limit): then :func:`velocity_rows` and a write.
    """
    off = False
    for i in range(len(agent_rows)):
        r = agent_rows[i]
        theta, vx, vy, turn_read = rows[r, 0], rows[r, 3], rows[r, 4], rows[r, 5]
        if theta == motion[i, 10]:           # the heading foreseen: its cos and sin are known
            c, s = motion[i, 5], motion[i, 6]
        else:
            c, s = math.cos(theta), math.sin(theta)
        forward = vx * c + vy * s
        scale = _wheel_limit_scale(forward, turn_read, wheelbase, max_wheel_speed)
        forward *= scale
        turn = turn_read * scale
        after = theta + turn * dt            # as pymunk will move the angle
        c1, s1 = math.cos(after), math.sin(after)
        x[i, 0], x[i, 1] = rows[r, 1], rows[r, 2]
        points[i, 0], points[i, 1] = rows[r, 1] + lookahead * c, rows[r, 2] + lookahead * s
        point_velocities[i, 0], point_velocities[i, 1] = _point_velocity(
            forward, c, s, c1, s1, lookahead, dt)
        v[i, 0], v[i, 1] = forward * c, forward * s
        motion[i, 0], motion[i, 1], motion[i, 2] = theta, forward, turn
        motion[i, 3], motion[i, 4], motion[i, 5], motion[i, 6] = c, s, c1, s1
        motion[i, 7], motion[i, 8], motion[i, 9], motion[i, 10] = vx, vy, turn_read, after
        wheels[i, 0], wheels[i, 1] = _wheel_speeds(forward, turn, wheelbase)
        if (abs(vx - v[i, 0]) > SLIP_TOLERANCE or abs(vy - v[i, 1]) > SLIP_TOLERANCE
                or abs(turn_read - turn) > SLIP_TOLERANCE):
            off = True
    return off


@njit(cache=True)
def velocity_rows(rows: np.ndarray, agent_rows: np.ndarray, v: np.ndarray,
                  motion: np.ndarray, out: np.ndarray) -> None:
    """Rows ``(vx, vy, ω)`` of every body into ``out``: the robots' from :func:`read_state`
    (``v[i]`` and the turn rate, which ``motion[i]`` then also holds as the body's), the
    others' as read."""
    out[:, 0] = rows[:, 3]
    out[:, 1] = rows[:, 4]
    out[:, 2] = rows[:, 5]
    for i in range(len(agent_rows)):
        r = agent_rows[i]
        out[r, 0], out[r, 1], out[r, 2] = v[i, 0], v[i, 1], motion[i, 2]
        motion[i, 7], motion[i, 8], motion[i, 9] = v[i, 0], v[i, 1], motion[i, 2]


@njit(cache=True)
def drive(u: np.ndarray, agent_rows: np.ndarray, mass: np.ndarray, inertia: np.ndarray,
          motion: np.ndarray, point_velocities: np.ndarray, lookahead: float,
          wheelbase: float, max_wheel_speed: float, dt: float, out: np.ndarray) -> None:
    """Force and torque of every robot for one step of ``dt`` (rows ``(fx, fy, τ)`` of
    ``out``; the other bodies' stay zero).

    For robot ``i`` with the ``motion[i]`` and ``point_velocities[i] = q`` of
    :func:`read_state` (the body's velocity ``V`` and turn rate ``ω``; ``θ₁`` the heading it
    takes in the step's move, before pymunk applies the force): the wanted velocity of its
    point ahead, ``q + u[i] dt``; the velocities ``(v*, ω*)`` of eq. U3 that move the point by
    ``dt (q + u dt)`` in the next step, scaled by
    :func:`pmform.core.unicycle.wheel_limit_scale`; then the force ``m (v* e(θ₁) - V) / dt``,
    which leaves the velocity ``v* e(θ₁)`` along the new heading (its part across ``e(θ₁)``
    is the wheels' lateral friction, the rest the motors' forward force), and the torque
    ``I (ω* - ω) / dt``.
    """
    for i in range(len(agent_rows)):
        c1, s1 = motion[i, 5], motion[i, 6]
        qx = point_velocities[i, 0] + u[i, 0] * dt
        qy = point_velocities[i, 1] + u[i, 1] * dt
        v_next, w_next = _step_velocities(dt * (qx * c1 + qy * s1), dt * (qy * c1 - qx * s1),
                                          lookahead, dt)
        scale = _wheel_limit_scale(v_next, w_next, wheelbase, max_wheel_speed)
        r = agent_rows[i]
        out[r, 0] = mass[i] * (scale * v_next * c1 - motion[i, 7]) / dt
        out[r, 1] = mass[i] * (scale * v_next * s1 - motion[i, 8]) / dt
        out[r, 2] = inertia[i] * (scale * w_next - motion[i, 9]) / dt


class ControlPoints:
    """A controller fed the robots' points ahead instead of their centres.

    ``ControlPoints(controller, world)(x, v, t)`` calls ``controller(p, q, t)`` with the
    points ahead ``p`` and their velocities ``q`` of the world's robots (eq. U1, U2,
    :meth:`pmform.sim.world.World.control_points`); the centres ``x, v`` the loop passes
    are not used. Its accelerations are those of the points, which the world holds.
    """

    def __init__(self, controller: Any, world: World) -> None:
        self.controller, self.world = controller, world

    def __call__(self, x: np.ndarray, v: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
        p, q = self.world.control_points()
        return self.controller(p, q, t)
