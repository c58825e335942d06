"""Benchmark of unicycle robots against point masses, as ratios inside one run (these machines
are noisy).

For N agents (the loop scenario of ``scripts/bench.py``: a random box start, a grid
formation, a k-nearest graph, N/10 obstacles, control every physics step, 1000 steps), the
same scenario with ``agents.model = "double-integrator"`` and ``"unicycle"``, interleaved,
median seconds per step of

    (a) pmform.simulate, everything included;
    (b) the bare physics: the World replaying the accelerations (a) applied, with the state
        read after every step (for point masses a batch force write, ``space.step`` and a
        batch read; for unicycles the same with the read and drive passes, forces and
        torques, and a velocity write after contacts);
    (d) unicycles with, on top of (b), the sideways velocity taken out by a per-body Python
        loop after each step (``body.velocity = (v·e) e``): what enforcing the constraint
        body by body from Python would cost;

and the ratios unicycle / point mass for (a) and (b), and d / b. Then, from a recorded
unicycle run of the paper case, the sideways slip: the sideways speed the no-slip impulse
removes at each step, ``|v sin(ω dt)|`` (median and largest), and the sideways speed left,
from the recorded positions (the displacement over each step across the heading it had).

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
from pmform.sim.control import FormationController
from pmform.sim.loop import build_world
from pmform.sim.unicycle import ControlPoints

sys.path.insert(0, str(Path(__file__).parent))
from bench import STEPS, grid_scenario  # the loop benchmark's scenario

MODELS = ("double-integrator", "unicycle")


def scenario(n: int, model: str) -> pmform.Scenario:
    return grid_scenario(n).with_overrides({"agents.model": model})


def time_pmform(sc: pmform.Scenario) -> float:
    """(a) seconds per step of ``pmform.simulate``."""
    res = pmform.simulate(sc)
    return res.metrics["wall_time"] / res.metrics["steps"]


def recorded_accelerations(sc: pmform.Scenario) -> list[np.ndarray]:
    """The accelerations the controller applies at every step (untimed); for unicycles
    those of the points ahead, as the loop computes them."""
    world = build_world(sc)
    controller = FormationController.from_scenario(sc)
    if sc.unicycle is not None:
        controller = ControlPoints(controller, world)
    dt, out = sc.data["simulation"]["dt"], []
    for step in range(STEPS):
        x, v = world.state()
        u, _ = controller(x, v, step * dt)
        world.apply_accelerations(u)
        world.step(dt)
        out.append(u)
    return out


def time_bare_physics(sc: pmform.Scenario, accelerations: list[np.ndarray]) -> float:
    """(b) seconds per step of replaying the accelerations: state read, drive, step."""
    world, dt = build_world(sc), sc.data["simulation"]["dt"]
    started = time.perf_counter()
    for u in accelerations:
        world.apply_accelerations(u)
        world.step(dt)
        world.state()
    return (time.perf_counter() - started) / len(accelerations)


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
    print(f"cost per step: median over {repeats} interleaved runs of {STEPS} steps")
    print(f"{'N':>6} {'(a) points':>12} {'(a) robots':>12} {'ratio':>6} {'(b) points':>12} "
          f"{'(b) robots':>12} {'ratio':>6} {'(d) per-body':>13} {'d/b':>6}")
    for n in sizes:
        cases = {model: scenario(n, model) for model in MODELS}
        replays = {model: recorded_accelerations(sc) for model, sc in cases.items()}
        a = {model: [] for model in MODELS}
        b = {model: [] for model in MODELS}
        d = []
        for _ in range(repeats):
            for model in MODELS:
                a[model].append(time_pmform(cases[model]))
                b[model].append(time_bare_physics(cases[model], replays[model]))
            d.append(time_per_body_slip(cases["unicycle"], replays["unicycle"]))
        ma = {m: statistics.median(a[m]) for m in MODELS}
        mb = {m: statistics.median(b[m]) for m in MODELS}
        md = statistics.median(d)
        points, robots = MODELS
        print(f"{n:>6} {ma[points] * 1e3:>10.3f}ms {ma[robots] * 1e3:>10.3f}ms "
              f"{ma[robots] / ma[points]:>6.2f} {mb[points] * 1e3:>10.3f}ms "
              f"{mb[robots] * 1e3:>10.3f}ms {mb[robots] / mb[points]:>6.2f} "
              f"{md * 1e3:>11.3f}ms {md / mb[robots]:>6.2f}", flush=True)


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
    print(f"  removed by the impulse per step: median {np.median(removed):.3g} m/s, "
          f"largest {removed.max():.3g} m/s")
    print(f"  left (recorded positions):       largest {left_over.max():.3g} m/s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[100, 1000])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    bench_slip()
    bench_cost(args.sizes, args.repeats)


if __name__ == "__main__":
    main()
