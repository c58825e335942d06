"""Corridor with unicycles: differential-drive robots, started facing away, take the corridor.

Demonstrates ``agents.model = "unicycle"``: the corridor scenario (``corridor.py``: walls, the
formation turning into a column to pass and back into the rectangle after) with robots of
radius 1 m, a wheelbase of 1.6 m and wheels of at most 4 m/s, driven through the point 0.5 m
ahead of their axle (eq. U1-U3 of ``pmform.core.unicycle``). They start facing away from the
target (headings within 0.25 rad of pi), so each first turns round; the formation law and
the wall potential see the points ahead as agents of radius 1.5 m, the disc that holds each
body.

Should show: goal reached in the rectangle (about t = 69 s) with no contact of any kind, more
than 2 m from the walls, no wheel above 4 m/s, and the robots turned round (every heading
within 30 degrees of the direction of travel at the end).
"""

from __future__ import annotations

from corridor import scenario as corridor

import pmform

HEADINGS = [3.0, -3.0, 2.9, -2.9]
"""Facing away from the target, none exactly (a robot facing exactly away would drive its
point ahead backwards, the unstable equilibrium of its heading)."""


def scenario() -> pmform.Scenario:
    return corridor().with_overrides({"agents.model": "unicycle",
                                      "agents.headings": HEADINGS})
