"""Benchmark of unicycle robots against point masses, as ratios inside one run (these machines
are noisy).

For N agents (the loop scenario of ``scripts/bench.py``: a random box start, a grid
formation, a k-nearest graph, N/10 obstacles, control every physics step, 1000 steps), the
same scenario with point masses and with unicycles (:data:`CASES`), interleaved, median
seconds per step of

    (a) pmform.simulate, everything included;
    (b) the bare physics: the World replaying the accelerations (a) applied, with the state
        read after every step (for point masses a batch force write, ``space.step`` and a
        batch read; for unicycles the same with the read and drive passes, forces and
        torques, and a velocity write after contacts);
    (d) unicycles with, on top of (b), the sideways velocity taken out by a per-body Python
        loop after each step (``body.velocity = (v·e) e``): what enforcing the constraint
        body by body from Python would cost;

and the ratios unicycle / point mass for (a) and (b), and d / b. First, from a recorded
unicycle run of the paper case, the sideways slip: the sideways speed the wheels' lateral
force takes out at each step, ``|v sin(ω dt)|`` (median and largest), and the sideways speed
left, from the recorded positions (the displacement over each step across the heading it
had).

Usage::

    python scripts/bench_unicycle.py                      # N = 100, 1000; 5 repeats
    python scripts/bench_unicycle.py --sizes 1000 --repeats 7
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

import pmform
from pmform.scenario import LIBRARY
from pmform.sim.loop import build_world

sys.path.insert(0, str(Path(__file__).parent))
from bench import (  # shared with the loop's benchmark
    STEPS,
    grid_scenario,
    recorded_accelerations,
    time_bare_physics,
)

ROBOTS = "unicycles"
CASES = {"point masses": {},
         ROBOTS: {"agents.model": "unicycle"},
         "unicycles l=R/2, b=1.6R": {"agents.model": "unicycle", "agents.lookahead": 0.25,
                                     "agents.wheelbase": 0.8}}
"""The agents compared: point masses; unicycles with the default geometry (lookahead 0.5 m,
wheelbase 1.6 m, sized for agents of radius 1 m, here twice the agents' radius of 0.5 m, so
the controller's discs of radius R + l are twice the bodies'); and unicycles scaled to the
agents' radius R = 0.5 m."""


def scenario(n: int, overrides: dict) -> pmform.Scenario:
    return grid_scenario(n).with_overrides(overrides)


def time_pmform(sc: pmform.Scenario) -> float:
    """(a) seconds per step of ``pmform.simulate``."""
    res = pmform.simulate(sc)
    return res.metrics["wall_time"] / res.metrics["steps"]


def time_per_body_slip(sc: pmform.Scenario, accelerations: list[np.ndarray]) -> float:
    """(d) seconds per step of (b) for unicycles with the sideways velocity also taken out
    one body at a time in Python after every step (the batch write does it already, so the
    trajectory is the same; this measures what the per-body alternative costs)."""
    world, dt = build_world(sc), sc.data["simulation"]["dt"]
    bodies = world.bodies
    started = time.perf_counter()
    for u in accelerations:
        world.apply_accelerations(u)
        world.step(dt)
        for body in bodies:
            e = body.rotation_vector
            body.velocity = e * body.velocity.dot(e)
        world.state()
    return (time.perf_counter() - started) / len(accelerations)


def bench_cost(sizes: list[int], repeats: int) -> None:
    print(f"cost per step: median over {repeats} interleaved runs of {STEPS} steps; ratios to "
          "the point masses'")
    print(f"{'N':>6} {'agents':<22} {'(a) simulate':>13} {'ratio':>6} {'(b) bare':>10} "
          f"{'ratio':>6} {'(d) per-body':>13} {'d/b':>6}")
    for n in sizes:
        cases = {name: scenario(n, overrides) for name, overrides in CASES.items()}
        replays = {name: recorded_accelerations(sc) for name, sc in cases.items()}
        a = {name: [] for name in CASES}
        b = {name: [] for name in CASES}
        d = []
        for _ in range(repeats):            # interleaved, so drifts in load hit every case
            for name, sc in cases.items():
                a[name].append(time_pmform(sc))
                b[name].append(time_bare_physics(sc, replays[name], read_state=True))
            d.append(time_per_body_slip(cases[ROBOTS], replays[ROBOTS]))
        ma = {name: statistics.median(a[name]) for name in CASES}
        mb = {name: statistics.median(b[name]) for name in CASES}
        md = statistics.median(d)
        points = next(iter(CASES))
        for name in CASES:
            per_body = (f"{md * 1e3:>11.3f}ms {md / mb[name]:>6.2f}" if name == ROBOTS
                        else f"{'':>13} {'':>6}")
            print(f"{n:>6} {name:<22} {ma[name] * 1e3:>11.3f}ms {ma[name] / ma[points]:>6.2f} "
                  f"{mb[name] * 1e3:>8.3f}ms {mb[name] / mb[points]:>6.2f} {per_body}",
                  flush=True)


def bench_slip() -> None:
    sc = pmform.load_scenario(LIBRARY / "paper_unicycle.toml").with_overrides(
        {"simulation.record_every": 1})
    res = pmform.simulate(sc)
    dt = sc.data["simulation"]["dt"]
    wheelbase = sc.unicycle.wheelbase
    right, left = res.wheel_speeds[..., 0], res.wheel_speeds[..., 1]
    speed, turn = (right + left) / 2, (right - left) / wheelbase
    removed = np.abs(speed * np.sin(turn * dt))[:-1]
    step = np.diff(res.positions, axis=0)
    theta = res.headings[:-1]
    left_over = np.abs(-step[..., 0] * np.sin(theta) + step[..., 1] * np.cos(theta)) / dt
    print(f"sideways slip, paper_unicycle.toml ({res.metrics['status']}, "
          f"{len(res.t) - 1} steps of {sc.n_agents} robots):")
    print(f"  taken out by the lateral force per step: median {np.median(removed):.3g} m/s, "
          f"largest {removed.max():.3g} m/s")
    print(f"  left (recorded positions):               largest {left_over.max():.3g} m/s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[100, 1000])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    bench_slip()
    bench_cost(args.sizes, args.repeats)


if __name__ == "__main__":
    main()
