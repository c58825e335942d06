"""Crossing: an obstacle moving across the team's path, avoided on the fly.

Demonstrates moving obstacles: a circle of radius 4 m on a kinematic pymunk body, moving at
1.5 m/s from (75, 15) toward the north-west, straight across the report's line from (0, 0)
to the target (100, 100). It still makes the Gaussian potential of eq. 21 where it is, the
detection of §IV sees it where it is, and pymunk counts contacts with it. The team is the
report's (four agents, agent 3 the leader, rectangular formation) without the standing
obstacle.

Should show: the agents it approaches switch to avoidance while it passes, and the goal is
reached in formation (about t = 71 s) with no contact and more than 2 m of clearance. With
avoidance off (``--set control.detection_radius=0``) the obstacle runs into the team: dozens
of agent-obstacle contact episodes.
"""

import math
from pathlib import Path

import pmform

SPEED = 1.5
HEADING = math.radians(135.0)


def scenario() -> pmform.Scenario:
    paper = pmform.load_scenario(Path(__file__).with_name("paper.toml"))
    raw = dict(paper.data)
    raw["obstacles"] = [{"x": 75.0, "y": 15.0, "radius": 4.0,
                         "velocity": [SPEED * math.cos(HEADING), SPEED * math.sin(HEADING)]}]
    return pmform.Scenario.from_dict(raw)
