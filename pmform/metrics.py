"""Per-step measurements (clearance, formation reference) and the summary metrics of a run.

The summary metrics (``Result.metrics``) are::

    status                  "goal_reached", "finished" (duration limit) or "diverged"
    reached_goal            bool
    time_to_goal            seconds, or None
    min_clearance           smallest surface-to-surface distance over the run (m); negative
                            means penetration. Geometric, checked after every physics step.
    min_clearance_obstacle  the same, agent-obstacle pairs only
    min_clearance_agents    the same, agent-agent pairs only
    final_formation_error   formation error (RMS, m; see formation.formation_error) at the end
    max_formation_error     its largest value over the run
    final_goal_distance     distance of the formation reference from the target at the end (m)
    contacts_agent_obstacle number of agent-obstacle contact episodes
    contacts_agent_agent    number of agent-agent contact episodes
    avoiding_fraction       share of agent-time spent in avoid mode
    steps, sim_time         physics steps taken and simulated seconds
    wall_time               seconds of computer time the loop took
    reason                  a sentence saying why the run stopped
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .control import AVOIDING
from .world import AGENT_AGENT, AGENT_OBSTACLE

_DENSE_PAIRS_UP_TO = 256


def obstacle_clearance(x: np.ndarray, radius: np.ndarray, centers: np.ndarray,
                       radii: np.ndarray) -> float:
    """Smallest agent-obstacle surface distance (m); ``inf`` without obstacles."""
    if len(radii) == 0:
        return np.inf
    d2 = (np.einsum("ij,ij->i", x, x)[:, None] - 2.0 * x @ centers.T
          + np.einsum("ij,ij->i", centers, centers)[None])
    return float((np.sqrt(np.maximum(d2, 0.0)) - radius[:, None] - radii[None]).min())


def agent_clearance(x: np.ndarray, radius: np.ndarray) -> float:
    """Smallest agent-agent surface distance (m); ``inf`` for a single agent.

    Exact for any radii: all pairs for small teams; for large ones, a k-d tree gives each
    agent's nearest centres, and any pair closer (surface to surface) than the best found is
    also among the pairs within that distance plus the largest diameter.
    """
    n = len(x)
    if n < 2:
        return np.inf
    if n <= _DENSE_PAIRS_UP_TO:
        i, j = np.triu_indices(n, 1)
        return float((np.linalg.norm(x[i] - x[j], axis=1) - radius[i] - radius[j]).min())
    tree = cKDTree(x)
    d, k = tree.query(x, k=2)
    best = float((d[:, 1] - radius - radius[k[:, 1]]).min())
    if radius.max() > radius.min():
        pairs = tree.query_pairs(best + 2.0 * radius.max(), output_type="ndarray")
        if len(pairs):
            i, j = pairs.T
            best = min(best, float((np.linalg.norm(x[i] - x[j], axis=1)
                                    - radius[i] - radius[j]).min()))
    return best


def formation_reference(x: np.ndarray, offsets: np.ndarray, leader) -> np.ndarray:
    """The point the formation is placed at: the leader's position, or without a leader the
    mean of ``x_i - h_i``. Works over a leading time axis."""
    if leader is not None:
        return x[..., leader, :] - offsets[leader]
    return (x - offsets).mean(axis=-2)


def summarize(result, *, status: str, reason: str, time_to_goal, steps: int,
              wall_time: float) -> dict:
    """The metrics dict of a finished run (see the module docstring)."""
    sc = result.scenario
    ref = formation_reference(result.positions[-1], sc.offsets, sc.leader)
    return {
        "status": status,
        "reason": reason,
        "reached_goal": status == "goal_reached",
        "time_to_goal": time_to_goal,
        "min_clearance": float(min(result.clearance_obstacle.min(),
                                   result.clearance_agents.min())),
        "min_clearance_obstacle": float(result.clearance_obstacle.min()),
        "min_clearance_agents": float(result.clearance_agents.min()),
        "final_formation_error": float(result.formation_error[-1]),
        "max_formation_error": float(result.formation_error.max()),
        "final_goal_distance": float(np.linalg.norm(ref - sc.goal)),
        "contacts_agent_obstacle": result.contact_count(AGENT_OBSTACLE),
        "contacts_agent_agent": result.contact_count(AGENT_AGENT),
        "avoiding_fraction": float((result.modes == AVOIDING).mean()),
        "steps": steps,
        "sim_time": float(result.t[-1]),
        "wall_time": wall_time,
    }
