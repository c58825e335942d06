"""The simulation loop: one function, from a Scenario to a Result.

Per physics step ``dt``::

    every control period T:  script events that are due fire (they may change obstacles,
                             formation, target, gains); u = controller(x, v, t), then the
                             script's custom controllers; world holds force = mass * u (ZOH)
    moving obstacles:        their kinematic bodies get the velocity that keeps them on path
    world.step(dt)           pymunk integrates and reports contacts
    x, v = world.state()     then: clearance, divergence and goal checks, script hooks,
                             recording

The run stops when the goal is reached (the formation reference within ``goal.tolerance`` of
the target and the formation error below ``goal.formation_tolerance``), when the state stops
being finite or runs away (status ``diverged``), when the leader has come no closer to the
target for ``simulation.stall_time`` (status ``stalled``), when a hook calls
``view.stop(reason)`` (status ``stopped``), or at ``simulation.duration``.

Everything a scenario does not use costs nothing per step: without a script, moving
obstacles or walls the loop runs exactly the checks above.
"""

from __future__ import annotations

import math
import time

import numpy as np
from tqdm import tqdm

from ..core import formation
from ..output import metrics
from ..output.result import Result
from ..scenario import Scenario
from . import kernels
from .control import FormationController, neighbour_horizon, scenario_obstacles
from .events import OBSTACLE_ACTIONS, Plan, action_path
from .proximity import AgentClearance, ObstacleNeighbours, Obstacles
from .script import ScriptedControl, View
from .world import World


class _Recorder:
    """Preallocated arrays for the recorded samples; the obstacle positions and the wall
    clearance only when the scenario has something to put there."""

    def __init__(self, capacity: int, n: int, obstacles: int | None, walls: bool):
        self.t = np.empty(capacity)
        self.positions = np.empty((capacity, n, 2))
        self.velocities = np.empty((capacity, n, 2))
        self.modes = np.empty((capacity, n), dtype=np.int8)
        self.formation_error = np.empty(capacity)
        self.clearance_obstacle = np.empty(capacity)
        self.clearance_agents = np.empty(capacity)
        self.obstacle_positions = None if obstacles is None else np.empty((capacity, obstacles,
                                                                           2))
        self.clearance_walls = np.empty(capacity) if walls else None
        self.size = 0

    def next_rows(self) -> tuple[np.ndarray, np.ndarray]:
        """The position and velocity rows the next sample goes to, for the state to be read
        straight into them."""
        return self.positions[self.size], self.velocities[self.size]

    def append(self, t, x, v, modes, error, gap_obstacle, gap_agents) -> None:
        k = self.size
        self.t[k] = t
        if x.base is not self.positions:               # else read into its row already
            self.positions[k] = x
            self.velocities[k] = v
        self.modes[k] = modes
        self.formation_error[k] = error
        self.clearance_obstacle[k] = gap_obstacle
        self.clearance_agents[k] = gap_agents
        self.size += 1

    def arrays(self) -> dict:
        k = self.size
        optional = {name: getattr(self, name)[:k] for name in ("obstacle_positions",
                                                               "clearance_walls")
                    if getattr(self, name) is not None}
        return dict(t=self.t[:k], positions=self.positions[:k], velocities=self.velocities[:k],
                    modes=self.modes[:k], formation_error=self.formation_error[:k],
                    clearance_obstacle=self.clearance_obstacle[:k],
                    clearance_agents=self.clearance_agents[:k], **optional)


class _StallWatch:
    """Notices a leader that has stopped getting closer to the goal (a planner caught in a
    local minimum of the potential must give up, not run silently to the time limit)."""

    def __init__(self, patience: float, tolerance: float):
        self.patience, self.tolerance = patience, tolerance
        self.retarget(0.0)

    def retarget(self, t: float) -> None:
        """A new goal: progress is counted afresh from time ``t``."""
        self.best, self.since = math.inf, t

    def stuck(self, distance: float, t: float) -> bool:
        """Whether the leader, ``distance`` from the goal at time ``t``, has made no
        progress for longer than the patience."""
        if distance < self.tolerance or distance < self.best - 0.1 * self.tolerance:
            self.best, self.since = distance, t
        return self.patience > 0 and t - self.since > self.patience


class _Scene:
    """The obstacles during a run: keeps the pymunk world, the shared geometry the controller
    and clearance read (:class:`~pmform.sim.proximity.Obstacles`) and the recorded positions in
    step as obstacles move along their paths and events add, move or remove them.

    ``positions`` holds every obstacle the run can have (the scenario's, then those the
    script adds), nan while absent; it is recorded only when obstacles move or events change
    them (``records``).
    """

    def __init__(self, scenario: Scenario, world: World, obstacles: Obstacles):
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
        self.obstacles.move(where[self.present])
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

    def __init__(self, scenario: Scenario):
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


