"""The modes an agent can be in, as recorded in ``Result.modes`` (one int8 per agent and
sample) and drawn in frames: the switching scheme of the report's §IV, plus custom laws."""

FORMATION = 0
"""Mode of a follower running the consensus law."""
AVOIDING = 1
"""Mode of an agent (follower or leader) inside the detection radius, running the planner."""
LEADER = 2
"""Mode of the leader cruising toward the target."""
CUSTOM = 3
"""Mode of an agent driven by a custom controller (see :mod:`pmform.sim.script`)."""
MODE_NAMES = ("formation", "avoiding", "leader", "custom")

__all__ = ["AVOIDING", "CUSTOM", "FORMATION", "LEADER", "MODE_NAMES"]
