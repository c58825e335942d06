"""The physics steps between two control ticks, taken in one compiled call.

Between control ticks the loop's stages (:mod:`pmform.sim.loop`) do the same few things
each step: write the held forces, step the space, read the state, measure it (the formation
summary, the clearances to obstacles, walls and teammates), check the goal and record a
sample. Each is already one compiled pass or one call into pymunk, but a step makes about a
dozen of them, and their dispatch and the Python around them cost, at N = 1000, about as much
as the physics step itself.

:func:`pmform.sim.kernels.glide` takes such steps in one compiled call. It makes the same
calls into pymunk's extension (:func:`~pmform.sim.kernels.write_forces`, ``space_step``,
``read_state``), measures with the same kernels
(:func:`~pmform.sim.kernels.formation_summary`, the clearances' Verlet lists through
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

The kernel lives in ``kernels.py`` beside the kernels it calls: Numba's cache on disk is
made again when a kernel's own file changes, not when a function it calls in another file
does, so a kernel calling another module's kernels would keep their old code.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .kernels import GLIDE_GOAL, glide

if TYPE_CHECKING:
    from .control import FormationController
    from .loop import _Recorder, _RunState
    from .proximity import AgentClearance, ObstacleClearance
    from .world import World


class Substeps:
    """Takes a run's steps between control ticks through :func:`pmform.sim.kernels.glide`
    where it may.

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
        """Steps taken inside the kernel and kept (not handed back), for the tests."""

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
        if why > GLIDE_GOAL:
            return taken, None
        summary = tuple(self._summary.tolist())
        s.error = summary[0]
        return taken, summary
