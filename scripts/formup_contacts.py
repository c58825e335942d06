"""Agent–agent contacts of 1000 agents forming a grid from a random box, method by method.

The scenario: 1000 agents of radius 0.5 m start at random in a 150 m box with 20 obstacles
of radius 2 m inside it and form a grid 3 m apart (a k-nearest graph, k = 4; blended mode;
the target 150 m beyond the box), for 8 s: the formation is far from formed. With the
slots taken by index (agent i slot i), agents cross one another's paths at up to 20 m/s;
with them assigned by distance (``formation.assign``, the default here) they do not cross.
Each method runs once; the table gives pymunk's
contact episodes by kind, the smallest agent–agent gap, the safety filter's infeasible
control periods and the wall time.

Usage::

    python scripts/formup_contacts.py                  # the quick methods (about a minute)
    python scripts/formup_contacts.py --team-qp        # and the team QP (about 20 minutes)
    python scripts/formup_contacts.py --agents 10000 --methods \
        "team avoidance off (the report's law)" "team avoidance, slots by index" \
        "team avoidance (default)"                   # ten times the team, same density
    python scripts/formup_contacts.py --picture docs/img/avoidance/formup_assignment.png
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np
from matplotlib.patches import Circle

import pmform


def formup(overrides: dict, n: int = 1000) -> pmform.Scenario:
    """The form-up scenario with ``overrides`` (dotted paths); ``n`` agents at the density
    of 1000 in the 150 m box (the box's side, the obstacles' region and the goal's distance
    grow as sqrt(n / 1000), the obstacles' count as n / 50)."""
    side = 150.0 * math.sqrt(n / 1000)
    rng = np.random.default_rng(3)
    centers = rng.uniform([side * 20 / 150] * 2, [side * 130 / 150] * 2, (n // 50, 2))
    return pmform.Scenario.from_dict({
        "simulation": {"duration": 8.0, "seed": 1},
        "agents": {"count": n, "radius": 0.5, "leader": 0, "box": [0, 0, side, side]},
        "graph": {"kind": "knn", "k": 4},
        "formation": {"shape": "grid", "spacing": 3.0},
        "control": {"mode": "blended"},
        "obstacles": [{"x": float(x), "y": float(y), "radius": 2.0} for x, y in centers],
        "goal": {"x": 2 * side, "y": side / 2},
    }).with_overrides(overrides)


INDEX = {"formation.assign": "index"}
"""Agent i takes slot i, the report's; the default assigns the slots by distance."""

METHODS = {
    "team avoidance off (the report's law)": {"control.team_avoidance": False},
    "slots assigned, no repulsion": {"control.team_avoidance": False,
                                     "formation.assign": "nearest"},
    "team avoidance, slots by index": INDEX,
    "team avoidance (default)": {},
    "+cbf, local, range 6 m (default)": {"control.safety": "cbf"},
    "+cbf, local, slots by index": {**INDEX, "control.safety": "cbf"},
    "+cbf, local, slots by index, range 20 m": {**INDEX, "control.safety": "cbf",
                                                "control.cbf_range": 20.0},
    "+cbf, local, slots by index, 20 m, a_max 20": {**INDEX, "control.safety": "cbf",
                                                    "control.cbf_range": 20.0,
                                                    "control.accel_limit": 20.0},
}
TEAM_QP = {
    "+cbf, team QP, slots by index, 6 m, a_max 20": {**INDEX, "control.safety": "cbf",
                                                     "control.cbf_solver": "clarabel",
                                                     "control.accel_limit": 20.0},
    "+cbf, team QP, slots by index, 20 m, a_max 20": {**INDEX, "control.safety": "cbf",
                                                      "control.cbf_solver": "clarabel",
                                                      "control.cbf_range": 20.0,
                                                      "control.accel_limit": 20.0},
}


def picture(path: Path, n: int) -> None:
    """The paths of the first 8 s with the slots by index and with the default (slots
    assigned), side by side, each contact episode's first touch marked."""
    from matplotlib.figure import Figure

    runs = {"slots by index (team avoidance on)": INDEX, "slots assigned (the default)": {}}
    figure = Figure(figsize=(11, 5.6), layout="constrained")
    axes = figure.subplots(1, 2, sharex=True, sharey=True)
    for ax, (title, overrides) in zip(axes, runs.items(), strict=True):
        sc = formup(overrides, n)
        result = pmform.simulate(sc)
        paths = result.positions[::5]
        ax.plot(paths[:, :, 0], paths[:, :, 1], lw=0.3, color="tab:blue", alpha=0.6)
        for (x, y), r in zip(sc.obstacle_centers, sc.obstacle_radii, strict=True):
            ax.add_patch(Circle((x, y), r, color="0.5"))
        touches = [c for c in result.contacts if c.kind == "agent-agent"]
        ax.plot([c.x for c in touches], [c.y for c in touches], "o", ms=2.5, color="tab:red",
                label=f"agent–agent contacts: {len(touches)}")
        ax.set_title(title)
        ax.set_aspect("equal")
        ax.legend(loc="upper left", fontsize=8)
    figure.suptitle(f"{n} agents forming a grid from a random box: paths over 8 s")
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=110)
    print(f"wrote {path}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--team-qp", action="store_true",
                        help="also the team QP (Clarabel), slow at this size")
    parser.add_argument("--agents", type=int, default=1000,
                        help="team size, at the density of 1000 in the 150 m box")
    parser.add_argument("--methods", nargs="+", choices=list(METHODS) + list(TEAM_QP),
                        help="only these methods (by their names in the table)")
    parser.add_argument("--picture", type=Path, metavar="PNG",
                        help="draw the paths by index and assigned to PNG instead")
    args = parser.parse_args()
    if args.picture:
        picture(args.picture, args.agents)
        return
    methods = {**METHODS, **(TEAM_QP if args.team_qp else {})}
    if args.methods:
        methods = {name: o for name, o in {**METHODS, **TEAM_QP}.items()
                   if name in args.methods}
    print(f"{'method':46} {'agent-agent':>11} {'obstacle':>8} {'min agent gap':>13} "
          f"{'infeasible':>10} {'wall':>8}")
    for name, overrides in methods.items():
        started = time.perf_counter()
        metrics = pmform.simulate(formup(overrides, args.agents)).metrics
        infeasible = metrics.get("safety_infeasible_periods")
        print(f"{name:46} {metrics['contacts_agent_agent']:>11} "
              f"{metrics['contacts_agent_obstacle']:>8} "
              f"{metrics['min_clearance_agents']:>12.3f}m "
              f"{'' if infeasible is None else infeasible:>10} "
              f"{time.perf_counter() - started:>7.1f}s", flush=True)


if __name__ == "__main__":
    main()
