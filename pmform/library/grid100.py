"""Grid of 100: a 10 x 10 grid formation crosses a field of ten obstacles and re-forms.

Demonstrates the arrays-first core at a size where per-agent Python would be slow: 100
agents on a sparse k-nearest-neighbour graph (k = 8, built at the start positions), the
leader (agent 49, front row, middle) and the grid formation 6 m apart (§III.A), ten
obstacles of radius 1.5-2.7 m between x = 80 and 140. Agents within 3 m of an obstacle leave
the formation and plan around it (eq. 19), toward their slot; the others keep the consensus
law (eq. 6, 14).

Should show: the grid stretches into a stream through the field (the formation error peaks
at about 38 m around t = 80 s, as agents queue round the obstacles and the far corners lag
the leader), then re-forms at the target: goal reached in formation at about t = 145 s
(143 s with ``control.team_avoidance = false``, the report's law), with no contact of any
kind (more than 2 m from the obstacles). The simulation of the 14 500 steps takes a few
seconds.
"""

import pmform
from pmform import formation

SIDE, SPACING, LEADER = 10, 6.0, 49
OBSTACLES = [(85.1, -3.7, 2.7), (114.9, -16.5, 2.1), (86.8, 10.2, 2.3), (105.8, 27.8, 2.6),
             (137.4, 0.6, 2.5), (121.8, 1.3, 1.5), (133.5, 27.7, 2.2), (126.4, -22.3, 2.6),
             (97.9, 41.8, 2.6), (121.0, 48.8, 2.1)]


def scenario() -> pmform.Scenario:
    n = SIDE * SIDE
    start = formation.offsets("grid", n, spacing=SPACING, leader=LEADER) + [30.0, 18.0]
    return pmform.Scenario.from_dict({
        "simulation": {"duration": 200.0},
        "agents": {"count": n, "leader": LEADER, "radius": 0.5, "positions": start.tolist()},
        "graph": {"kind": "knn", "k": 8},
        "formation": {"shape": "grid", "spacing": SPACING},
        "control": {"detection_radius": 3.0},
        "obstacles": [{"x": x, "y": y, "radius": r} for x, y, r in OBSTACLES],
        "goal": {"x": 200.0, "y": 18.0},
    })