def _divergence(spread: float, runaway: float, t: float) -> str:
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
                 elasticity=sim["elasticity"], friction=sim["friction"], batch=sim["batch"])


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
    sim, goal_table = scenario.data["simulation"], scenario.data["goal"]
    dt, substeps, every = sim["dt"], scenario.substeps, sim["record_every"]
    n_steps = math.ceil(sim["duration"] / dt - 1e-9)
    world = build_world(scenario)
    obstacles = scenario_obstacles(scenario)
    horizon = sim["clearance_horizon"]
    # one list for the clearance and the controller's detection and planner
    obstacle_gaps = ObstacleNeighbours(obstacles, scenario.radius, max(horizon, neighbour_horizon(
        scenario.data["control"]["detection_radius"], scenario.potential, scenario.radius,
        obstacles)))
    builtin = FormationController.from_scenario(scenario, obstacles, obstacle_gaps)
    scene = _Scene(scenario, world, obstacles)
    moving, walls = scene.paths is not None, scenario.walls is not None
    script = scenario.script
    view = events = hooks = None
    controller = builtin
    if script is not None:
        view = View(scenario, obstacles, world.contacts.episodes)
        events = _Events(scenario) if script.events else None
        hooks = script.hooks or None
        if script.controllers:
            controller = ScriptedControl(builtin, script.controllers, view)
    h, goal, leader = scenario.offsets, scenario.goal, scenario.leader
    leader_row = -1 if leader is None else leader
    tolerance, formation_tolerance = goal_table["tolerance"], goal_table["formation_tolerance"]
    agent_gaps = AgentClearance(scenario.radius, horizon)
    rec = _Recorder(n_steps // every + 2, scenario.n_agents,
                    len(scene.radii) if scene.records else None, walls)
    stall = _StallWatch(sim["stall_time"], tolerance)
    runaway = min(sim["runaway_distance"], MEASURABLE)

    def tick(step: int, x, v, modes, u):
        """Events due at this control tick, then the controller: the new (u, modes)."""
        nonlocal h, goal, tolerance, formation_tolerance
        t = step * dt
        if events is not None:
            view._update(t, step, x, v, modes, u, goal, h)
            if events.fire(t, view):
                plan = events.plan
                if "obstacles" in plan.changed:
                    scene.apply(plan, t)
                builtin.update(offsets=plan.offsets, goal=plan.goal, params=plan.control,
                               potential=plan.potential)
                if "goal" in plan.changed:
                    stall.retarget(t)
                plan.changed.clear()
                h, goal = plan.offsets, plan.goal
                tolerance = plan.tables["goal"]["tolerance"]
                formation_tolerance = plan.tables["goal"]["formation_tolerance"]
        return controller(x, v, t)

    def record(t, x, v, modes, error, gap_obstacle, gap_agents, gap_walls):
        """One sample; obstacle and wall clearances capped at the horizon, which the shared
        list may exceed."""
        rec.append(t, x, v, modes, error, min(gap_obstacle, horizon), gap_agents)
        if scene.records:
            rec.obstacle_positions[rec.size - 1] = scene.positions
        if walls:
            rec.clearance_walls[rec.size - 1] = min(gap_walls, horizon)

    x, v = world.state()
    u, modes = tick(0, x, v, np.zeros(scenario.n_agents, dtype=np.int8), np.zeros_like(x))
    record(0.0, x, v, modes, formation.formation_error(x, h, leader), obstacle_gaps.min_gap(x),
           agent_gaps.min_gap(x), obstacle_gaps.min_wall_gap(x) if walls else None)
    gap_obstacle = gap_agents = gap_walls = np.inf
    status, reason, time_to_goal = "finished", "reached simulation.duration", None
    bar = tqdm(total=round(n_steps * dt, 6), unit="s", disable=not progress, leave=False,
               bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} s simulated [{elapsed}<{remaining}]")
    started = time.perf_counter()
    step = 0
    while step < n_steps:
        if step % substeps == 0:
            if step > 0:
                u, modes = tick(step, x, v, modes, u)
            world.apply_accelerations(u)
        if moving:
            scene.before_step(step, dt)
        world.step(dt)
        step += 1
        t = step * dt
        x, v = world.state(*rec.next_rows()) if step % every == 0 else world.state()
        if moving:
            scene.after_step()
        error, ref_x, ref_y, spread, leader_distance = kernels.formation_summary(x, h, leader_row,
                                                                                 goal)
        if not spread <= runaway:            # spread is nan when not finite; checked first
            status, reason = "diverged", _divergence(spread, sim["runaway_distance"], t)
        else:
            gap_obstacle = min(gap_obstacle, obstacle_gaps.min_gap(x))
            gap_agents = min(gap_agents, agent_gaps.min_gap(x))
            if walls:
                gap_walls = min(gap_walls, obstacle_gaps.min_wall_gap(x))
            if error < formation_tolerance and math.hypot(ref_x - goal[0],
                                                          ref_y - goal[1]) < tolerance:
                status, time_to_goal = "goal_reached", t
                reason = f"goal reached in formation at t = {t:.3f} s"
            elif leader is not None and step % substeps == 0 and stall.stuck(leader_distance, t):
                status = "stalled"
                reason = (f"the leader came no closer to the goal for simulation.stall_time = "
                          f"{sim['stall_time']} s (a local minimum of the potential?) at "
                          f"t = {t:.3f} s")
        if hooks is not None:
            view._update(t, step, x, v, modes, u, goal, h)
            for hook in hooks:
                hook(view)
        if view is not None and view.stop_reason is not None and status == "finished":
            status = "stopped"
            reason = f"stopped by the script at t = {t:.3f} s: {view.stop_reason}"
        stopping = status != "finished" or step == n_steps
        if step % every == 0 or stopping:
            record(t, x, v, modes, error, gap_obstacle, gap_agents, gap_walls)
            gap_obstacle = gap_agents = gap_walls = np.inf
        if progress and step % 100 == 0:
            bar.update(round(100 * dt, 6))
        if status != "finished":
            break
    wall_time = time.perf_counter() - started
    bar.close()

    arrays = rec.arrays()
    if scene.records:
        arrays["obstacle_radii"] = scene.radii
    result = Result(scenario=scenario, contacts=world.contacts.episodes, **arrays)
    result.metrics = metrics.summarize(result, status=status, reason=reason,
                                       time_to_goal=time_to_goal, steps=step,
                                       wall_time=wall_time, goal=goal)
    return result
