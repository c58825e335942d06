"""An obstacle shape in one file: ``[[boxes]]``, a rectangle outlined by four walls.

A table gives the centre, the width and height, a rotation (degrees, counter-clockwise) and
the walls' half-thickness; it stands for the four walls along the rectangle's edges, which
pmform then treats as any ``[[walls]]``: pymunk segments (contacts AGENT–WALL), capsules for
the potential, the planner, the filter and the clearance, drawn in every frame. Importing
this module registers it.
"""

import math

from pmform.scenario.keys import LENGTH_TEXT, MISSING, Key, finite_number, positive_length
from pmform.scenario.shapes import ObstacleShape, Wall, register

KEYS = {
    "x": Key(MISSING, "a number in [-1e6, 1e6]", finite_number, "centre x (m)"),
    "y": Key(MISSING, "a number in [-1e6, 1e6]", finite_number, "centre y (m)"),
    "width": Key(MISSING, LENGTH_TEXT, positive_length, "side along x before rotation (m)"),
    "height": Key(MISSING, LENGTH_TEXT, positive_length, "side along y before rotation (m)"),
    "rotation": Key(0.0, "a number in [-1e6, 1e6]", finite_number,
                    "counter-clockwise rotation about the centre (degrees)"),
    "radius": Key(0.25, LENGTH_TEXT, positive_length, "half-thickness of the walls (m)"),
}


def pieces(table, where, source):
    """The four walls from corner to corner, counter-clockwise."""
    c, s = math.cos(math.radians(table["rotation"])), math.sin(math.radians(table["rotation"]))
    w, h = table["width"] / 2, table["height"] / 2
    corners = [(table["x"] + c * dx - s * dy, table["y"] + s * dx + c * dy)
               for dx, dy in ((-w, -h), (w, -h), (w, h), (-w, h))]
    return [Wall(corners[k], corners[(k + 1) % 4], table["radius"]) for k in range(4)]


SHAPE = register(ObstacleShape("boxes", "rectangles outlined by four walls", KEYS, pieces),
                 replace=True)
