"""``control.escape``: a way out of local minima of the potential, for every agent.

A potential-field method can hold an agent where the pull toward its target (the goal for
the leader, its formation slot for a follower, eq. 20) and the obstacles' repulsion cancel:
inside a U-shaped trap, or in front of a gap too narrow for the potentials of its two sides.
``"boundary"`` is the boundary following of the Bug algorithms (V. J. Lumelsky and A. A.
Stepanov, "Path-planning strategies for a point mobile automaton moving amidst unknown
obstacles of arbitrary shape", *Algorithmica* 2, 1987), along a level set of the obstacle
potential rather than along a sensed surface:

* **trapped**: the agent has moved less than ``escape_progress`` in ``escape_time`` seconds,
  and so has its target (a follower's slot moves with the leader: a follower that lags
  behind a moving formation is not trapped, its law is bringing it along), while it is
  farther than ``2·escape_progress`` from its target (the leader: farther than
  ``slow_radius`` from the goal), within the detection radius of an obstacle or a wall,
  and the way to its target climbs the obstacle potential (``(target − x)·g > 0``, ``g``
  below): an obstacle is what holds it. An agent held by its teammates, or with a free way
  it does not take, has no boundary to follow round;
* **following**: it tracks the velocity ``speed · unit(τ - κ·(U - U_hit)/|g| · ĝ)`` with
  ``g = ∇U_ob`` where it is, ``ĝ = g/|g|``, ``τ = ±ĝ⊥`` (the side closer to its target's
  direction when trapped, or the side of a teammate beside it that follows a boundary
  already, so that two trapped side by side go one way and do not block each other; kept
  to the end), ``U_hit`` the obstacle potential where it was
  trapped and ``κ = 1/m`` pulling it back to that level set; ``speed`` is the cruise speed
  for the leader and ``max_speed`` for a follower;
* **leave**: once it is ``escape_progress`` closer to its target than where it was trapped
  and the way to the target no longer climbs the obstacle potential (``(target − x)·g ≤ 0``;
  Bug2's leave condition, on distance and a free direction, as the tangent of the boundary
  leads away from the obstacle), once its target has moved ``escape_progress``
  away from where it was then (the formation moves on: the distance it was trapped at no
  longer measures progress, and the law leads it again), once no obstacle or wall is within
  its detection radius (the boundary is behind it), or after ``escape_limit`` seconds; then
  its law takes over again;
* **give up**: the leader (every agent, without a leader), whose target is the goal, is
  not trapped again once it has followed for ``escape_limit`` seconds: a leader that finds
  no way out follows once, and the simulation loop's stall watch, which waits while the
  leader follows a boundary, then ends the run ``stalled``. A follower is trapped again
  (its slot may lead it elsewhere next time).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..core.switching import velocity_tracking
from . import kernels

if TYPE_CHECKING:
    from .control import FormationController

__all__ = ["BoundaryEscape", "EscapeParams"]

LEVEL_GAIN = 1.0
"""``κ`` (1/m): how fast an agent returns to the level set it follows."""


@dataclass(frozen=True)
class EscapeParams:
    """When an agent counts as trapped (``time``, ``progress``) and how long it may follow
    a boundary (``limit``), in seconds and metres."""

    time: float
    progress: float
    limit: float


class BoundaryEscape:
    """The boundary following of one run, agent by agent (see the module)."""

    def __init__(self, params: EscapeParams, n: int) -> None:
        self.params = params
        self.anchor = np.full((n, 2), np.nan)
        self.target_anchor = np.full((n, 2), np.nan)
        self.hit_target = np.zeros((n, 2))
        self.since = np.zeros(n)
        self.following = np.zeros(n, dtype=bool)
        self.hit = np.zeros(n)
        self.level = np.zeros(n)
        self.side = np.ones(n)
        self.started = np.zeros(n)
        self.gave_up = np.zeros(n, dtype=bool)
        self.episodes = 0

    @staticmethod
    def _obstacle_field(controller: FormationController, p: np.ndarray,
                        radius: float) -> tuple[float, np.ndarray]:
        """The obstacle potential (circles and walls) at the point ``p`` and its gradient
        (:func:`pmform.sim.kernels.field_at`)."""
        c = controller
        obs = c.obstacles
        value, gx, gy = kernels.field_at(float(p[0]), float(p[1]), float(radius), obs.starts,
                                         obs.ends, obs.capsule_radii, c.term, c.slope,
                                         np.array(c.potential.arguments()))
        return value, np.array([gx, gy])

    def adjust(self, controller: FormationController, x: np.ndarray, v: np.ndarray, t: float,
               u: np.ndarray, near: np.ndarray) -> np.ndarray:
        """``u`` with the inputs of the agents that follow a boundary replaced; ``near``
        marks the agents within the detection radius of an obstacle or a wall."""
        c, prm = controller, self.params
        target, trap, leave, stop, busy = kernels.escape_watch(
            x, c.offsets, c.goal, -1 if c.leader is None else c.leader, self.anchor,
            self.target_anchor, self.since, self.following, self.hit, self.hit_target,
            self.started, self.gave_up, near, t, prm.progress, prm.time, prm.limit,
            c.params.slow_radius)
        for i in trap:
            level, g = self._obstacle_field(c, x[i], c.radius[i])
            if not (target[i] - x[i]) @ g > 0:
                continue                       # no obstacle stands in its way
            self.following[i], self.episodes = True, self.episodes + 1
            self.hit[i], self.level[i], self.started[i] = np.hypot(*(target[i] - x[i])), level, t
            self.hit_target[i] = target[i]
            start, other, _, _ = c.teammates(x)
            beside = other[start[i]:start[i + 1]]
            along = beside[self.following[beside]]
            if len(along):                     # go the way a teammate beside it goes
                self.side[i] = self.side[along[0]]
            else:
                tangent = np.array([-g[1], g[0]])
                self.side[i] = 1.0 if tangent @ (target[i] - x[i]) >= 0 else -1.0
        self.following[stop] = False
        for i in leave:
            _, g = self._obstacle_field(c, x[i], c.radius[i])
            if (target[i] - x[i]) @ g <= 0.0:  # the way to the target is free
                self.following[i] = False
                self.anchor[i], self.target_anchor[i], self.since[i] = x[i], target[i], t
        if not ((busy or len(trap)) and self.following.any()):   # nobody follows now
            return u
        u = u.copy()
        team = c.team_force(x) if len(c.teammates(x)[2]) else np.zeros_like(x)
        for i in np.flatnonzero(self.following):
            level, g = self._obstacle_field(c, x[i], c.radius[i])
            size = float(np.hypot(*g))
            if not size > 0:
                continue
            normal = g / size
            direction = (self.side[i] * np.array([-normal[1], normal[0]])
                         - LEVEL_GAIN * (level - self.level[i]) / size * normal)
            direction /= max(float(np.hypot(*direction)), 1e-300)
            speed = c.params.cruise_speed if i == c.leader else c.params.max_speed
            u[i] = velocity_tracking(v[i], speed * direction, c.params.track_gain) + team[i]
        return u
