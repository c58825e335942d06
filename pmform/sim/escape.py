"""``control.escape``: a way out of local minima of the potential, for every agent.

A potential-field method can hold an agent where the pull toward its target (the goal for
the leader, its formation slot for a follower, eq. 20) and the obstacles' repulsion cancel:
inside a U-shaped trap, or in front of a gap too narrow for the potentials of its two sides.
``"boundary"`` is the boundary following of the Bug algorithms (V. J. Lumelsky and A. A.
Stepanov, "Path-planning strategies for a point mobile automaton moving amidst unknown
obstacles of arbitrary shape", *Algorithmica* 2, 1987), along a level set of the obstacle
potential rather than along a sensed surface:

* **trapped**: the agent has stayed within the detection radius of an obstacle or a wall
  for ``escape_time`` seconds and moved less than ``escape_progress`` in them, and so has
  its target (a follower's slot moves with the leader: a follower that lags
  behind a moving formation is not trapped, its law is bringing it along), while it is
  farther than ``2·escape_progress`` from its target (the leader: farther than
  ``slow_radius`` from the goal), and the way to its target climbs the obstacle potential
  (``(target − x)·g > 0``, ``g`` below): an obstacle is what holds it. An agent held by
  its teammates, or with a free way it does not take, has no boundary to follow round;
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
* **by default** (``control.escape = "auto"``) every run with team avoidance escapes; the
  report's law (``control.team_avoidance = false``) does not;
* **give up**: the leader (every agent, without a leader), whose target is the goal, is
  not trapped again once it has followed for ``escape_limit`` seconds: a leader that finds
  no way out follows once, and the simulation loop's stall watch, which waits while the
  leader follows a boundary, then ends the run ``stalled``. A follower is trapped again
  (its slot may lead it elsewhere next time).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from . import kernels

if TYPE_CHECKING:
    from .control import ControlParams, FormationController

__all__ = ["BoundaryEscape", "EscapeParams", "EscapeScene"]

ONE_RUN = np.zeros(1, dtype=np.intp)
"""The runs of a run alone: its state is run 0's."""

LEVEL_GAIN = 1.0
"""``κ`` (1/m): how fast an agent returns to the level set it follows."""


@dataclass(frozen=True)
class EscapeParams:
    """When an agent counts as trapped (``time``, ``progress``) and how long it may follow
    a boundary (``limit``), in seconds and metres, by run; ``on`` whether the run escapes
    at all (:attr:`pmform.sim.control.ControlParams.escapes`)."""

    time: np.ndarray
    progress: np.ndarray
    limit: np.ndarray
    on: np.ndarray

    @classmethod
    def of(cls, controls: Sequence[ControlParams]) -> EscapeParams:
        """The parameters of runs with the control parameters ``controls``."""
        return cls(np.array([c.escape_time for c in controls]),
                   np.array([c.escape_progress for c in controls]),
                   np.array([c.escape_limit for c in controls]),
                   np.array([c.escapes for c in controls]))


@dataclass(frozen=True)
class EscapeScene:
    """What the boundary following of one run reads of its scene, in the coordinates of
    its state: the capsules of its obstacles and walls (rows of
    :class:`pmform.sim.proximity.Obstacles`), the potential's compiled kind and arguments
    (:func:`pmform.sim.kernels.kind_callbacks`), its agents' radii, its leader (None for
    none) and the speeds and gain of its law."""

    starts: np.ndarray
    ends: np.ndarray
    capsule_radii: np.ndarray
    term: Callable
    slope: Callable
    arguments: np.ndarray
    radius: np.ndarray
    leader: int | None
    cruise_speed: float
    max_speed: float
    track_gain: float

    def field(self, i: int, p: np.ndarray) -> tuple[float, np.ndarray]:
        """The obstacle potential (circles and walls) for agent ``i`` at the point ``p``
        and its gradient (:func:`pmform.sim.kernels.field_at`)."""
        value, gx, gy = kernels.field_at(float(p[0]), float(p[1]), float(self.radius[i]),
                                         self.starts, self.ends, self.capsule_radii,
                                         self.term, self.slope, self.arguments)
        return value, np.array([gx, gy])


