"""The per-step work of unicycle robots as compiled loops (Numba), and the controller's view
of them.

The maths is :mod:`pmform.core.unicycle`; this module compiles its scalar formulas into the
two passes :class:`pmform.sim.world.UnicycleIO` makes over pymunk's batch rows every physics
step:

* :func:`read_state`, after a step: the heading, the forward speed (the velocity along the
  heading: the sideways part is taken out, as the lateral impulse of wheels that do not slip
  would), the turn rate, both scaled back within the wheel-speed limit if a contact pushed
  them beyond, and the wheel speeds (eq. U4); the velocity rows to write back;
* :func:`drive`, before a step: the forward force and the torque that give the robot, at the
  end of the step, the velocity of eq. U3 for the held acceleration ``u`` of its point ahead,
  scaled within the wheel-speed limit.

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


@njit(cache=True)
def read_state(rows: np.ndarray, agent_rows: np.ndarray, lookahead: float, wheelbase: float,
               max_wheel_speed: float, x: np.ndarray, v: np.ndarray, points: np.ndarray,
               heading: np.ndarray, speed: np.ndarray, turn_rate: np.ndarray,
               wheels: np.ndarray, out: np.ndarray) -> None:
    """The robots' state from pymunk's rows, without sideways slip and within the limits.

    ``rows`` are the ``(angle, x, y, vx, vy, ω)`` rows of every body; robot ``i`` is row
    ``agent_rows[i]``. Writes the centre ``x[i]``, the point ahead ``points[i] = x[i] +
    l e(θ)`` (eq. U1), ``heading[i] = θ``, the forward speed
    ``speed[i] = (vx, vy)·e(θ)`` and ``turn_rate[i] = ω``, both scaled by
    :func:`pmform.core.unicycle.wheel_limit_scale`, the velocity ``v[i] = speed·e(θ)``, the
    wheel speeds ``wheels[i]`` (eq. U4), and into ``out`` (rows of ``(vx, vy, ω, fx, fy,
    τ)``) the velocity of every body: the robots' as just computed, the others' as read.
    """
    out[:, 0] = rows[:, 3]
    out[:, 1] = rows[:, 4]
    out[:, 2] = rows[:, 5]
    for i in range(len(agent_rows)):
        r = agent_rows[i]
        theta = rows[r, 0]
        c, s = math.cos(theta), math.sin(theta)
        forward = rows[r, 3] * c + rows[r, 4] * s
        turn = rows[r, 5]
        scale = _wheel_limit_scale(forward, turn, wheelbase, max_wheel_speed)
        forward *= scale
        turn *= scale
        x[i, 0], x[i, 1] = rows[r, 1], rows[r, 2]
        points[i, 0], points[i, 1] = rows[r, 1] + lookahead * c, rows[r, 2] + lookahead * s
        v[i, 0], v[i, 1] = forward * c, forward * s
        heading[i], speed[i], turn_rate[i] = theta, forward, turn
        wheels[i, 0], wheels[i, 1] = _wheel_speeds(forward, turn, wheelbase)
        out[r, 0], out[r, 1], out[r, 2] = forward * c, forward * s, turn


@njit(cache=True)
def drive(u: np.ndarray, agent_rows: np.ndarray, mass: np.ndarray, inertia: np.ndarray,
          heading: np.ndarray, speed: np.ndarray, turn_rate: np.ndarray, lookahead: float,
          wheelbase: float, max_wheel_speed: float, dt: float, out: np.ndarray) -> None:
    """Forward force and torque for one step of ``dt`` (columns 3-5 of ``out``'s rows).

    For robot ``i`` at heading ``θ`` with speed ``v`` and turn rate ``ω``: the heading it
    will have when pymunk applies the force, ``θ₁ = θ + ω dt``; the velocity of its point
    ahead, ``q`` (eq. U2), and the wanted one, ``q + u[i] dt``; the velocities ``(v*, ω*)``
    of eq. U3 that move the point by ``dt (q + u dt)`` in the next step, scaled by
    :func:`pmform.core.unicycle.wheel_limit_scale`; then the force ``m a e(θ₁)`` with
    ``a = (v* - v cos(ω dt)) / dt`` (the velocity ``v e(θ)`` projected on ``e(θ₁)`` is
    ``v cos(ω dt)``) and the torque ``I (ω* - ω) / dt``.
    """
    for i in range(len(agent_rows)):
        theta, v, w = heading[i], speed[i], turn_rate[i]
        c0, s0 = math.cos(theta), math.sin(theta)
        c1, s1 = math.cos(theta + w * dt), math.sin(theta + w * dt)
        qx, qy = _point_velocity(v, c0, s0, c1, s1, lookahead, dt)
        qx += u[i, 0] * dt
        qy += u[i, 1] * dt
        v_next, w_next = _step_velocities(dt * (qx * c1 + qy * s1), dt * (qy * c1 - qx * s1),
                                          lookahead, dt)
        scale = _wheel_limit_scale(v_next, w_next, wheelbase, max_wheel_speed)
        accel = (scale * v_next - v * (c0 * c1 + s0 * s1)) / dt
        r = agent_rows[i]
        out[r, 3] = mass[i] * accel * c1
        out[r, 4] = mass[i] * accel * s1
        out[r, 5] = inertia[i] * (scale * w_next - w) / dt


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
