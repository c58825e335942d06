"""Contact episodes: what pymunk's collisions are recorded as (see :mod:`pmform.sim.world`).

Plain data, importable without pymunk, so results, metrics, scripts and ``pmform.testing``
read contacts without loading the physics engine.
"""

from __future__ import annotations

from dataclasses import dataclass

AGENT_OBSTACLE = "agent-obstacle"
AGENT_AGENT = "agent-agent"
AGENT_WALL = "agent-wall"
CONTACT_KINDS = (AGENT_OBSTACLE, AGENT_AGENT, AGENT_WALL)


@dataclass
class ContactEpisode:
    """One uninterrupted contact between an agent and an obstacle or another agent.

    Attributes
    ----------
    kind : str
        ``"agent-obstacle"``, ``"agent-agent"`` or ``"agent-wall"``.
    a, b : int
        Agent index; obstacle index (agent-obstacle), wall index (agent-wall) or the other
        agent's index, with ``a < b`` (agent-agent).
    begin, end : float
        Simulation time of the step in which the shapes started and stopped touching; ``end``
        is ``nan`` when the run stopped during the contact.
    x, y : float
        First contact point (world coordinates, on the agent's surface).
    peak_impulse : float
        Largest ``|total_impulse|`` pymunk applied in one step of the episode (N·s).
    max_depth : float
        Deepest penetration seen during the episode (m, positive when overlapping).
    """

    kind: str
    a: int
    b: int
    begin: float
    end: float = float("nan")
    x: float = float("nan")
    y: float = float("nan")
    peak_impulse: float = 0.0
    max_depth: float = 0.0
