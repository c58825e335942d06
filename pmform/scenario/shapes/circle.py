"""``[[obstacles]]``: circles of eq. 21, standing, or moving at a velocity or along timed
waypoints (kinematic bodies)."""

from __future__ import annotations

from ...errors import ScenarioError
from ..keys import (
    LENGTH_TEXT,
    MISSING,
    Key,
    finite_number,
    positive_length,
    timed_waypoints,
    xy_velocity,
)
from . import Circle, ObstacleShape

KEYS: dict[str, Key] = {
    "x": Key(MISSING, "a number in [-1e6, 1e6]", finite_number,
             "centre x (m) (at t = 0 if it moves)"),
    "y": Key(MISSING, "a number in [-1e6, 1e6]", finite_number,
             "centre y (m) (at t = 0 if it moves)"),
    "radius": Key(MISSING, LENGTH_TEXT, positive_length, "radius r (m), eq. 21"),
    "velocity": Key(None, "[vx, vy], two numbers in [-1e4, 1e4]", xy_velocity,
                    "moves on at this velocity from (x, y) (m/s); a kinematic body"),
    "path": Key(None, "a list of [t, x, y] with times > 0 strictly increasing", timed_waypoints,
                "moves in straight lines through these timed waypoints, then rests"),
}


def pieces(table: dict, where: str, source: str) -> list[Circle]:
    """The one circle of a table; a velocity and a path together are refused."""
    if table["velocity"] is not None and table["path"] is not None:
        raise ScenarioError(source, f"{where}.path", table["path"],
                            f"no path when {where}.velocity is given (one or the other)")
    return [Circle(table["x"], table["y"], table["radius"], table["velocity"], table["path"])]


SHAPE = ObstacleShape("obstacles", "circles, standing or moving (eq. 21)", KEYS, pieces)