class BoundaryEscape:
    """The boundary following of runs of ``n`` agents, one for each run of ``params``,
    agent by agent (see the module): one run's, or every run's of a pack
    (:mod:`pmform.sim.packed`); run k's state is at the rows ``k·n .. k·n + n - 1``."""

    def __init__(self, params: EscapeParams, n: int) -> None:
        self.params = params
        self.n = n
        runs = len(params.on)
        m = runs * n
        self.anchor = np.full((m, 2), np.nan)
        self.target_anchor = np.full((m, 2), np.nan)
        self.hit_target = np.zeros((m, 2))
        self.since = np.zeros(m)
        self.following = np.zeros(m, dtype=bool)
        self.hit = np.zeros(m)
        self.level = np.zeros(m)
        self.side = np.ones(m)
        self.started = np.zeros(m)
        self.gave_up = np.zeros(m, dtype=bool)
        self.counts = np.zeros(runs, dtype=np.int64)
        """Boundary-following episodes begun, by run."""
        self.busy = np.zeros(runs, dtype=bool)
        """Whether an agent of run k follows a boundary."""
        self.escaping = np.zeros(runs, dtype=bool)
        """Whether run k's leader (any agent of it, without a leader) follows a boundary:
        its stall watch waits meanwhile."""
        self.idle = False
        """Whether no agent was near an obstacle or following at the last control period
        (a run alone skips its watch then)."""

    STATE = ("anchor", "target_anchor", "hit_target", "since", "following", "hit", "level",
             "side", "started", "gave_up")
    """The arrays of the state, agent by agent."""
    PLACES = ("anchor", "target_anchor", "hit_target")
    """The arrays of the state that are points (which a translation moves)."""

    def adopt(self, other: BoundaryEscape, k: int, offset: np.ndarray) -> None:
        """Take the state of run k of ``other`` (a pack's), whose points are ``offset``
        from this run's coordinates (a run that leaves the pack goes on alone)."""
        n = self.n
        for name in self.STATE:
            getattr(self, name)[:] = getattr(other, name)[k * n:(k + 1) * n]
        for name in self.PLACES:
            getattr(self, name)[:] -= offset
        self.counts[:], self.busy[:] = other.counts[k], other.busy[k]
        self.escaping[:] = other.escaping[k]

    @property
    def episodes(self) -> int:
        """Boundary-following episodes begun, over every run."""
        return int(self.counts.sum())

    def adjust(self, controller: FormationController, x: np.ndarray, v: np.ndarray, t: float,
               u: np.ndarray, near: np.ndarray, anyone: bool) -> np.ndarray:
        """``u`` with the inputs of the agents that follow a boundary replaced; ``near``
        marks the agents within the detection radius of an obstacle or a wall, ``anyone``
        whether there is one. With none near and none following, nothing can be trapped
        and the watch is skipped."""
        if not (anyone or self.busy[0]):
            if not self.idle:                  # what the watch would do: nobody anchored
                self.anchor[:, 0] = np.nan
                self.idle = True
            return u
        self.idle = False
        c = controller
        obs, p = c.obstacles, c.params
        lead = -1 if c.leader is None else c.leader
        target, marks, acting = self.watch(x, c.offsets, ONE_RUN, np.array([lead]),
                                           c.goal[None], near, t, np.array([p.slow_radius]))
        if not acting[0]:
            return u
        scene = EscapeScene(obs.starts, obs.ends, obs.capsule_radii, c.term, c.slope,
                            np.array(c.potential.arguments()), c.radius, c.leader,
                            p.cruise_speed, p.max_speed, p.track_gain)

        def beside(i: int) -> np.ndarray:
            start, other, _, _ = c.teammates(x)
            return other[start[i]:start[i + 1]]

        def team() -> np.ndarray:
            return c.team_force(x) if len(c.teammates(x)[2]) else np.zeros_like(x)

        return self.respond(0, scene, x, v, t, u, target, marks, beside, team)

    def watch(self, x: np.ndarray, offsets: np.ndarray, runs: np.ndarray, leader: np.ndarray,
              goal: np.ndarray, near: np.ndarray, t: float,
              slow_radius: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The bookkeeping of one control period for the runs ``runs`` (their agents the
        rows of ``x``, run by run; their leaders, goals and slow radii by row), with
        their parameters: :func:`pmform.sim.kernels.escape_watch`'s ``target``, ``marks``
        and ``acting``."""
        p = self.params
        if runs is not ONE_RUN:
            p = EscapeParams(p.time[runs], p.progress[runs], p.limit[runs], p.on[runs])
        return kernels.escape_watch(
            x, offsets, self.n, runs, leader, goal, p.on, self.anchor, self.target_anchor,
            self.since, self.following, self.hit, self.hit_target, self.started,
            self.gave_up, near, t, p.progress, p.time, p.limit, slow_radius)

    def respond(self, k: int, scene: EscapeScene, x: np.ndarray, v: np.ndarray, t: float,
                u: np.ndarray, target: np.ndarray, marks: np.ndarray,
                beside: Callable[[int], np.ndarray],
                team: Callable[[], np.ndarray]) -> np.ndarray:
        """What run k's agents do once :func:`pmform.sim.kernels.escape_watch` has marked
        them (``target``, ``marks``: its rows): the trapped whose way climbs the potential
        begin to follow, the leaving whose way is free stop, and ``u`` (its rows) with the
        inputs of those that follow replaced, each with the teammates' repulsion
        (``team()``); ``beside(i)`` is agent i's teammates, as
        :meth:`pmform.sim.control.FormationController.teammates` lists them."""
        n = self.n
        rows = slice(k * n, (k + 1) * n)
        following, side = self.following[rows], self.side[rows]
        hit, level, started = self.hit[rows], self.level[rows], self.started[rows]
        for i in np.flatnonzero(marks == kernels.TRAP):
            value, g = scene.field(i, x[i])
            if not (target[i] - x[i]) @ g > 0:
                continue                       # no obstacle stands in its way
            following[i] = True
            self.counts[k] += 1
            hit[i], level[i], started[i] = np.hypot(*(target[i] - x[i])), value, t
            self.hit_target[k * n + i] = target[i]
            mates = beside(i)
            along = mates[following[mates]]
            if len(along):                     # go the way a teammate beside it goes
                side[i] = side[along[0]]
            else:
                tangent = np.array([-g[1], g[0]])
                side[i] = 1.0 if tangent @ (target[i] - x[i]) >= 0 else -1.0
        following[marks == kernels.STOP] = False
        for i in np.flatnonzero(marks == kernels.LEAVE):
            _, g = scene.field(i, x[i])
            if (target[i] - x[i]) @ g <= 0.0:  # the way to the target is free
                following[i] = False
                self.anchor[k * n + i], self.target_anchor[k * n + i] = x[i], target[i]
                self.since[k * n + i] = t
        self.busy[k] = following.any()
        self.escaping[k] = self.busy[k] if scene.leader is None else following[scene.leader]
        if not self.busy[k]:                   # nobody follows now
            return u
        u = u.copy()
        kernels.boundary_inputs(u, x, v, following, side, level, scene.starts, scene.ends,
                                scene.capsule_radii, scene.radius, scene.term, scene.slope,
                                scene.arguments, -1 if scene.leader is None else scene.leader,
                                LEVEL_GAIN, scene.cruise_speed, scene.max_speed,
                                scene.track_gain, team())
        return u
