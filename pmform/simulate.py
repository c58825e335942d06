"""The simulation loop: one function, from a Scenario to a Result.

Per physics step ``dt``::

    every control period T:  u = controller(x, v, t); world holds force = mass * u (ZOH)
    world.step(dt)           pymunk integrates and reports contacts
    x, v = world.state()     then: clearance, divergence and goal checks, recording

The run stops when the goal is reached (the formation reference within ``goal.tolerance`` of
the target and the formation error below ``goal.formation_tolerance``), when the state stops
being finite or runs away (status ``diverged``), when the leader has come no closer to the
target for ``simulation.stall_time`` (status ``stalled``), or at ``simulation.duration``.
"""

from __future__ import annotations

import math
import time

import numpy as np
from tqdm import tqdm

from . import formation, metrics
from .control import FormationController
from .proximity import AgentNeighbours, ObstacleNeighbours
from .result import Result
from .scenario import Scenario
from .world import World


class _Recorder:
    """Preallocated arrays for the recorded samples."""

    def __init__(self, capacity: int, n: int):
        self.t = np.empty(capacity)
        self.positions = np.empty((capacity, n, 2))
        self.velocities = np.empty((capacity, n, 2))
        self.modes = np.empty((capacity, n), dtype=np.int8)
        self.formation_error = np.empty(capacity)
        self.clearance_obstacle = np.empty(capacity)
        self.clearance_agents = np.empty(capacity)
        self.size = 0

    def append(self, t, x, v, modes, error, gap_obstacle, gap_agents) -> None:
        k = self.size
        self.t[k] = t
        self.positions[k] = x
        self.velocities[k] = v
        self.modes[k] = modes
        self.formation_error[k] = error
        self.clearance_obstacle[k] = gap_obstacle
        self.clearance_agents[k] = gap_agents
        self.size += 1

    def arrays(self) -> dict:
        k = self.size
        return dict(t=self.t[:k], positions=self.positions[:k], velocities=self.velocities[:k],
                    modes=self.modes[:k], formation_error=self.formation_error[:k],
                    clearance_obstacle=self.clearance_obstacle[:k],
                    clearance_agents=self.clearance_agents[:k])


class _StallWatch:
    """Notices a leader that has stopped getting closer to the goal (a planner caught in a
    local minimum of the potential must give up, not run silently to the time limit)."""

    def __init__(self, goal: np.ndarray, patience: float, tolerance: float):
        self.goal, self.patience, self.tolerance = goal, patience, tolerance
        self.best, self.since = math.inf, 0.0

    def stuck(self, position: np.ndarray, t: float) -> bool:
        distance = math.dist(position, self.goal)
        if distance < self.tolerance or distance < self.best - 0.1 * self.tolerance:
            self.best, self.since = distance, t
        return self.patience > 0 and t - self.since > self.patience


def build_world(scenario: Scenario) -> World:
    """The pymunk world a scenario describes (agents at their start, static obstacles)."""
    sim = scenario.data["simulation"]
    return World(scenario.positions, scenario.velocities, radius=scenario.radius,
                 mass=scenario.mass, obstacle_centers=scenario.obstacle_centers,
                 obstacle_radii=scenario.obstacle_radii, elasticity=sim["elasticity"],
                 friction=sim["friction"], batch=sim["batch"])


def simulate(scenario: Scenario, *, progress: bool = False) -> Result:
    """Run a scenario to the goal, the duration limit or divergence.

    Parameters
    ----------
    scenario : Scenario
    progress : bool
        Show a progress bar (simulated seconds) on stderr.

    Returns
    -------
    Result
        ``metrics["status"]`` says how the run ended; a diverged run is never reported as
        finished or successful.
    """
    sim, goal = scenario.data["simulation"], scenario.data["goal"]
    dt, substeps, every = sim["dt"], scenario.substeps, sim["record_every"]
    n_steps = math.ceil(sim["duration"] / dt - 1e-9)
    world = build_world(scenario)
    controller = FormationController.from_scenario(scenario)
    h, leader = scenario.offsets, scenario.leader
    horizon = sim["clearance_horizon"]
    obstacle_gaps = ObstacleNeighbours(scenario.obstacle_centers, scenario.obstacle_radii,
                                       scenario.radius, horizon)
    agent_gaps = AgentNeighbours(scenario.radius, horizon)
    rec = _Recorder(n_steps // every + 2, scenario.n_agents)

    x, v = world.state()
    u, modes = controller(x, v, 0.0)
    rec.append(0.0, x, v, modes, formation.formation_error(x, h, leader),
               obstacle_gaps.min_gap(x), agent_gaps.min_gap(x))
    gap_obstacle, gap_agents = np.inf, np.inf
    stall = _StallWatch(scenario.goal, sim["stall_time"], goal["tolerance"])
    status, reason, time_to_goal = "finished", "reached simulation.duration", None
    bar = tqdm(total=round(n_steps * dt, 6), unit="s", disable=not progress, leave=False,
               bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} s simulated [{elapsed}<{remaining}]")
    started = time.perf_counter()
    step = 0
    while step < n_steps:
        if step % substeps == 0:
            if step > 0:
                u, modes = controller(x, v, step * dt)
            world.apply_accelerations(u)
        world.step(dt)
        step += 1
        t = step * dt
        x, v = world.state()
        gap_obstacle = min(gap_obstacle, obstacle_gaps.min_gap(x))
        gap_agents = min(gap_agents, agent_gaps.min_gap(x))
        error = formation.formation_error(x, h, leader)

        spread = float(np.abs(x - scenario.goal).max())    # nan or inf when not finite
        if not spread <= sim["runaway_distance"]:
            status = "diverged"
            reason = (f"an agent ran more than simulation.runaway_distance = "
                      f"{sim['runaway_distance']} m from the goal at t = {t:.3f} s"
                      if math.isfinite(spread) else f"non-finite state at t = {t:.3f} s")
        elif error < goal["formation_tolerance"] and np.linalg.norm(
                formation.reference(x, h, leader) - scenario.goal) < goal["tolerance"]:
            status, time_to_goal = "goal_reached", t
            reason = f"goal reached in formation at t = {t:.3f} s"
        elif leader is not None and step % substeps == 0 and stall.stuck(x[leader], t):
            status = "stalled"
            reason = (f"the leader came no closer to the goal for simulation.stall_time = "
                      f"{sim['stall_time']} s (a local minimum of the potential?) at "
                      f"t = {t:.3f} s")
        stopping = status != "finished" or step == n_steps
        if step % every == 0 or stopping:
            rec.append(t, x, v, modes, error, gap_obstacle, gap_agents)
            gap_obstacle, gap_agents = np.inf, np.inf
        if progress and step % 100 == 0:
            bar.update(round(100 * dt, 6))
        if status != "finished":
            break
    wall_time = time.perf_counter() - started
    bar.close()

    result = Result(scenario=scenario, contacts=world.contacts.episodes, **rec.arrays())
    result.metrics = metrics.summarize(result, status=status, reason=reason,
                                       time_to_goal=time_to_goal, steps=step,
                                       wall_time=wall_time)
    return result
