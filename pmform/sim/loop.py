"""The simulation loop: one function, from a Scenario to a Result.

:func:`simulate` builds the run (:class:`_Run`: world, obstacles, controller, neighbour
lists, script, recorder) and runs it as a short pipeline of named stages. Each stage is a
method that reads and writes the one object that changes during a run, :class:`_RunState`
(offsets, goal, tolerances, state, held input and modes, clearance minima, status)::

    at t = 0         x, v = world.state(); a control tick; the first sample

    per physics step dt:
    physics step     moving obstacles get the velocity that keeps them on their path;
                     world.step(dt): pymunk integrates under the held forces and reports
                     contacts; x, v = world.state()
    measure          formation summary (of unicycle robots' points ahead); divergence first
                     (then nothing else is measured), else the running minima of the
                     clearances (of the bodies)
    checks           goal reached; leader stalled (at the end of a control period)
    script           the script's hooks, then a stop asked for through the view
    record           a sample every ``simulation.record_every`` steps, and the last one
    control tick     at the end of every control period T, for the next one: script events
                     that are due fire (they may change obstacles, formation, target, gains);
                     u = controller(x, v, t), then the script's custom controllers; the world
                     holds force = mass * u over the period (ZOH)

The run stops when the goal is reached (the formation reference within ``goal.tolerance`` of
the target and the formation error below ``goal.formation_tolerance``), when the state stops
being finite or runs away (status ``diverged``), when the leader has come no closer to the
target for ``simulation.stall_time`` (status ``stalled``), when a hook calls
``view.stop(reason)`` (status ``stopped``), or at ``simulation.duration``.

Between two control ticks a run with no script, no moving obstacles, point-mass agents and
nothing touching takes its steps in one compiled call (:mod:`pmform.sim.substeps`), which
does what these stages do on such steps and hands back to them, already taken, any step
that needs more (the tick, a contact, a list to build again, the goal, divergence).

Everything a scenario does not use costs nothing per step: what a run needs is chosen once
before the loop (the script stage and the moving obstacles' physics step in
:meth:`_Run.stages`, walls by a flag), so without a script, moving obstacles or walls the
loop runs exactly the checks above.
"""

from __future__ import annotations

import dataclasses
import math
import mmap
import time
import weakref
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from ..core import formation
from ..core.stops import in_goal, stall_check
from ..output import metrics
from ..output.result import Result
from ..scenario import Scenario
from . import kernels
from .control import FormationController, neighbour_horizon, scenario_obstacles
from .events import OBSTACLE_ACTIONS, Plan, action_path
from .proximity import AgentClearance, ObstacleClearance, ObstacleNeighbours, Obstacles
from .script import Script, ScriptedControl, View
from .substeps import Substeps
from .unicycle import ControlPoints
from .world import World


@dataclass(slots=True)
class _RunState:
    """What changes during a run, in one place: every stage of :class:`_Run` is passed it.

    Attributes
    ----------
    h : (N, 2) array
        The formation offsets now (events may set a new formation).
    goal : (2,) array
        The target now (events may move it).
    goal_xy : (float, float)
        The same as two Python floats, for the goal check (no NumPy scalars per step).
    tolerance, formation_tolerance : float
        ``goal.tolerance`` and ``goal.formation_tolerance`` now.
    x, v : (N, 2) arrays
        Positions and velocities after the last physics step.
    u : (N, 2) array
        The accelerations held since the last control tick (zero-order hold).
    modes : (N,) int8 array
        The agents' modes from the last control tick.
    error : float
        The formation error of ``x``.
    gap_obstacle, gap_agents, gap_walls : float
        The smallest clearances since the last sample (inf right after one).
    status, reason : str
        How the run ends; ``status`` is ``"finished"`` while it runs.
    time_to_goal : float or None
        When the goal was reached.
    """

    h: np.ndarray
    goal: np.ndarray
    goal_xy: tuple[float, float]
    tolerance: float
    formation_tolerance: float
    x: np.ndarray
    v: np.ndarray
    u: np.ndarray
    modes: np.ndarray
    error: float = math.nan
    gap_obstacle: float = np.inf
    gap_agents: float = np.inf
    gap_walls: float = np.inf
    status: str = "finished"
    reason: str = "reached simulation.duration"
    time_to_goal: float | None = None


_MADV_POPULATE_WRITE = 23
"""Linux's ``madvise`` advice (5.14 and later) that maps a range's pages writable at once;
Python's :mod:`mmap` does not name it."""


