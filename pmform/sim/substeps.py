"""The physics steps between two control ticks, taken in one compiled call.

Between control ticks the loop's stages (:mod:`pmform.sim.loop`) do the same few things
each step: write the held forces, step the space, read the state, measure it (the formation
summary, the clearances to obstacles, walls and teammates), check the goal and record a
sample. Each is already one compiled pass or one call into pymunk, but a step makes about a
dozen of them, and their dispatch and the Python around them cost, at N = 1000, about as much
as the physics step itself.

:func:`glide` takes such steps in one compiled call. It makes the same calls into pymunk's
extension (:mod:`pmform.sim.chipmunk`), measures with the same kernels
(:func:`pmform.sim.kernels.formation_summary`, the clearances' Verlet lists through
:func:`~pmform.sim.kernels.listed_capsule_minima` and
:func:`~pmform.sim.kernels.listed_pair_gaps`) and writes the same recorded rows, so a run is
the same bit for bit whether its steps are taken here or one by one. It stops at the first
step that needs more, which it has taken and whose state it has read, for the loop to run
its stages on as it does on every step:

* the step of the next control tick, and the run's last step;
* a step in which a contact began (while pairs touch, the contact recorder reads the
  arbiters after every step, in Python);
* a step at which a clearance's list must be built again (its Verlet bound fails);
* a step after which the state is not finite or has run away, or the goal is reached.

It measures the step of a tick and one that reaches the goal, as the measure stage would,
and the loop goes on from its checks; the others it leaves to the loop to measure. The
steps it takes to the end are those whose stages would only update the running clearance
minima and the recording. :class:`Substeps` says when a run may use it: no script, no moving
obstacles, point-mass agents on the world's batch paths, no escape under way (whose watch
acts every step), nothing touching.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numba import njit

from . import chipmunk, kernels

if TYPE_CHECKING:
    from .control import FormationController
    from .loop import _Recorder, _RunState
    from .proximity import AgentClearance, ObstacleClearance
    from .world import World

TICK, GOAL, CONTACT, REBUILD, DIVERGED = range(5)
"""Why :func:`glide` stopped at a step: measured, the step of the next control tick (or the
last) and the goal reached; not measured, a contact began, a clearance list must be built
again, the state diverged."""


@njit(cache=True)
def _min(a: float, b: float) -> float:
    """Python's ``min(a, b)``: ``b`` if ``b < a``, else ``a`` (also when one is nan)."""
    return b if b < a else a


