"""The report's switching scheme (§IV), stated plainly in NumPy, agent by agent.

Reference: *Formation Control and Obstacle Avoidance in Second-Order Multi-agent Systems*
(the report), §IV, with the planner of §III.C (eq. 19) on eq. 20 + eq. 21 (or eq. 9).

Every control tick, for each agent ``i``:

1. **Avoiding** (inside the detection radius of some obstacle or wall): the target is its
   formation slot ``x[leader] - h[leader] + h[i]`` (the goal itself for the leader, and for
   everyone without a leader); the planner picks the heading of least potential one step
   ahead (:func:`pmform.core.potentials.plan_headings`), and the agent tracks
   ``speed · heading`` with :func:`velocity_tracking`, at :func:`approach_speed` toward
   its slot (the leader at :func:`cruise_speed`).
2. **Leader in the clear**: straight for the goal at :func:`cruise_speed`, tracked the same
   way.
3. **Follower in the clear**: the consensus law of eq. 6 (given as ``u_consensus``).

This module is the readable statement of the scheme and the oracle of the tests: the
simulation runs the same rules as one compiled pass over neighbour lists
(:func:`pmform.sim.kernels.switching_inputs`), which compiles the scalar rules below.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .modes import AVOIDING, FORMATION, LEADER
from .potentials import PotentialParams, plan_headings


def cruise_speed(distance: float, cruise: float, slow_radius: float) -> float:
    """The leader's speed ``distance`` from the goal: ``cruise``, falling linearly to zero
    inside ``slow_radius``.

    >>> cruise_speed(20.0, 2.0, 10.0), cruise_speed(5.0, 2.0, 10.0)
    (2.0, 1.0)
    """
    return cruise * min(1.0, distance / slow_radius)


def approach_speed(distance: float, gain: float, max_speed: float) -> float:
    """An avoiding follower's speed ``distance`` from its slot: ``gain · distance``, at most
    ``max_speed`` (so it slows down as it arrives).

    >>> approach_speed(1.0, 2.0, 4.0), approach_speed(10.0, 2.0, 4.0)
    (2.0, 4.0)
    """
    return min(max_speed, gain * distance)


def velocity_tracking(v: np.ndarray, v_desired: np.ndarray, gain: float) -> np.ndarray:
    """Acceleration ``k_v (v_desired - v)`` that makes a double integrator track a velocity
    (how a planned heading becomes a force)."""
    return gain * (v_desired - v)


def switching_scheme(x: np.ndarray, v: np.ndarray, u_consensus: np.ndarray, near: np.ndarray,
                     leader: int | None, goal: np.ndarray, offsets: np.ndarray,
                     radius: np.ndarray, params: PotentialParams, gains: np.ndarray,
                     obstacles_of: Callable[[int], tuple]) -> tuple[np.ndarray, np.ndarray]:
    """Accelerations and modes of the switching scheme (§IV) for every agent.

    Parameters
    ----------
    x, v : (N, 2) arrays
        Positions and velocities.
    u_consensus : (N, 2) array
        The consensus law's accelerations (eq. 6), kept by the followers in the clear.
    near : (N,) bool array
        Who is inside the detection radius.
    leader : int or None
    goal : (2,) array
    offsets : (N, 2) array
        Formation offsets ``h``.
    radius : (N,) array
        Agent radii.
    params : PotentialParams
        The potentials and the planner (eq. 19-21, eq. 9).
    gains : (4,) array
        ``track_gain, max_speed, cruise_speed, slow_radius``.
    obstacles_of : callable
        ``obstacles_of(i) -> (centers, radii, walls)``: what agent ``i`` plans against
        (``walls`` a ``(starts, ends, radii)`` tuple or None).

    Returns
    -------
    u : (N, 2) array
    modes : (N,) int8 array
        ``FORMATION``, ``AVOIDING`` or ``LEADER``.
    """
    gain, max_speed, cruise, slow = (float(g) for g in gains)
    u = np.array(u_consensus, dtype=float)
    modes = np.full(len(x), FORMATION, dtype=np.int8)
    for i in range(len(x)):
        is_leader = i == leader
        if near[i]:
            target = (goal if leader is None or is_leader
                      else x[leader] - offsets[leader] + offsets[i])
            centers, radii, walls = obstacles_of(i)
            heading = plan_headings(x[i][None], target, centers, radii, radius[i], params,
                                    walls=walls)[0]
            distance = float(np.linalg.norm(target - x[i]))
            speed = (cruise_speed(distance, cruise, slow) if is_leader
                     else approach_speed(distance, gain, max_speed))
            u[i] = velocity_tracking(v[i], speed * heading, gain)
            modes[i] = AVOIDING
        elif is_leader:
            distance = float(np.linalg.norm(goal - x[i]))
            heading = (goal - x[i]) / distance if distance > 0 else np.zeros(2)
            u[i] = velocity_tracking(v[i], cruise_speed(distance, cruise, slow) * heading, gain)
            modes[i] = LEADER
    return u, modes
