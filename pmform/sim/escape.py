"""``control.escape``: a way out of local minima of the potential, for every agent.

A potential-field method can hold an agent where the pull toward its target (the goal for
the leader, its formation slot for a follower, eq. 20) and the obstacles' repulsion cancel:
inside a U-shaped trap, or in front of a gap too narrow for the potentials of its two sides.
``"boundary"`` is the boundary following of the Bug algorithms (V. J. Lumelsky and A. A.
Stepanov, "Path-planning strategies for a point mobile automaton moving amidst unknown
obstacles of arbitrary shape", *Algorithmica* 2, 1987), along a level set of the obstacle
potential rather than along a sensed surface:

* **trapped**: the agent has moved less than ``escape_progress`` in ``escape_time`` seconds
  while farther than ``2·escape_progress`` from its target (the leader: farther than
  ``slow_radius`` from the goal), with some obstacle potential where it stands;
* **following**: it tracks the velocity ``speed · unit(τ - κ·(U - U_hit)/|g| · ĝ)`` with
  ``g = ∇U_ob`` where it is, ``ĝ = g/|g|``, ``τ = ±ĝ⊥`` (the side closer to its target's
  direction when trapped, kept to the end), ``U_hit`` the obstacle potential where it was
  trapped and ``κ = 1/m`` pulling it back to that level set; ``speed`` is the cruise speed
  for the leader and ``max_speed`` for a follower;
* **leave**: once it is ``escape_progress`` closer to its target than where it was trapped
  (Bug2's leave condition, on distance), or after ``escape_limit`` seconds; then its law
  takes over again.

The simulation loop's stall watch waits while the leader follows a boundary.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..core import potentials
from ..core.switching import velocity_tracking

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
        self.since = np.zeros(n)
        self.following = np.zeros(n, dtype=bool)
        self.hit = np.zeros(n)
        self.level = np.zeros(n)
        self.side = np.ones(n)
        self.started = np.zeros(n)
        self.episodes = 0

    @staticmethod
    def _obstacle_field(controller: FormationController, p: np.ndarray,
                        radius: float) -> tuple[float, np.ndarray]:
        """The obstacle potential (circles and walls) at the point ``p`` and its gradient."""
        c = controller
        obs, pot = c.obstacles, c.potential
        value = potentials.obstacle_potential(p, obs.centers, obs.radii, radius, pot)
        grad = potentials.obstacle_gradient(p, obs.centers, obs.radii, radius, pot)
        if obs.walls is not None:
            value = value + potentials.wall_potential(p, *obs.walls, radius, pot)
            grad = grad + potentials.wall_gradient(p, *obs.walls, radius, pot)
        return float(value), np.asarray(grad, dtype=float)

    def _targets(self, controller: FormationController, x: np.ndarray) -> np.ndarray:
        """Each agent's target: the goal for the leader (and for all without one), else its
        formation slot ``x_leader - h_leader + h_i`` (§IV)."""
        c = controller
        if c.leader is None:
            return np.broadcast_to(c.goal, x.shape)
        targets = x[c.leader] - c.offsets[c.leader] + c.offsets
        targets[c.leader] = c.goal
        return targets

    def adjust(self, controller: FormationController, x: np.ndarray, v: np.ndarray, t: float,
               u: np.ndarray) -> np.ndarray:
        """``u`` with the inputs of the agents that follow a boundary replaced."""
        c, prm = controller, self.params
        target = self._targets(c, x)
        distance = np.hypot(*(target - x).T)
        moved = ~(np.hypot(*(x - self.anchor).T) <= prm.progress)     # nan anchors: moved
        self.anchor[moved], self.since[moved] = x[moved], t
        far = distance > 2.0 * prm.progress
        if c.leader is not None:
            far[c.leader] = distance[c.leader] > c.params.slow_radius
        for i in np.flatnonzero(~self.following & far & (t - self.since > prm.time)):
            level, g = self._obstacle_field(c, x[i], c.radius[i])
            if not np.hypot(*g) > 0:
                continue                       # nothing to follow round
            self.following[i], self.episodes = True, self.episodes + 1
            self.hit[i], self.level[i], self.started[i] = distance[i], level, t
            tangent = np.array([-g[1], g[0]])
            self.side[i] = 1.0 if tangent @ (target[i] - x[i]) >= 0 else -1.0
        done = self.following & ((distance < self.hit - prm.progress)
                                 | (t - self.started > prm.limit))
        self.following[done] = False
        self.anchor[done], self.since[done] = x[done], t
        if not self.following.any():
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
