"""Goal near an obstacle: the Gaussian potential reaches it, the classical one cannot.

Demonstrates the report's argument for the Gaussian potential (eq. 21) over the classical
repulsion (eq. 9) (its Fig. 1: "goal non-reachable with obstacle nearby"). A leader (agent 0)
and two followers in a wedge head for (100, 100); an obstacle of radius 3 m sits just east of
the target, its surface 2 m from it, so near the end every agent runs the planner of eq. 19
on attraction plus repulsion. The classical repulsion (eta = 50, rho_0 = 8 m) still pushes
hard 2 m from the surface, so the minimum of the total potential lies away from the target;
the Gaussian with sigma = 1.5 m has decayed to nothing there. (With the report's sigma = 4 m
the Gaussian also reaches this far: what makes the difference is a width chosen below the
gap.)

Should show: as written (Gaussian), goal reached in formation at about t = 70 s with no
contact. With ``--set potential.kind=classical`` the leader settles about 2 m short of the
target and the run ends "stalled" (the report's failure): goal not reached, no contact.
"""

import pmform


def scenario() -> pmform.Scenario:
    return pmform.Scenario.from_dict({
        "simulation": {"duration": 150.0, "stall_time": 20.0},
        "agents": {"count": 3, "leader": 0, "positions": [[10.0, 10.0], [6.0, 10.0], [10.0, 6.0]]},
        "graph": {"kind": "complete"},
        "formation": {"shape": "wedge", "spacing": 4.0, "rotation": 45.0},
        "potential": {"kind": "gaussian", "w2": 100.0, "sigma": 1.5, "eta": 50.0, "rho0": 8.0},
        "obstacles": [{"x": 106.0, "y": 100.0, "radius": 3.0}],
        "goal": {"x": 100.0, "y": 100.0},
    })
