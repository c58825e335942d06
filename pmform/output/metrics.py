"""Per-step measurements (clearance, formation reference) and the summary metrics of a run.

The summary metrics (``Result.metrics``) are::

    status                  "goal_reached", "finished" (duration limit), "stalled" (the
                            leader stopped getting closer to the target), "diverged" or
                            "stopped" (by a script hook, see pmform.script)
    reached_goal            bool
    time_to_goal            seconds, or None
    min_clearance           smallest surface-to-surface distance over the run (m); negative
                            means penetration. Geometric, checked after every physics step;
                            exact below simulation.clearance_horizon, which it never exceeds.
    min_clearance_obstacle  the same, agent-obstacle pairs only
    min_clearance_agents    the same, agent-agent pairs only
    min_clearance_walls     the same, agent-wall pairs only (None without walls)
    final_formation_error   formation error (RMS, m; see formation.formation_error) at the end
    max_formation_error     its largest value over the run
    final_goal_distance     distance of the formation reference from the target at the end (m;
                            of unicycle robots' points ahead, as the formation error)
    contacts_agent_obstacle number of agent-obstacle contact episodes
    contacts_agent_agent    number of agent-agent contact episodes
    contacts_agent_wall     number of agent-wall contact episodes
    avoiding_fraction       share of agent-time spent in avoid mode
    steps, sim_time         physics steps taken and simulated seconds
    wall_time               seconds of computer time the loop took
    reason                  a sentence saying why the run stopped
    script                  the file the scenario's script came from (None without one)
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..core.contacts import AGENT_AGENT, AGENT_OBSTACLE, AGENT_WALL
from ..core.formation import reference
from ..core.modes import AVOIDING
from ..core.unicycle import points_ahead

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from .result import Result


def summarize(result: Result, *, status: str, reason: str, time_to_goal: float | None,
              steps: int, wall_time: float, goal: ArrayLike | None = None) -> dict:
    """The metrics dict of a finished run (see the module docstring); ``goal`` is the target
    at the end of the run when a script event moved it (default: the scenario's)."""
    sc = result.scenario
    last = result.positions[-1]
    if result.headings is not None:          # unicycles: the points the controller steers
        last = points_ahead(last, result.headings[-1], sc.unicycle.lookahead)
    ref = reference(last, sc.offsets, sc.leader)
    walls = result.clearance_walls
    gaps = [result.clearance_obstacle.min(), result.clearance_agents.min()]
    return {
        "status": status,
        "reason": reason,
        "reached_goal": status == "goal_reached",
        "time_to_goal": time_to_goal,
        "min_clearance": float(min(gaps + ([] if walls is None else [walls.min()]))),
        "min_clearance_obstacle": float(result.clearance_obstacle.min()),
        "min_clearance_agents": float(result.clearance_agents.min()),
        "min_clearance_walls": None if walls is None else float(walls.min()),
        "final_formation_error": float(result.formation_error[-1]),
        "max_formation_error": float(result.formation_error.max()),
        "final_goal_distance": float(np.linalg.norm(ref - (sc.goal if goal is None
                                                           else goal))),
        "contacts_agent_obstacle": result.contact_count(AGENT_OBSTACLE),
        "contacts_agent_agent": result.contact_count(AGENT_AGENT),
        "contacts_agent_wall": result.contact_count(AGENT_WALL),
        "avoiding_fraction": float((result.modes == AVOIDING).mean()),
        "steps": steps,
        "sim_time": float(result.t[-1]),
        "wall_time": wall_time,
        "script": None if sc.script is None else sc.source,
    }