def anonymous_memory(shape: tuple[int, ...],
                     dtype: type = float) -> tuple[mmap.mmap, np.ndarray]:
    """An uninitialised array in an anonymous memory mapping of its own, and the mapping.

    Its memory is ordinary 4 KiB pages: NumPy asks the kernel for transparent huge pages for
    large arrays, and where memory is fragmented each first write to 2 MB of those waits
    for the kernel to find and clear a huge page (measured here: 25 µs against 3 µs per
    4 KiB). The recordings of a run (:class:`_RecordedRows`) and of a pack of runs
    (:mod:`pmform.sim.packed`) live in such memory.
    """
    count = math.prod(shape)
    mapping = _anonymous_mapping(count * np.dtype(dtype).itemsize)
    return mapping, np.frombuffer(mapping, dtype=dtype, count=count).reshape(shape)


def _anonymous_mapping(size: int) -> mmap.mmap:
    """A private anonymous memory mapping of ``size`` bytes (at least one)."""
    return mmap.mmap(-1, max(1, size), flags=mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS)


class _PagePool:
    """The mappings of recordings nothing refers to any more, their pages still in place,
    for the next recordings of the process (:class:`_RecordedRows`).

    A fresh page costs the kernel a clearing on its first write (2 ms for the 4.8 MB of one
    recorded array of 300 steps at N = 1000 here, 0.07 ms when its pages are in place
    already), so a process that runs one simulation after another (a sweep's worker, a
    notebook, a benchmark) writes the next recording into the pages of the last one it let
    go, which are still mapped. A mapping comes back when the last array or view of its
    memory is gone (a finalizer on the array that owns it: NumPy's views refer to that
    array, not to one another). At most :data:`KEPT_BYTES` are kept, the oldest let go (and
    unmapped) first; a mapping is handed out for a recording of at least half its size.
    """

    KEPT_BYTES = 256 << 20
    """Bytes of mappings kept at most; a larger mapping is unmapped as usual."""

    def __init__(self) -> None:
        self._free: list[tuple[mmap.mmap, int]] = []

    def take(self, size: int) -> tuple[mmap.mmap, int] | None:
        """The smallest kept mapping of ``size`` to ``2 · size`` bytes, taken out, with the
        bytes of its start whose pages are in place; None when there is none."""
        fits = [k for k, (mapping, _) in enumerate(self._free)
                if size <= len(mapping) <= 2 * size]
        if not fits:
            return None
        return self._free.pop(min(fits, key=lambda k: len(self._free[k][0])))

    def give(self, held: list) -> None:
        """``held = [mapping, bytes in place]``: a recording's mapping, let go."""
        mapping, ready = held
        if len(mapping) > self.KEPT_BYTES:
            return
        self._free.append((mapping, ready))
        while sum(len(m) for m, _ in self._free) > self.KEPT_BYTES:
            del self._free[0]


_PAGES = _PagePool()


