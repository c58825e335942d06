"""Corridor: a team too wide for a gap between walls turns into a column to pass, then re-forms.

Demonstrates walls (static segments that count agent-wall contacts and push agents away with
the Gaussian potential of eq. 21 measured from their nearest point) and formation-change
events. The report's four agents (agent 3 the leader, the report's graph) travel in a 6 x 10 m
rectangle, across the direction of travel, toward (120, 0). A barrier at x = 50 leaves one
opening: an 8 m corridor (walls at y = +-4, 0.25 m thick) 30 m long. When the leader is 25 m
from the entrance an event makes the formation a column behind it (explicit offsets, in an
order whose slots the followers reach without crossing); once every agent is out of the
corridor a second event restores the rectangle. The Gaussian width is 1.5 m so the corridor
itself is not a potential barrier (with the report's 4 m the two walls' potentials add up to
a hump at the entrance and the leader stalls in front of it).

Should show: goal reached in the rectangle (about t = 66 s) with no contact of any kind and
more than 2 m from the walls. Without the formation change (``scenario().with_script(None)``)
the rectangle does not fit: the two followers whose slots lie beside the opening are held
behind the barrier, and with ``control.escape = "none"`` they stay there, so the goal is not
reached; with the escape (the default) they follow the barrier round and the goal is
reached later (about t = 92 s).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import pmform
from pmform.sim.events import Event, SetFormation
from pmform.sim.script import Script

if TYPE_CHECKING:
    from pmform.sim.script import View

ENTRANCE, EXIT, HALF_WIDTH = 50.0, 80.0, 4.0
RECTANGLE = {"shape": "rectangle", "size": [6.0, 10.0], "rotation": 180.0}
COLUMN = {"shape": "offsets", "offsets": [[-8.0, 0.0], [-12.0, 0.0], [-4.0, 0.0], [0.0, 0.0]]}
LEADER = 3


def leader_near_entrance(view: View) -> bool:
    return view.positions[LEADER, 0] > ENTRANCE - 25.0


def everyone_out(view: View) -> bool:
    return view.positions[:, 0].min() > EXIT + 2.0


def scenario() -> pmform.Scenario:
    walls = [{"a": [ENTRANCE, side * HALF_WIDTH], "b": [EXIT, side * HALF_WIDTH]}
             for side in (1, -1)]
    walls += [{"a": [ENTRANCE, side * HALF_WIDTH], "b": [ENTRANCE, side * 40.0]}
              for side in (1, -1)]
    return pmform.Scenario.from_dict({
        "simulation": {"duration": 150.0},
        "agents": {"count": 4, "leader": LEADER,
                   "positions": [[0.0, 10.0], [-6.0, 10.0], [-6.0, 0.0], [0.0, 0.0]]},
        "graph": {"kind": "paper"},
        "formation": RECTANGLE,
        "control": {"detection_radius": 5.0},
        "potential": {"sigma": 1.5},
        "walls": walls,
        "goal": {"x": 120.0, "y": 0.0},
    }, script=Script(events=[
        Event(when=leader_near_entrance, do=SetFormation(**COLUMN)),
        Event(when=everyone_out, do=SetFormation(**RECTANGLE)),
    ]))