@njit(cache=True)
def glide(handles: np.ndarray, set_count: np.ndarray, get_count: np.ndarray, force_count: int,
          get_buffer: np.ndarray, rows: np.ndarray, agent_rows: np.ndarray, begun: np.ndarray,
          clock: np.ndarray, dt: float, first: int, stop: int, every: int, x: np.ndarray,
          v: np.ndarray, positions: np.ndarray, velocities: np.ndarray, rec_t: np.ndarray,
          rec_modes: np.ndarray, rec_error: np.ndarray, rec_obstacle: np.ndarray,
          rec_agents: np.ndarray, rec_walls: np.ndarray, size: np.ndarray, modes: np.ndarray,
          h: np.ndarray, leader: int, goal: np.ndarray, tolerance: float,
          formation_tolerance: float, runaway: float, horizon: float, walls: bool,
          built_at: np.ndarray, starts: np.ndarray, starts0: np.ndarray, agent: np.ndarray,
          capsule: np.ndarray, ends: np.ndarray, capsule_radius_sum: np.ndarray,
          is_wall: np.ndarray, obstacle_limit: float, wall_limit: float,
          pairs_at: np.ndarray, first_agent: np.ndarray, second_agent: np.ndarray,
          pair_radius_sum: np.ndarray, built_gap: np.ndarray, pair_limit: float,
          gaps: np.ndarray, last: np.ndarray, summary: np.ndarray) -> tuple[int, int]:
    """Take physics steps ``first, first + 1, ...`` until one needs the loop's stages
    (the module's list), and return ``(step, why)`` for that step, taken and read.

    Each step, as :meth:`pmform.sim.world.World.step` and the loop's stages do it:

    1. the held forces written (:func:`pmform.sim.chipmunk.write_forces` with
       ``handles``, ``set_count`` and ``force_count``);
    2. ``clock[0] += dt`` and the space stepped (:func:`pmform.sim.chipmunk.space_step`);
    3. the state read (:func:`pmform.sim.chipmunk.read_state` with ``get_count``,
       ``get_buffer``, ``rows`` and ``agent_rows``) into the recording's next rows
       ``positions[k]``, ``velocities[k]`` (``k = size[0]``) on a step that ``every``
       divides, else into ``x`` and ``v``;
    4. a new contact (``begun[0]`` changed): stop here (``CONTACT``);
    5. the summary (:func:`pmform.sim.kernels.formation_summary` over ``h``, ``leader``,
       ``goal``): a spread beyond ``runaway`` (or nan) stops here (``DIVERGED``);
    6. the clearances' minima from their lists, as
       :meth:`pmform.sim.proximity.ObstacleClearance.min_gaps` (``built_at``, ``starts``,
       ``starts0``, ``agent``, ``capsule``, ``ends``, ``capsule_radius_sum``, ``is_wall``,
       ``obstacle_limit``, ``wall_limit``) and
       :meth:`pmform.sim.proximity.AgentClearance.min_gap` (``pairs_at``, ``first_agent``,
       ``second_agent``, ``pair_radius_sum``, ``built_gap``, ``pair_limit``; no list when
       ``pairs_at`` is empty: fewer than two agents) compute them, capped at ``horizon``:
       a failed bound stops here (``REBUILD``);
    7. the step is measured, as the measure stage keeps it: ``last`` = the three answers
       (obstacles, walls, agents), the running minima ``gaps`` (obstacles, agents, walls if
       ``walls``) lowered;
    8. the step of the next tick or the last (``step == stop``: ``TICK``), or the goal
       reached (:func:`pmform.core.stops.in_goal` with ``tolerance`` and
       ``formation_tolerance``: ``GOAL``): ``summary`` = the summary, and stop here;
    9. on a recorded step the sample written (``rec_t``, ``rec_modes`` = ``modes``,
       ``rec_error``, the minima capped as :meth:`pmform.sim.loop._Recorder.append` caps
       them), ``size[0]`` raised and ``gaps`` set back to inf.

    Of a step that stops at 4–6 nothing is kept but its physics, its clock and its state
    read: the loop measures it again. One that stops at 8 is measured: the loop goes on
    from its checks.
    """
    begun_before = begun[0]
    agents = x.shape[0]
    for step in range(first, stop + 1):
        chipmunk.write_forces(handles, set_count, force_count)
        clock[0] += dt
        chipmunk.space_step(handles, dt)
        k = size[0]
        recorded = step % every == 0
        xs = positions[k] if recorded else x
        vs = velocities[k] if recorded else v
        chipmunk.read_state(handles, get_count, get_buffer, rows, agent_rows, xs, vs)
        if begun[0] != begun_before:
            return step, CONTACT
        error, cx, cy, spread, leader_distance = kernels.formation_summary(xs, h, leader, goal)
        if not spread <= runaway:
            return step, DIVERGED
        obstacle, wall, moved = kernels.listed_capsule_minima(
            xs, built_at, starts, starts0, agent, capsule, ends, capsule_radius_sum, is_wall)
        obstacle = _min(obstacle, horizon)
        wall = _min(wall, horizon)
        if not (obstacle <= obstacle_limit - moved and wall <= wall_limit - moved):
            return step, REBUILD
        pair = horizon
        if pairs_at.shape[0] == agents and agents >= 2:
            smallest, moved = kernels.listed_pair_gaps(xs, pairs_at, first_agent,
                                                       second_agent, pair_radius_sum,
                                                       built_gap)
            pair = _min(smallest, horizon)
            if not pair <= pair_limit - 2.0 * moved:
                return step, REBUILD
        last[0] = obstacle
        last[1] = wall
        last[2] = pair
        if obstacle < gaps[0]:
            gaps[0] = obstacle
        if walls and wall < gaps[2]:
            gaps[2] = wall
        if pair < gaps[1]:
            gaps[1] = pair
        reached = kernels._in_goal(error, cx, cy, goal[0], goal[1], tolerance,
                                   formation_tolerance)
        if step == stop or reached:
            summary[0] = error
            summary[1] = cx
            summary[2] = cy
            summary[3] = spread
            summary[4] = leader_distance
            return step, TICK if step == stop else GOAL
        if recorded:
            rec_t[k] = step * dt
            rec_modes[k] = modes
            rec_error[k] = error
            rec_obstacle[k] = _min(gaps[0], horizon)
            rec_agents[k] = gaps[1]
            if walls:
                rec_walls[k] = _min(gaps[2], horizon)
            size[0] = k + 1
            gaps[0] = gaps[1] = gaps[2] = math.inf
    return stop, TICK       # not reached: the loop returns at ``stop``