class _RecordedRows:
    """A preallocated float array of ``shape`` whose memory pages are put in place ahead of
    the rows written, a chunk at a time.

    The first write to each 4 KiB page of a fresh array traps to the kernel, which maps and
    zeroes it. Where page faults are slow (virtual machines and sandboxes under load: up to
    20 µs a page here, 0.2 ms a step for the two recorded (N, 2) rows at N = 1000, more than
    a pymunk step) that is the largest cost of recording. A large array is therefore an
    anonymous mapping whose pages are asked for in chunks of :data:`CHUNK` bytes with one
    ``madvise(MADV_POPULATE_WRITE)`` call each, before the rows in them are written: the
    same pages in far fewer kernel entries, paid as the run goes (a run that stops early
    never pays for the rest, and the first step waits for no more than a chunk). The
    mapping is one a recording of the process let go, when there is one (:class:`_PagePool`:
    its pages are in place already). Elsewhere (no such advice, or a small array) it is a
    plain ``numpy.empty``.
    """

    CHUNK = 32 << 20
    """Bytes put in place at a time."""

    SMALLEST = 1 << 20
    """Bytes below which an array is a plain ``numpy.empty`` (its faults cost little)."""

    def __init__(self, shape: tuple[int, ...]) -> None:
        count = math.prod(shape)
        self._map: mmap.mmap | None = None
        self._ready = 0                                # bytes in place so far
        if 8 * count >= self.SMALLEST and hasattr(mmap.mmap, "madvise"):
            kept = _PAGES.take(8 * count)
            self._map, self._ready = (_anonymous_mapping(8 * count), 0) if kept is None else kept
            # the array that owns the memory: every view of it refers to it, not to a view
            owner = np.frombuffer(self._map, dtype=float, count=count)
            self._held = [self._map, self._ready]       # what goes back to the pool
            weakref.finalize(owner, _PAGES.give, self._held)
            self.array = owner.reshape(shape)
        else:
            self.array = np.empty(shape)
        self._row_bytes = self.array[0].nbytes if len(self.array) else 0

    @property
    def mapped(self) -> bool:
        """Whether the pages are put in place chunk by chunk (else faulted one by one)."""
        return self._map is not None

    def ready(self, row: int) -> None:
        """Put the pages of ``row`` (and of the chunk after it) in place, if not yet."""
        end = (row + 1) * self._row_bytes
        if self._map is None or end <= self._ready:
            return
        stop = min(len(self._map), max(end, self._ready + self.CHUNK))
        stop = min(len(self._map), -(-stop // mmap.PAGESIZE) * mmap.PAGESIZE)
        try:
            self._map.madvise(_MADV_POPULATE_WRITE, self._ready, stop - self._ready)
        except OSError:                                # an older kernel: fault page by page
            self._map = None
            return
        self._ready = self._held[1] = stop


class _Recorder:
    """Preallocated arrays for the recorded samples; the obstacle positions and the wall
    clearance only when the scenario has something to put there (``scene``, ``walls``).
    Obstacle and wall clearances are recorded capped at ``horizon`` (also when nothing was
    measured since the last sample: a diverged step). On a recorded step the physics step
    reads the state straight into the rows the next sample goes to (:meth:`next_rows`).
    With unicycle robots (``robots``, the world) their headings and wheel speeds are
    recorded too."""

    def __init__(self, capacity: int, n: int, scene: _Scene | None, walls: bool,
                 horizon: float, robots: World | None = None) -> None:
        self.t = np.empty(capacity)
        rows = _RecordedRows((capacity, n, 2)), _RecordedRows((capacity, n, 2))
        self.positions, self.velocities = (r.array for r in rows)
        self._mapped = tuple(r for r in rows if r.mapped)    # those put in place as we go
        self._lent: np.ndarray | None = None
        self.modes = np.empty((capacity, n), dtype=np.int8)
        self.formation_error = np.empty(capacity)
        self.clearance_obstacle = np.empty(capacity)
        self.clearance_agents = np.empty(capacity)
        self.scene, self.horizon = scene, horizon
        self.obstacle_positions = None if scene is None else np.empty((capacity,
                                                                       len(scene.radii), 2))
        self.clearance_walls = np.empty(capacity) if walls else None
        self.robots = robots
        self.headings = None if robots is None else np.empty((capacity, n))
        self.wheel_speeds = None if robots is None else np.empty((capacity, n, 2))
        self.size = 0

    def append(self, s: _RunState, t: float) -> None:
        """The record stage: one sample of the run at time ``t``.

        Reads ``s.x``, ``s.v`` (copied unless read into the next rows already),
        ``s.modes``, ``s.error``, ``s.gap_obstacle``, ``s.gap_agents``, ``s.gap_walls`` and
        the scene's obstacle positions; writes the next row of every array, and sets the
        clearance minima in ``s`` back to inf, so the next sample's are counted afresh.
        """
        k, horizon = self.size, self.horizon
        self.t[k] = t
        x = s.x
        if x is not self._lent:                        # else read into its row already
            for rows in self._mapped:
                rows.ready(k)
            self.positions[k] = x
            self.velocities[k] = s.v
        self.modes[k] = s.modes
        self.formation_error[k] = s.error
        self.clearance_obstacle[k] = min(s.gap_obstacle, horizon)
        self.clearance_agents[k] = s.gap_agents
        if self.obstacle_positions is not None:
            self.obstacle_positions[k] = self.scene.positions
        if self.clearance_walls is not None:
            self.clearance_walls[k] = min(s.gap_walls, horizon)
        if self.robots is not None:
            self.headings[k] = self.robots.robot_headings
            self.wheel_speeds[k] = self.robots.wheel_speeds
        self.size = k + 1
        s.gap_obstacle = s.gap_agents = s.gap_walls = np.inf

    def prepare(self, row: int) -> None:
        """Put the pages of the rows up to ``row`` in place, for rows written in compiled
        code (:mod:`pmform.sim.substeps`), which cannot."""
        row = min(row, len(self.t) - 1)
        for rows in self._mapped:
            rows.ready(row)

    def next_rows(self) -> tuple[np.ndarray, np.ndarray]:
        """The rows of ``positions`` and ``velocities`` the next sample goes to, for the
        state to be read into (then :meth:`append` copies nothing)."""
        k = self.size
        for rows in self._mapped:
            rows.ready(k)
        self._lent = self.positions[k]
        return self._lent, self.velocities[k]

    def arrays(self) -> dict:
        k = self.size
        optional = {name: getattr(self, name)[:k] for name in ("obstacle_positions",
                                                               "clearance_walls", "headings",
                                                               "wheel_speeds")
                    if getattr(self, name) is not None}
        return dict(t=self.t[:k], positions=self.positions[:k], velocities=self.velocities[:k],
                    modes=self.modes[:k], formation_error=self.formation_error[:k],
                    clearance_obstacle=self.clearance_obstacle[:k],
                    clearance_agents=self.clearance_agents[:k], **optional)


class _StallWatch:
    """Notices a leader that has stopped getting closer to the goal (a planner caught in a
    local minimum of the potential must give up, not run silently to the time limit)."""

    def __init__(self, patience: float, tolerance: float) -> None:
        self.patience, self.tolerance = patience, tolerance
        self.retarget(0.0)

    def retarget(self, t: float) -> None:
        """A new goal: progress is counted afresh from time ``t``."""
        self.best, self.since = math.inf, t

    def stuck(self, distance: float, t: float) -> bool:
        """Whether the leader, ``distance`` from the goal at time ``t``, has made no
        progress for longer than the patience (:func:`pmform.core.stops.stall_check`)."""
        self.best, self.since, stuck = stall_check(distance, t, self.best, self.since,
                                                   self.tolerance, self.patience)
        return stuck


class _Scene:
    """The obstacles during a run: keeps the pymunk world, the shared geometry the controller
    and clearance read (:class:`~pmform.sim.proximity.Obstacles`) and the recorded positions in
    step as obstacles move along their paths and events add, move or remove them.

    ``positions`` holds every obstacle the run can have (the scenario's, then those the
    script adds), nan while absent; it is recorded only when obstacles move or events change
    them (``records``).
    """

    def __init__(self, scenario: Scenario, world: World, obstacles: Obstacles) -> None:
        self.world, self.obstacles = world, obstacles
        self.paths = scenario.obstacle_paths
        self.moving_ids = np.flatnonzero(scenario.obstacle_moving)
        self.present = np.ones(len(self.moving_ids), dtype=bool)
        self.held = np.zeros((len(self.moving_ids), 2))
        added = scenario.script.added_radii if scenario.script is not None else {}
        self.radii = np.concatenate([scenario.obstacle_radii,
                                     [added[j] for j in sorted(added)]])
        self.positions = np.full((len(self.radii), 2), np.nan)
        self.positions[:len(scenario.obstacle_radii)] = scenario.obstacle_centers
        self.records = self.paths is not None or (scenario.script is not None and any(
            isinstance(a, OBSTACLE_ACTIONS) for e in scenario.script.events for a in e.actions))

    def before_step(self, step: int, dt: float) -> None:
        """Give each moving body the velocity that takes it to its path point at the end of
        this step (written to pymunk only when it changes)."""
        velocity, self._next = self.paths.step(step * dt, dt)
        changed = (velocity != self.held).any(axis=1) & self.present
        if changed.any():
            self.world.set_obstacle_velocities(self.moving_ids[changed], velocity[changed])
            self.held[changed] = velocity[changed]

    def after_step(self) -> None:
        """The moving obstacles are where their paths say at the end of the step."""
        where = self._next
        self.obstacles.move(where[self.present], self.held[self.present])
        self.positions[self.moving_ids[self.present]] = where[self.present]

    def apply(self, plan: Plan, t: float) -> None:
        """Carry out the obstacle changes of fired events in the world and the geometry."""
        for change, j in plan.obstacle_changes:
            if change == "remove":
                self.world.remove_obstacle(j)
                self.present &= self.moving_ids != j
                self.positions[j] = np.nan
            elif change == "add":
                self.world.add_obstacle(j, plan.obstacles[j].center, plan.obstacles[j].radius)
            else:
                self.world.move_obstacle(j, plan.obstacles[j].center)
            if change != "remove":
                self.positions[j] = plan.obstacles[j].center
        plan.obstacle_changes.clear()
        if self.paths is not None:
            self.positions[self.moving_ids[self.present]] = self.paths.position(t)[self.present]
        ids = np.array(sorted(plan.obstacles), dtype=np.intp)
        self.obstacles.replace(self.positions[ids], self.radii[ids],
                               [plan.obstacles[j].moving for j in ids], ids)


class _Events:
    """The script's events waiting to fire, and the :class:`~pmform.sim.events.Plan` they
    change."""

    def __init__(self, scenario: Scenario) -> None:
        events = scenario.script.events
        self.plan = Plan(scenario)
        self.timed = sorted((e.at, k) for k, e in enumerate(events) if e.at is not None)
        self.waiting = [k for k, e in enumerate(events) if e.when is not None]
        self.events = events

    def fire(self, t: float, view: View) -> bool:
        """Perform the events due at control tick ``t`` (in list order); True if any was."""
        due = []
        while self.timed and self.timed[0][0] <= t + 1e-9:
            due.append(self.timed.pop(0)[1])
        for k in list(self.waiting):
            if self.events[k].when(view):
                due.append(k)
                self.waiting.remove(k)
        for k in sorted(due):
            actions = self.events[k].actions
            for i, action in enumerate(actions):
                action.apply(self.plan, action_path(k, i, len(actions)))
        return bool(due)


MEASURABLE = 1.0e12
"""Farthest an agent may be from the goal (m) for distances to be measured at all: beyond
it a run is diverged whatever ``simulation.runaway_distance`` says."""


def goal_reason(t: float) -> str:
    """Why a run that reached its goal at time ``t`` stopped."""
    return f"goal reached in formation at t = {t:.3f} s"


def stall_reason(stall_time: float, t: float) -> str:
    """Why a run whose leader stalled at time ``t`` stopped."""
    return (f"the leader came no closer to the goal for simulation.stall_time = "
            f"{stall_time} s (a local minimum of the potential?) at t = {t:.3f} s")


def divergence(spread: float, runaway: float, t: float) -> str:
    """Why a run whose agents are ``spread`` from the goal at time ``t`` diverged."""
    if not math.isfinite(spread):
        return f"non-finite state at t = {t:.3f} s"
    if spread > runaway:
        return (f"an agent ran more than simulation.runaway_distance = {runaway} m from the "
                f"goal at t = {t:.3f} s")
    return (f"an agent ran more than {MEASURABLE:.0e} m from the goal at t = {t:.3f} s, "
            "beyond what can be measured")


def build_world(scenario: Scenario) -> World:
    """The pymunk world a scenario describes (agents at their start, obstacles and walls as
    they are at t = 0)."""
    sim = scenario.data["simulation"]
    return World(scenario.positions, scenario.velocities, radius=scenario.radius,
                 mass=scenario.mass, obstacle_centers=scenario.obstacle_centers,
                 obstacle_radii=scenario.obstacle_radii,
                 obstacle_moving=scenario.obstacle_moving, walls=scenario.walls,
                 elasticity=sim["elasticity"], friction=sim["friction"], batch=sim["batch"],
                 unicycle=scenario.unicycle, headings=scenario.headings, dt=sim["dt"])


class _Run:
    """One run of a scenario: the parts fixed before the loop (world, obstacles, controller,
    neighbour lists, script, recorder, limits) and the stages of a physics step.

    Each stage is a method taking the :class:`_RunState` ``s`` and, where it needs them, the
    number of steps taken ``step`` and the time ``t = step · dt``; its docstring says what it
    reads and writes in ``s``. Besides ``s``, a stage changes only what this object owns: the
    world, the scene and obstacles, the controller, the stall watch and the recorder.
    """

    def __init__(self, scenario: Scenario, world: World | None = None) -> None:
        sim, goal_table = scenario.data["simulation"], scenario.data["goal"]
        self.scenario = scenario
        self.dt, self.substeps, self.every = sim["dt"], scenario.substeps, sim["record_every"]
        self.n_steps = math.ceil(sim["duration"] / self.dt - 1e-9)
        self.world = world = build_world(scenario) if world is None else world
        self.obstacles = obstacles = scenario_obstacles(scenario)
        horizon = sim["clearance_horizon"]
        self.obstacle_gaps = ObstacleClearance(obstacles, scenario.radius, horizon)
        self.agent_gaps = AgentClearance(scenario.radius, horizon)
        unicycles = scenario.unicycle is not None
        # one list for the controller's detection and planner (of the points ahead of
        # unicycle robots)
        shared = ObstacleNeighbours(obstacles, scenario.control_radius, neighbour_horizon(
            scenario.data["control"]["detection_radius"], scenario.potential,
            scenario.control_radius, obstacles))
        self.builtin = self.controller = FormationController.from_scenario(
            scenario, obstacles, shared)
        self.scene = _Scene(scenario, world, obstacles)
        self.walls = scenario.walls is not None
        self.view = self.events = self.hooks = None
        if scenario.script is not None:
            self._attach(scenario.script)
        self.robots = scenario.unicycle
        if unicycles:
            self.controller = ControlPoints(self.controller, world)
        self.leader = scenario.leader
        self.leader_row = -1 if self.leader is None else self.leader
        self.rec = _Recorder(self.n_steps // self.every + 2, scenario.n_agents,
                             self.scene if self.scene.records else None, self.walls, horizon,
                             world if unicycles else None)
        self.stall_time = sim["stall_time"]
        self.stall = _StallWatch(self.stall_time, goal_table["tolerance"])
        self.runaway_distance = sim["runaway_distance"]
        self.runaway = min(self.runaway_distance, MEASURABLE)
        # bound once: the per-step path calls these
        self.apply_accelerations, self.world_step = world.apply_accelerations, world.step
        self.world_state = world.state
        self.formation_summary = kernels.formation_summary
        self.obstacle_min_gaps = self.obstacle_gaps.min_gaps
        self.agent_min_gap = self.agent_gaps.min_gap

    def _attach(self, script: Script) -> None:
        """The script's view of the run, its events, hooks and custom controllers."""
        self.view = View(self.scenario, self.obstacles, self.world.contacts.episodes)
        self.events = _Events(self.scenario) if script.events else None
        self.hooks = script.hooks or None
        if script.controllers:
            self.controller = ScriptedControl(self.builtin, script.controllers, self.view)

    def start(self) -> _RunState:
        """The run at t = 0: the state read from the world, the first control tick and the
        first sample. Returns the :class:`_RunState` the stages then carry on."""
        scenario = self.scenario
        x, v = self.world_state()
        goal_table = scenario.data["goal"]
        goal = scenario.goal
        s = _RunState(h=scenario.offsets, goal=goal, goal_xy=(float(goal[0]), float(goal[1])),
                      tolerance=goal_table["tolerance"],
                      formation_tolerance=goal_table["formation_tolerance"], x=x, v=v,
                      u=np.zeros_like(x), modes=np.zeros(scenario.n_agents, dtype=np.int8))
        self.control_tick(s, 0)
        s.error = formation.formation_error(self._formation_points(x), s.h, self.leader)
        s.gap_obstacle, gap_walls = self.obstacle_min_gaps(x)
        s.gap_agents = self.agent_min_gap(x)
        if self.walls:
            s.gap_walls = gap_walls
        self.rec.append(s, 0.0)
        return s

    def _formation_points(self, x: np.ndarray) -> np.ndarray:
        """What the formation error and the goal are measured on: the agents, or the points
        ahead of unicycle robots (what the controller steers; clearances are the bodies')."""
        return x if self.robots is None else self.world.points_ahead

    def glide(self) -> Substeps | None:
        """The compiled path for the steps between control ticks (:mod:`pmform.sim.substeps`)
        when this run's stages on them are only those it takes: no script, no moving
        obstacles, point-mass agents; None otherwise."""
        if self.view is not None or self.scene.paths is not None or self.robots is not None:
            return None
        return Substeps(self.world, self.rec, self.builtin, self.obstacle_gaps, self.agent_gaps,
                        self.dt, self.substeps, self.every, self.n_steps, self.leader_row,
                        self.runaway, self.walls)

    def stages(self) -> tuple:
        """The stages this scenario needs, chosen once, in the order they run: (physics step,
        measure, checks, script or None, record, control tick)."""
        physics = self.physics_step if self.scene.paths is None else self.physics_step_moving
        script = None if self.view is None else self.script_hooks
        return physics, self.measure, self.checks, script, self.rec.append, self.control_tick

    def advance(self) -> Callable[[_RunState, int], bool]:
        """The stages after the physics step, chosen once and bound as one function
        ``after_physics(s, step) -> ended``: measure, then :meth:`after_measure`'s stages.
        :func:`simulate` calls it after each physics step, and so does a pack of runs
        (:func:`pmform.sim.packed.simulate_many`)."""
        measure, after_measure, dt = self.measure, self.after_measure(), self.dt

        def after_physics(s: _RunState, step: int) -> bool:
            return after_measure(s, step, measure(s, step * dt))

        return after_physics

    def after_measure(self) -> Callable[[_RunState, int, tuple | None], bool]:
        """The stages after the measure, chosen once and bound as one function
        ``after_measure(s, step, summary) -> ended`` (``summary`` as :meth:`measure` returns
        it): checks, the script, record (every ``record_every`` steps and at the end), then,
        unless the run ended at ``step``, the control tick at the end of a control period.
        The compiled substeps call it for a step they have measured."""
        _, _, checks, script_hooks, record, control_tick = self.stages()
        dt, substeps, every, n_steps = self.dt, self.substeps, self.every, self.n_steps

        def after_measure(s: _RunState, step: int, summary: tuple | None) -> bool:
            t = step * dt
            if summary is not None:
                checks(s, summary, step, t)
            if script_hooks is not None:
                script_hooks(s, step, t)
            ending = s.status != "finished" or step == n_steps
            if step % every == 0 or ending:
                record(s, t)
            if ending:
                return True
            if step % substeps == 0:                # for the next control period
                control_tick(s, step)
            return False

        return after_measure

    # ---------------------------------------------------------------- the stages, in order

    def physics_step(self, s: _RunState, step: int) -> None:
        """Physics step from ``(step - 1) · dt`` to ``step · dt`` under the held forces.

        Writes ``s.x`` and ``s.v``: on steps that are recorded, the recorder's next rows
        (the state is read straight into them), else new arrays.
        """
        self.world_step(self.dt)
        if step % self.every == 0:
            s.x, s.v = self.world_state(*self.rec.next_rows())
        else:
            s.x, s.v = self.world_state()

    def physics_step_moving(self, s: _RunState, step: int) -> None:
        """:meth:`physics_step` with moving obstacles: before it, their kinematic bodies get
        the velocity that takes them along their paths; after it, the obstacles the
        controller and clearance see are where the paths say. Writes ``s.x``, ``s.v``."""
        self.scene.before_step(step - 1, self.dt)
        self.physics_step(s, step)
        self.scene.after_step()

    def measure(self, s: _RunState, t: float) -> tuple | None:
        """Measure the state at time ``t``: the formation summary, then (unless the run
        diverged) the clearances.

        Reads ``s.x``, ``s.h``, ``s.goal``; writes ``s.error``, then either ``s.status`` and
        ``s.reason`` (diverged: the state is not finite or ran away, checked first since no
        distance means anything then) or the running minima ``s.gap_obstacle``,
        ``s.gap_agents`` and ``s.gap_walls``.

        Returns
        -------
        tuple or None
            :func:`~pmform.sim.kernels.formation_summary`'s ``(error, cx, cy, spread,
            leader_distance)`` for :meth:`checks`; None if the run diverged.
        """
        x = s.x
        summary = self.formation_summary(self._formation_points(x), s.h, self.leader_row,
                                         s.goal)
        s.error = summary[0]
        if not summary[3] <= self.runaway:          # the spread is nan when not finite
            s.status, s.reason = "diverged", divergence(summary[3], self.runaway_distance, t)
            return None
        gap, gap_walls = self.obstacle_min_gaps(x)  # min(s.gap_..., gap), without the call
        if gap < s.gap_obstacle:
            s.gap_obstacle = gap
        if self.walls and gap_walls < s.gap_walls:
            s.gap_walls = gap_walls
        gap = self.agent_min_gap(x)
        if gap < s.gap_agents:
            s.gap_agents = gap
        return summary

    def checks(self, s: _RunState, summary: tuple, step: int, t: float) -> None:
        """Stop checks at ``step`` (time ``t``): the goal, then (at control ticks) a stalled
        leader.

        Reads the summary from :meth:`measure`, ``s.goal_xy``, ``s.tolerance`` and
        ``s.formation_tolerance``; writes ``s.status``, ``s.reason`` and ``s.time_to_goal``
        when the run ends here.
        """
        error, ref_x, ref_y, _, leader_distance = summary
        goal_x, goal_y = s.goal_xy
        if in_goal(error, ref_x, ref_y, goal_x, goal_y, s.tolerance, s.formation_tolerance):
            s.status, s.time_to_goal, s.reason = "goal_reached", t, goal_reason(t)
        elif self.builtin.escaping:
            self.stall.retarget(t)             # the leader is on its way out of a trap
        elif (self.leader is not None and step % self.substeps == 0
              and self.stall.stuck(leader_distance, t)):
            s.status, s.reason = "stalled", stall_reason(self.stall_time, t)

    def script_hooks(self, s: _RunState, step: int, t: float) -> None:
        """The script's hooks see the state at ``step``, then a stop asked for through the
        view (by a hook, an event's condition or a custom controller) ends the run.

        Reads ``s.x``, ``s.v``, ``s.modes``, ``s.u``, ``s.goal``, ``s.h``; writes
        ``s.status`` and ``s.reason`` when stopped and nothing else ended the run first.
        """
        view = self.view
        if self.hooks is not None:
            view._update(t, step, s.x, s.v, s.modes, s.u, s.goal, s.h)
            for hook in self.hooks:
                hook(view)
        if view.stop_reason is not None and s.status == "finished":
            s.status = "stopped"
            s.reason = f"stopped by the script at t = {t:.3f} s: {view.stop_reason}"

    # record: :meth:`_Recorder.append`

    def control_tick(self, s: _RunState, step: int) -> None:
        """Control tick at ``step``: the events due fire, then the controller runs.

        Reads ``s.x``, ``s.v`` (and for the script's view ``s.modes``, ``s.u``, ``s.goal``,
        ``s.h``); writes ``s.u`` and ``s.modes``, and ``s.h``, ``s.goal``, ``s.goal_xy``,
        ``s.tolerance``, ``s.formation_tolerance`` when an event changes them. The world holds
        ``force = mass · s.u`` until the next tick.
        """
        t = step * self.dt
        if self.events is not None:
            self._fire_events(s, step, t)
        u, modes = self.controller(s.x, s.v, t)
        s.u, s.modes = u, modes
        self.apply_accelerations(u)

    def _fire_events(self, s: _RunState, step: int, t: float) -> None:
        """The events due at control tick ``t``, carried out in the world, the obstacles, the
        controller, the stall watch and ``s`` (``h``, ``goal``, the tolerances)."""
        events = self.events
        self.view._update(t, step, s.x, s.v, s.modes, s.u, s.goal, s.h)
        if not events.fire(t, self.view):
            return
        plan = events.plan
        if "formation" in plan.changed and plan.tables["formation"]["assign"] == "nearest":
            plan.offsets = plan.offsets[formation.assign(self._formation_points(s.x),
                                                         plan.offsets, fixed=self.leader)]
        if "obstacles" in plan.changed:
            self.scene.apply(plan, t)
        self.builtin.update(offsets=plan.offsets, goal=plan.goal, params=plan.control,
                            potential=plan.potential)
        if "goal" in plan.changed:
            self.stall.retarget(t)
        plan.changed.clear()
        s.h, s.goal = plan.offsets, plan.goal
        s.goal_xy = float(plan.goal[0]), float(plan.goal[1])
        s.tolerance = plan.tables["goal"]["tolerance"]
        s.formation_tolerance = plan.tables["goal"]["formation_tolerance"]

    def result(self, s: _RunState, steps: int, wall_time: float) -> Result:
        """The recorded arrays, the contact episodes and the metrics of the ended run."""
        arrays = self.rec.arrays()
        if self.scene.records:
            arrays["obstacle_radii"] = self.scene.radii
        result = finished_result(self.scenario, arrays, self.world.contacts.episodes,
                                 s.status, s.reason, s.time_to_goal, steps, wall_time, s.goal)
        if self.builtin.escape is not None:
            result.metrics["escape_episodes"] = self.builtin.escape.episodes
        if self.builtin.safety_record is not None:
            result.metrics.update(self.builtin.safety_record.metrics())
        return result


def finished_result(scenario: Scenario, arrays: dict, episodes: list, status: str,
                    reason: str, time_to_goal: float | None, steps: int, wall_time: float,
                    goal: np.ndarray) -> Result:
    """The Result of an ended run: its recorded ``arrays``, a snapshot of its contact
    ``episodes`` and the metrics (:func:`pmform.output.metrics.summarize`)."""
    # a snapshot: freeing the pymunk space later calls `separate` for the contacts still
    # open, which must not close them in a Result already returned
    result = Result(scenario=scenario, contacts=[dataclasses.replace(e) for e in episodes],
                    **arrays)
    result.metrics = metrics.summarize(result, status=status, reason=reason,
                                       time_to_goal=time_to_goal, steps=steps,
                                       wall_time=wall_time, goal=goal)
    return result


def simulate(scenario: Scenario, *, progress: bool = False) -> Result:
    """Run a scenario to the goal, the duration limit or divergence.

    Parameters
    ----------
    scenario : Scenario
        With or without a :class:`pmform.sim.script.Script` attached.
    progress : bool
        Show a progress bar (simulated seconds) on stderr.

    Returns
    -------
    Result
        ``metrics["status"]`` says how the run ended; a diverged run is never reported as
        finished or successful.
    """
    run = _Run(scenario)
    s = run.start()
    physics_step, after_physics, glide = run.stages()[0], run.advance(), run.glide()
    after_measure = run.after_measure()
    dt, n_steps = run.dt, run.n_steps
    bar = tqdm(total=round(n_steps * dt, 6), unit="s", disable=not progress, leave=False,
               bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} s simulated [{elapsed}<{remaining}]")
    started = time.perf_counter()
    step = shown = 0
    while step < n_steps:
        taken = None if glide is None else glide.take(s, step)
        if taken is None:
            step += 1
            physics_step(s, step)
            ended = after_physics(s, step)
        else:                                   # steps taken in one call, the last to finish
            step, summary = taken
            ended = (after_physics(s, step) if summary is None
                     else after_measure(s, step, summary))
        if progress and step - shown >= 100:
            bar.update(round((step - shown) * dt, 6))
            shown = step
        if ended:
            break
    wall_time = time.perf_counter() - started
    bar.close()
    return run.result(s, step, wall_time)
