"""``[[walls]]``: static segments with a half-thickness (capsules), whose potential is that
of their nearest centre-line point."""

from __future__ import annotations

from ...errors import ScenarioError
from ..keys import LENGTH_TEXT, MISSING, Key, positive_length, xy_point
from . import ObstacleShape, Wall

KEYS: dict[str, Key] = {
    "a": Key(MISSING, "[x, y], two numbers in [-1e6, 1e6]", xy_point, "one end of the wall (m)"),
    "b": Key(MISSING, "[x, y], two numbers in [-1e6, 1e6]", xy_point, "the other end (m)"),
    "radius": Key(0.25, LENGTH_TEXT, positive_length,
                  "half-thickness (m): the wall is every point this close to the segment"),
}


def pieces(table: dict, where: str, source: str) -> list[Wall]:
    """The one wall of a table; a wall of no length is refused."""
    if table["a"] == table["b"]:
        raise ScenarioError(source, f"{where}.b", table["b"],
                            f"a point other than {where}.a = {table['a']} (a wall needs a length)")
    return [Wall(tuple(table["a"]), tuple(table["b"]), table["radius"])]


SHAPE = ObstacleShape("walls", "static segments with a half-thickness (capsules)", KEYS, pieces)