class Substeps:
    """Takes a run's steps between control ticks through :func:`glide` where it may.

    Parameters
    ----------
    world : pmform.sim.world.World
    recorder : pmform.sim.loop._Recorder
    controller : pmform.sim.control.FormationController
        The built-in controller: while its escape is under way, the loop's stall watch acts
        on every step.
    obstacle_gaps : pmform.sim.proximity.ObstacleClearance
    agent_gaps : pmform.sim.proximity.AgentClearance
        The clearances' lists, measured here as they measure them
        (:meth:`~pmform.sim.proximity.ObstacleClearance.listed`).
    dt : float
        The physics step.
    substeps, every, n_steps : int
        Physics steps per control period, ``simulation.record_every``, the run's steps.
    leader : int
        The leader's row, -1 without one (the formation summary's reference).
    runaway : float
        The spread from the goal beyond which the run has diverged.
    walls : bool
        Whether wall clearances are kept.
    """

    def __init__(self, world: World, recorder: _Recorder, controller: FormationController,
                 obstacle_gaps: ObstacleClearance, agent_gaps: AgentClearance, dt: float,
                 substeps: int, every: int, n_steps: int, leader: int, runaway: float,
                 walls: bool) -> None:
        self.world, self.rec, self.controller = world, recorder, controller
        self.obstacle_gaps, self.agent_gaps = obstacle_gaps, agent_gaps
        self.dt, self.substeps, self.every, self.n_steps = dt, substeps, every, n_steps
        self.leader, self.runaway, self.walls = leader, runaway, walls
        self.horizon = obstacle_gaps.horizon
        self._shape = len(world.present), 2
        self._clock = np.zeros(1)
        self._size = np.zeros(1, dtype=np.int64)
        self._gaps, self._last, self._summary = np.zeros(3), np.zeros(3), np.zeros(5)
        self._rows = (recorder.positions, recorder.velocities, recorder.t, recorder.modes,
                      recorder.formation_error, recorder.clearance_obstacle,
                      recorder.clearance_agents,
                      recorder.clearance_walls if walls else np.zeros(1))
        self._direct = self._io = None
        self.steps_taken = 0
        """Steps taken inside :func:`glide` and kept (not handed back), for the tests."""

    def take(self, s: _RunState, step: int) -> tuple[int, tuple | None] | None:
        """Take the steps after ``step`` up to the first that needs the loop's stages.

        Returns
        -------
        (step, summary) or None
            The step taken last, with ``s.x`` and ``s.v`` its state (the recording's next
            rows on a recorded step, else new arrays) and the running minima in ``s``; and,
            when it was measured, the measure stage's summary and ``s.error`` (else None:
            the loop measures it). None when the steps cannot be taken here now (the loop
            then takes the next one itself).
        """
        if step >= self.n_steps or self.controller.escaping:
            return None
        direct = self.world.direct_steps()
        if direct is None:
            return None
        x, v = np.empty(self._shape), np.empty(self._shape)        # new arrays: see loop
        obstacle_list = self.obstacle_gaps.listed(x)
        agent_list = self.agent_gaps.listed(x)
        if obstacle_list is None or agent_list is None:
            return None
        if direct is not self._direct:
            self._direct = direct
            self._io = (direct.handles, direct.set_count,
                        direct.get_count, direct.force_count, direct.get_buffer, direct.rows,
                        direct.agent_rows, self.world.contacts.begun_count)
        stop = min((step // self.substeps + 1) * self.substeps, self.n_steps)
        rec, world = self.rec, self.world
        rec.prepare(rec.size + (stop - step) // self.every + 1)
        clock, size, gaps, last = self._clock, self._size, self._gaps, self._last
        clock[0] = world.time
        size[0] = rec.size
        gaps[0], gaps[1], gaps[2] = s.gap_obstacle, s.gap_agents, s.gap_walls
        (last[0], last[1]), last[2] = self.obstacle_gaps.last, self.agent_gaps.last
        taken, why = glide(
            *self._io, clock, self.dt, step + 1, stop, self.every, x, v, *self._rows, size,
            s.modes, s.h, self.leader, s.goal, s.tolerance, s.formation_tolerance,
            self.runaway, self.horizon, self.walls, *obstacle_list, *agent_list, gaps, last,
            self._summary)
        world.stepped_directly(float(clock[0]))
        rec.size = int(size[0])
        s.gap_obstacle, s.gap_agents, s.gap_walls = gaps.tolist()
        obstacle, wall, agents = last.tolist()
        self.obstacle_gaps.last, self.agent_gaps.last = (obstacle, wall), agents
        self.steps_taken += taken - step - 1
        if taken % self.every == 0:
            s.x, s.v = rec.next_rows()
        else:
            s.x, s.v = x, v
        if why > GOAL:
            return taken, None
        summary = tuple(self._summary.tolist())
        s.error = summary[0]
        return taken, summary
