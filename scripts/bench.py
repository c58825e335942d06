"""Benchmarks of pmform, measured as ratios inside one run (these machines are noisy).

Simulation loop, for N = 4, 100, 1000 agents (grid formation, k-nearest graph, N/10
obstacles, control every physics step, 1000 steps), median seconds per step of

    (a) pmform.simulate, everything included (control, recording, clearance, goal checks);
    (b) the bare physics: the same World replaying the forces (a) applied, step by step,
        contact episodes recorded;
    (b0) the same with pmform's contact handler taken off (no contact recording);
    (c) a plain per-body Python loop doing the same control (consensus, detection, planner)
        and setting forces one body at a time;

and the ratios a/b (pmform's overhead over its bare physics), a/b0 (over the same space
without contact recording) and c/a (speed-up over the plain loop).

Against pymunk alone (``--sections pymunk``), for the cases of ``PYMUNK_CASES`` (N = 1000
forming a grid from a random 150 m box through 20 obstacles, 8 s, contact-heavy; N = 1000,
10 000 and 100 000 starting in a grid formation with N/50 obstacles among the rows, 3, 3
and 10 s; the bundled paper run, N = 4), median milliseconds per physics step over the
repeats of

    whole:  ``pmform.simulate(scenario)`` from a loaded Scenario: world build, the loop,
            contacts, metrics, the Result;
    loop:   its stepping loop alone (``Result.metrics["wall_time"]``, which ``simulate``
            times around the loop);
    pymunk: a plain ``pymunk.Space`` built here (``PlainSpace``: the same bodies, masses,
            circles, static obstacle circles and wall segments, added in pmform's order,
            with the space settings of pmform's World; no collision handler) replaying the
            velocities of pmform's run: per step one ``Buffer.set_float_buf`` on that
            step's precomputed rows (no copy), one ``pymunk.batch.set_space_bodies`` of
            the velocities (``cpBodySetVelocity`` for every body, in C) and
            ``Space.step(dt)``; no Python per body, building the space not timed;
    build:  building that plain space (bodies, circles, start state, static bodies), per
            step of the run;

the ratios whole/pymunk and loop/pymunk (the targets' ratios), whole/(pymunk + build)
(the whole call against what a user of pymunk alone pays for the same run, its space's
building included), agent-steps per second, pmform's contact episodes, and how far the
replay ends from pmform's final positions ("replay dx").

Why the denominator is fair: Chipmunk moves a body by its velocity plus the solver's
penetration correction, which depends on the geometry, the masses and the space's settings
only; so with pmform's velocity written before every step the replay's positions equal
pmform's bit for bit (replay dx = 0 checks it), it finds the same contacts and solves them
with the same iterations. Only the velocities after each step differ (no force is applied;
they are overwritten before the next step). One bulk write per step is the least anything
driving pymunk through a motion must do; pmform does one bulk write (forces) and one bulk
read (state). The velocities are read by a script hook in an untimed run, which is checked
to end where the timed run ends. The garbage collector runs before each timing, so that no
timing pays for freeing the spaces of the runs before it (pymunk's objects are cyclic).

For the big case, fresh processes measure ``import pmform``, the TOML file or dict to a
Scenario, the Scenario to the end of the first step, the whole run, and peak memory (VmHWM
of ``/proc/self/status``: ``getrusage``'s ``ru_maxrss`` in a child reports the parent's
peak when that was larger, on Linux), for the case's ``record_every`` and for 1.

Safety filter, for the same sizes (the loop's scenario with ``control.safety = "cbf"`` and
an acceleration limit of 20 m/s², 40 recorded control periods of forming up, with the slots
taken by index, so that agents cross, and by distance, the default here): median milliseconds per
control period of the controller without the filter (the law) and the filter's own cost
with each solver (``cbf_solver = "local"``, the decentralised exact 2-D QPs, and
``"clarabel"``, one QP for the team), and their ratios to the law.

Rendering, for N = 4 (the paper run) and N = 1000 (the grid scenario, 240 steps), median
frames per second of

    (p) a plain loop: a new pyplot figure per frame, one Circle patch per agent and obstacle,
        savefig;
    (r) pmform.output.render.render_frames with every layer on (heat map, graph, trails, contacts,
        status), with one worker process (x1) and two (x2), start-up included;

the ratios r2/p and r1/p, and the peak memory (VmHWM) of a one-worker render of few and of many
frames (equal when memory does not grow with the number of frames).

Sweeps of the paper scenario (32 runs): runs per second with 1 and 2 local worker processes
(alternating, in one run) and their ratio; the sweep's time beyond the runs' own time (the
machinery's overhead: scheduling, writing, resume checks, table and plot); a rerun of the
complete sweep (the resume check); and a local Dask cluster of two workers, whose rows must
equal those of local processes.

Usage::

    python scripts/bench.py                 # all sections
    python scripts/bench.py --sizes 4 100   # fewer sizes
    python scripts/bench.py --repeats 7
    python scripts/bench.py --sections pymunk --repeats 3
    python scripts/bench.py --sections pymunk --cases formation-100k --big-repeats 2
    python scripts/bench.py --sections stages --cases formation-1k form-up-1k
    python scripts/bench.py --quick --json numbers.json    # every section, small
    python scripts/bench.py --sections safety --sizes 100 1000 --repeats 3
    python scripts/bench.py --sections render --render-sizes 4 1000 --frames 96
    python scripts/bench.py --sections sweep --sweep-runs 32 --sweep-repeats 3

Stages of the loop (``--sections stages``, not in the default run), for the same cases: the
milliseconds per physics step of each part of pmform's loop (``LOOP_STAGES``: pymunk's
``Space.step``, the batch state read and force write, the contact episodes, the controller,
the clearances, the formation summary, the recording, the stop checks) in one run, timed by
a wrapper around each, and the rest of the loop.

``--json PATH`` writes the numbers of every section run (the rows printed, unrounded) as
JSON; ``--quick`` makes the defaults small (one repeat, few sizes, frames and runs, a few
steps per pymunk case) for a smoke run.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import gc
import itertools
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pymunk
import pymunk.batch

import pmform
from pmform.output.render import (
    MODE_COLORS,
    OBSTACLE_COLOR,
    FrameStyle,
    camera,
    frame_samples,
    render_frames,
)
from pmform.sim import kernels, loop, proximity, substeps, world
from pmform.sim.control import FormationController
from pmform.sim.loop import build_world
from pmform.sim.script import Script
from pmform.sim.unicycle import ControlPoints
from pmform.sim.world import AGENT, OBSTACLE, WALL

STEPS = 1000


def grid_scenario(n: int, steps: int = STEPS) -> pmform.Scenario:
    """N agents starting in a random box, a grid formation, a k-nearest graph, N/10
    obstacles on the way to the goal, control every physics step. Agent i takes slot i
    (``formation.assign = "index"``), so agents cross one another's paths as they form up."""
    side = math.ceil(math.sqrt(n))
    spacing = 3.0
    extent = side * spacing * 1.6
    rng = np.random.default_rng(7)
    n_obstacles = n // 10
    centers = rng.uniform([extent + 10, 0], [2.5 * extent + 10, extent], (n_obstacles, 2))
    dt = 0.01
    return pmform.Scenario.from_dict({
        "simulation": {"dt": dt, "control_period": dt, "duration": steps * dt, "seed": 1},
        "agents": {"count": n, "radius": 0.5, "leader": 0, "box": [0, 0, extent, extent]},
        "graph": {"kind": "knn", "k": min(4, n - 1)},
        "formation": {"shape": "grid", "spacing": spacing, "assign": "index"},
        "control": {"mode": "paper", "detection_radius": 5.0},
        "obstacles": [{"x": float(x), "y": float(y), "radius": 2.0} for x, y in centers],
        "goal": {"x": 4 * extent + 20, "y": extent / 2},
    })


def time_pmform(sc: pmform.Scenario) -> float:
    """(a) seconds per step of ``pmform.simulate``."""
    res = pmform.simulate(sc)
    return res.metrics["wall_time"] / res.metrics["steps"]


def recorded_accelerations(sc: pmform.Scenario) -> list[np.ndarray]:
    """The accelerations pmform's controller applies at every step (untimed); for unicycle
    robots those of their points ahead, as the loop computes them."""
    world, controller = build_world(sc), FormationController.from_scenario(sc)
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


def time_bare_physics(sc: pmform.Scenario, accelerations: list[np.ndarray],
                      read_state: bool = False) -> float:
    """(b) seconds per step of replaying the same forces: batch force write + space.step
    (and a state read after each step with ``read_state``, which unicycles' drive needs)."""
    world, dt = build_world(sc), sc.data["simulation"]["dt"]
    started = time.perf_counter()
    for u in accelerations:
        world.apply_accelerations(u)
        world.step(dt)
        if read_state:
            world.state()
    return (time.perf_counter() - started) / len(accelerations)


def time_without_recording(sc: pmform.Scenario, accelerations: list[np.ndarray]) -> float:
    """(b0) seconds per step of (b) with pmform's contact handlers reset to pymunk's empty
    callbacks, so that no contact is recorded."""
    world, dt = build_world(sc), sc.data["simulation"]["dt"]
    for kind in (OBSTACLE, AGENT, WALL):
        world.space.on_collision(AGENT, kind, begin=pymunk.empty_callback,
                                 post_solve=pymunk.empty_callback,
                                 separate=pymunk.empty_callback)
    started = time.perf_counter()
    for u in accelerations:
        world.apply_accelerations(u)
        world.step(dt)
    assert not world.contacts.episodes, "contact callbacks still on the space"
    return (time.perf_counter() - started) / len(accelerations)


def time_plain_loop(sc: pmform.Scenario) -> float:
    """(c) seconds per step of the same control written as a plain per-body Python loop."""
    world = build_world(sc)
    bodies = world.bodies
    ctl, pot = sc.data["control"], sc.potential
    alpha, beta, k_v = ctl["alpha"], ctl["beta"], ctl["track_gain"]
    adjacency = sc.adjacency.tocsr() if hasattr(sc.adjacency, "tocsr") else sc.adjacency
    neighbours = [[(j, w) for j, w in _row(adjacency, i)] for i in range(sc.n_agents)]
    h = sc.offsets.tolist()
    obstacles = [(c[0], c[1], r) for c, r in zip(sc.obstacle_centers.tolist(),
                                                 sc.obstacle_radii.tolist(), strict=True)]
    radius, leader, goal = sc.radius.tolist(), sc.leader, sc.goal.tolist()
    headings = [(math.cos(2 * math.pi * k / pot.headings), math.sin(2 * math.pi * k / pot.headings))
                for k in range(pot.headings)]
    dt = sc.data["simulation"]["dt"]

    def potential_at(px, py, gx, gy, r_agent):
        total = pot.w_a * ((gx - px) ** 2 + (gy - py) ** 2)
        for ox, oy, r in obstacles:
            d2 = (px - ox) ** 2 + (py - oy) ** 2
            total += pot.w2 * math.exp(-(d2 - r_agent ** 2 - r ** 2) / pot.sigma ** 2)
        return total

    started = time.perf_counter()
    for _ in range(STEPS):
        x = [tuple(b.position) for b in bodies]
        v = [tuple(b.velocity) for b in bodies]
        lx, ly = x[leader][0] - h[leader][0], x[leader][1] - h[leader][1]
        for i, body in enumerate(bodies):
            near = any(math.hypot(x[i][0] - ox, x[i][1] - oy) - r - radius[i]
                       < ctl["detection_radius"] for ox, oy, r in obstacles)
            if near or i == leader:
                gx, gy = (goal if i == leader else (lx + h[i][0], ly + h[i][1]))
                if near:
                    best = min(headings, key=lambda e: potential_at(
                        x[i][0] + pot.step * e[0], x[i][1] + pot.step * e[1], gx, gy, radius[i]))
                else:
                    dist = math.hypot(gx - x[i][0], gy - x[i][1])
                    best = ((gx - x[i][0]) / dist, (gy - x[i][1]) / dist)
                speed = ctl["cruise_speed"] if i == leader else min(
                    ctl["max_speed"], k_v * math.hypot(gx - x[i][0], gy - x[i][1]))
                ux = k_v * (speed * best[0] - v[i][0])
                uy = k_v * (speed * best[1] - v[i][1])
            else:
                ux = uy = 0.0
                for j, w in neighbours[i]:
                    ux -= w * (alpha * (x[i][0] - h[i][0] - x[j][0] + h[j][0])
                               + beta * (v[i][0] - v[j][0]))
                    uy -= w * (alpha * (x[i][1] - h[i][1] - x[j][1] + h[j][1])
                               + beta * (v[i][1] - v[j][1]))
            body.force = body.mass * ux, body.mass * uy
        world.space.step(dt)
    return (time.perf_counter() - started) / STEPS


def _row(adjacency, i):
    if hasattr(adjacency, "indptr"):
        lo, hi = adjacency.indptr[i], adjacency.indptr[i + 1]
        return zip(adjacency.indices[lo:hi].tolist(), adjacency.data[lo:hi].tolist(),
                   strict=True)
    return ((j, w) for j, w in enumerate(adjacency[i].tolist()) if w > 0)


def bench_loop(sizes, repeats: int) -> list[dict]:
    """Per size, the median seconds per step of (a), (b), (b0), (c) and their ratios."""
    rows = []
    print(f"simulation loop: median seconds per step over {repeats} runs of {STEPS} steps")
    print(f"{'N':>6} {'(a) pmform':>12} {'(b) bare':>12} {'(b0) no rec':>12} "
          f"{'(c) plain':>12} {'a/b':>6} {'a/b0':>6} {'c/a':>6}")
    for n in sizes:
        sc = grid_scenario(n)
        forces = recorded_accelerations(sc)
        a, b, b0, c = [], [], [], []
        for _ in range(repeats):            # interleaved, so drifts in load hit all four
            a.append(time_pmform(sc))
            b.append(time_bare_physics(sc, forces))
            b0.append(time_without_recording(sc, forces))
            c.append(time_plain_loop(sc))
        ma, mb, mb0, mc = (statistics.median(s) for s in (a, b, b0, c))
        print(f"{n:>6} {ma * 1e3:>10.3f}ms {mb * 1e3:>10.3f}ms {mb0 * 1e3:>10.3f}ms "
              f"{mc * 1e3:>10.3f}ms {ma / mb:>6.2f} {ma / mb0:>6.2f} {mc / ma:>6.2f}",
              flush=True)
        rows.append({"n_agents": n, "steps": STEPS, "repeats": repeats, "pmform_ms": ma * 1e3,
                     "bare_ms": mb * 1e3, "no_recording_ms": mb0 * 1e3,
                     "plain_ms": mc * 1e3, "a_over_b": ma / mb, "a_over_b0": ma / mb0,
                     "c_over_a": mc / ma})
    return rows


# ------------------------------------------------------------------ against pymunk alone

SPACE_SETTINGS = ("gravity", "iterations", "damping", "idle_speed_threshold",
                  "sleep_time_threshold", "collision_slop", "collision_bias",
                  "collision_persistence")
"""The ``pymunk.Space`` properties :class:`PlainSpace` copies from pmform's World."""


def space_settings(scenario: pmform.Scenario) -> dict:
    """The :data:`SPACE_SETTINGS` of the space of the World pmform builds for ``scenario``."""
    space = build_world(scenario).space
    return {name: getattr(space, name) for name in SPACE_SETTINGS}


def form_up_raw(n: int, duration: float) -> dict:
    """N agents forming a grid (3 m apart) from random starts in a 150 m box, with 20
    obstacles of radius 3 m standing inside the box, blended mode: agents cross one another
    and the obstacles on the way to their slots (contact-heavy): agent i takes slot i
    (``formation.assign = "index"``; the slots assigned by distance would cross no paths)."""
    centers = np.random.default_rng(5).uniform(10.0, 140.0, (20, 2))
    return {
        "simulation": {"duration": duration},
        "agents": {"count": n, "radius": 0.5, "leader": 0, "box": [0.0, 0.0, 150.0, 150.0]},
        "graph": {"kind": "knn", "k": 4},
        "formation": {"shape": "grid", "spacing": 3.0, "assign": "index"},
        "control": {"mode": "blended"},
        "obstacles": [{"x": float(x), "y": float(y), "radius": 3.0} for x, y in centers],
        "goal": {"x": 300.0, "y": 75.0},
    }


def in_formation_raw(n: int, duration: float, record_every: int = 1) -> dict:
    """N agents starting on their slots of a grid 6 m apart (the leader, agent 0, at its
    corner (5, 5)), blended mode, heading along +x; N/50 obstacles of radius 1 m stand among
    them, each in the lane between two rows, so that the rows file past them 1.5 m away."""
    spacing, side = 6.0, math.ceil(math.sqrt(n))
    rng = np.random.default_rng(11)
    count = max(1, n // 50)
    lanes = rng.integers(0, side - 1, count)
    xs = rng.uniform(5.0 + spacing, 5.0 + (side - 1) * spacing, count)
    ys = 5.0 + (lanes + 0.5) * spacing
    return {
        "simulation": {"duration": duration, "record_every": record_every},
        "agents": {"count": n, "radius": 0.5, "leader": 0, "start": "formation",
                   "box": [0.0, 0.0, 10.0, 10.0]},
        "graph": {"kind": "knn", "k": 4},
        "formation": {"shape": "grid", "spacing": spacing},
        "control": {"mode": "blended"},
        "obstacles": [{"x": float(x), "y": float(y), "radius": 1.0}
                      for x, y in zip(xs, ys, strict=True)],
        "goal": {"x": 5.0 + side * spacing + 1000.0, "y": 5.0},
    }


class PymunkCase(NamedTuple):
    """One case of the pymunk section."""

    name: str
    """Its name for ``--cases``."""
    label: str
    """What it is, in words."""
    scenario: Callable[[bool], pmform.Scenario]
    """The scenario, given whether the run is ``--quick``."""
    big: bool = False
    """Measured ``--big-repeats`` times and, in fresh processes, for load time and peak
    memory."""


def _paper(quick: bool) -> pmform.Scenario:
    paper = pmform.load_scenario(pmform.PAPER_SCENARIO)
    return paper.with_overrides({"simulation.duration": 5.0}) if quick else paper


PYMUNK_CASES = (
    PymunkCase("form-up-1k", "N = 1000 forming a grid from a random 150 m box, 20 obstacles",
               lambda quick: pmform.Scenario.from_dict(form_up_raw(1000, 0.5 if quick else 8.0))),
    PymunkCase("formation-1k", "N = 1000 in formation crossing 20 obstacles",
               lambda quick: pmform.Scenario.from_dict(in_formation_raw(
                   1000, 0.3 if quick else 3.0))),
    PymunkCase("formation-10k", "N = 10 000 in formation crossing 200 obstacles",
               lambda quick: pmform.Scenario.from_dict(in_formation_raw(
                   10_000, 0.1 if quick else 3.0))),
    PymunkCase("formation-100k", "N = 100 000 in formation crossing 2000 obstacles, "
               "recorded every 10th step",
               lambda quick: pmform.Scenario.from_dict(in_formation_raw(
                   100_000, 0.05 if quick else 10.0, record_every=10)), big=True),
    PymunkCase("paper", "the paper run, N = 4", _paper),
)


class PlainSpace:
    """A plain ``pymunk.Space`` holding what pmform's World would hold for a scenario,
    built here: no collision handler, no recorder, no pmform code on the step.

    The same bodies as :class:`pmform.sim.world.World` in the same insertion order (all
    agent bodies, their start state, all agent circles, then each obstacle's static body and
    circle, then each wall's static body and segment), so Chipmunk orders bodies, shapes and
    contacts as in pmform's space; the same masses, radii, elasticity and friction; the
    space's ``settings`` those of pmform's World (:func:`space_settings`).

    Attributes
    ----------
    space : pymunk.Space
    rows : (N,) int array
        The batch row of each agent (``pymunk.batch`` rows are in Chipmunk's order).
    n_rows : int
        Rows of a ``pymunk.batch`` body buffer: agents and the obstacles' and walls' bodies.
    """

    def __init__(self, scenario: pmform.Scenario, settings: dict) -> None:
        if scenario.obstacle_moving.any():
            raise ValueError("moving obstacles are not replayed (their kinematic bodies "
                             "would need their own velocities)")
        sim = scenario.data["simulation"]
        material = sim["elasticity"], sim["friction"]
        self.space = space = pymunk.Space()
        for name, value in settings.items():
            setattr(space, name, value)
        bodies = [pymunk.Body(m, math.inf) for m in scenario.mass.tolist()]
        space.add(*bodies)
        self.rows, self.n_rows = self._agent_rows(bodies)
        state = np.zeros((self.n_rows, 4))
        state[self.rows, :2], state[self.rows, 2:] = scenario.positions, scenario.velocities
        self._write(pymunk.batch.BodyFields.POSITION | pymunk.batch.BodyFields.VELOCITY, state)
        shapes = [pymunk.Circle(b, r) for b, r in zip(bodies, scenario.radius.tolist(),
                                                       strict=True)]
        for shape in shapes:
            shape.elasticity, shape.friction = material
        space.add(*shapes)
        for center, radius in zip(scenario.obstacle_centers.tolist(),
                                  scenario.obstacle_radii.tolist(), strict=True):
            body = pymunk.Body(body_type=pymunk.Body.STATIC)
            self._add_static(body, pymunk.Circle(body, radius, offset=center), material)
        starts, ends, radii = scenario.walls if scenario.walls is not None else ((), (), ())
        for a, b, radius in zip(starts, ends, radii, strict=True):
            body = pymunk.Body(body_type=pymunk.Body.STATIC)
            self._add_static(body, pymunk.Segment(body, tuple(a), tuple(b), float(radius)),
                             material)
        self.rows, self.n_rows = self._agent_rows(bodies)     # now with the static bodies
        self._buffer = pymunk.batch.Buffer()

    def _agent_rows(self, bodies: list) -> tuple[np.ndarray, int]:
        ids = pymunk.batch.Buffer()
        pymunk.batch.get_space_bodies(self.space, pymunk.batch.BodyFields.BODY_ID, ids)
        row_of_id = {body_id: row for row, body_id in
                     enumerate(memoryview(ids.int_buf()).cast("P"))}
        return np.array([row_of_id[b.id] for b in bodies], dtype=np.intp), len(row_of_id)

    def _add_static(self, body, shape, material) -> None:
        shape.elasticity, shape.friction = material
        self.space.add(body, shape)

    def _write(self, fields, rows: np.ndarray) -> None:
        buffer = pymunk.batch.Buffer()
        buffer.set_float_buf(rows)
        pymunk.batch.set_space_bodies(self.space, fields, buffer)

    def positions(self) -> np.ndarray:
        """The agents' positions now, (N, 2)."""
        buffer = pymunk.batch.Buffer()
        pymunk.batch.get_space_bodies(self.space, pymunk.batch.BodyFields.POSITION, buffer)
        return np.frombuffer(buffer.float_buf(), dtype=float).reshape(-1, 2)[self.rows]

    def replay(self, velocities: np.ndarray, dt: float, read: bool = False) -> float:
        """Step once per row of ``velocities``, (steps, n_rows, 2) in batch row order, each
        written as the bodies' velocity before the step; returns the seconds per step.

        Per step: one ``Buffer.set_float_buf`` on the step's rows (no copy), one
        ``pymunk.batch.set_space_bodies`` of the velocities (``cpBodySetVelocity`` for
        every body, in C) and ``Space.step(dt)``; with ``read``, then one
        ``pymunk.batch.get_space_bodies`` of every body's position and velocity into a
        cleared buffer, seen as a NumPy array (what any controller driving the bodies
        through pymunk's API must do to know their state)."""
        space, buffer, state = self.space, self._buffer, pymunk.batch.Buffer()
        set_float_buf, set_bodies = buffer.set_float_buf, pymunk.batch.set_space_bodies
        get_bodies, clear = pymunk.batch.get_space_bodies, state.clear
        fields = pymunk.batch.BodyFields.VELOCITY
        state_fields = pymunk.batch.BodyFields.POSITION | pymunk.batch.BodyFields.VELOCITY
        started = time.perf_counter()
        if read:
            for rows in velocities:
                set_float_buf(rows)
                set_bodies(space, fields, buffer)
                space.step(dt)
                clear()
                get_bodies(space, state_fields, state)
                np.frombuffer(state.float_buf(), dtype=float)
        else:
            for rows in velocities:
                set_float_buf(rows)
                set_bodies(space, fields, buffer)
                space.step(dt)
        return (time.perf_counter() - started) / len(velocities)


def velocity_track(scenario: pmform.Scenario,
                   plain: PlainSpace) -> tuple[np.ndarray, np.ndarray]:
    """The velocity of every agent at the start of every physics step of pmform's run of
    ``scenario`` (the start velocities, then the state after each step but the last), as
    (steps, n_rows, 2) in the batch rows of ``plain`` (zero in the static bodies' rows),
    read by a script hook in an untimed run; and the run's final positions."""
    sim = scenario.data["simulation"]
    track = np.zeros((math.ceil(sim["duration"] / sim["dt"] - 1e-9) + 1, plain.n_rows, 2))
    track[0, plain.rows] = scenario.velocities

    def keep(view) -> None:
        track[view.step, plain.rows] = view.velocities

    result = pmform.simulate(scenario.with_script(Script(hooks=(keep,))))
    return track[:result.metrics["steps"]], result.positions[-1].copy()


def time_pmform_call(scenario: pmform.Scenario) -> tuple[float, pmform.Result]:
    """Seconds of ``pmform.simulate(scenario)``, and its Result."""
    started = time.perf_counter()
    result = pmform.simulate(scenario)
    return time.perf_counter() - started, result


_PEAK_MB = '''
def peak_mb():
    """Peak resident memory of this process (MB): VmHWM, which starts afresh at exec, where
    getrusage's ru_maxrss would keep the peak of the parent the process was forked from."""
    with open("/proc/self/status") as status:
        return next(int(line.split()[1]) for line in status if line.startswith("VmHWM")) / 1024
'''
"""The function the measuring child processes print their peak memory with (Linux)."""

_LOAD_AND_RUN = _PEAK_MB + """
import json, sys, time, tomllib
started = time.perf_counter()
import pmform
from pmform.sim.script import Script
imported = time.perf_counter()
with open(sys.argv[1], "rb") as file:
    raw = tomllib.load(file)
t = time.perf_counter()
pmform.Scenario.from_dict(raw)
from_dict = time.perf_counter() - t
t = time.perf_counter()
scenario = pmform.load_scenario(sys.argv[1])
from_file = time.perf_counter() - t
first = []
scripted = scenario.with_script(Script(hooks=(lambda view: first or first.append(
    time.perf_counter()),)))
t = time.perf_counter()
result = pmform.simulate(scripted)
whole = time.perf_counter() - t
print(json.dumps({"record_every": scenario.data["simulation"]["record_every"],
                  "import_s": imported - started, "dict_to_scenario_s": from_dict,
                  "file_to_scenario_s": from_file, "scenario_to_first_step_s": first[0] - t,
                  "file_to_first_step_s": from_file + first[0] - t, "whole_call_s": whole,
                  "steps": result.metrics["steps"],
                  "peak_rss_mb": peak_mb()}))
"""


def load_and_peak_memory(scenario: pmform.Scenario) -> dict:
    """In a fresh process: ``import pmform``, the scenario's TOML to a Scenario (as a dict
    and as a file), from the loaded Scenario to the end of the first physics step (world
    build, kernels loaded, first control tick, one step: read by a script hook at step 1),
    the whole run, and the process's peak resident memory (:data:`_PEAK_MB`)."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "scenario.toml"
        path.write_text(scenario.to_toml())
        done = subprocess.run([sys.executable, "-c", _LOAD_AND_RUN, str(path)],
                              capture_output=True, text=True, check=True)
    return json.loads(done.stdout.splitlines()[-1])


def bench_pymunk(cases, repeats: int, big_repeats: int, quick: bool) -> list[dict]:
    """Per case, medians over the repeats (pmform's run and the replay alternating): pmform's
    whole call and its loop per step, pymunk alone per step (:meth:`PlainSpace.replay` of
    the velocities of pmform's run), the two ratios, pymunk's own cost of building that space
    (:class:`PlainSpace`, per step of the run) and the whole call over pymunk's build and
    steps together (what a user of pymunk alone pays for the same run), the replay that
    also reads the state after each step (``+read``: the least a controller driving the
    bodies through pymunk's API pays) over the replay and pmform's loop over it, agent-steps
    per second, the contact
    episodes of pmform's run and how far the replay ends from pmform's final positions (0:
    the same motion); for the big case, load time and peak memory in fresh processes."""
    print(f"against pymunk alone: median ms per physics step over {repeats} repeats "
          f"({big_repeats} for the big case), {os.cpu_count()} cores")
    print(f"{'case':<15} {'steps':>6} {'whole':>10} {'loop':>10} {'pymunk':>10} "
          f"{'whole/pm':>9} {'loop/pm':>8} {'build':>9} {'whole/(pm+build)':>17} "
          f"{'+read/pm':>9} {'loop/(pm+read)':>15} "
          f"{'agent-steps/s':>14} {'contacts':>9} {'replay dx':>10}")
    rows = []
    for case in cases:
        scenario = case.scenario(quick)
        settings = space_settings(scenario)
        track, final = velocity_track(scenario, PlainSpace(scenario, settings))
        dt, steps, n = scenario.data["simulation"]["dt"], len(track), scenario.n_agents
        whole, loop, alone, reading, built, deviation = [], [], [], [], [], 0.0
        for _ in range(big_repeats if case.big else repeats):
            gc.collect()            # pymunk objects are freed by the collector: not in a timing
            seconds, result = time_pmform_call(scenario)
            if result.metrics["steps"] != steps or not np.array_equal(result.positions[-1],
                                                                      final):
                raise RuntimeError(f"{case.name}: pmform's run differs from its tracked run")
            whole.append(seconds / steps)
            loop.append(result.metrics["wall_time"] / steps)
            contacts = len(result.contacts)
            del result                             # the next run's memory, not this one's
            gc.collect()
            started = time.perf_counter()
            plain = PlainSpace(scenario, settings)
            built.append((time.perf_counter() - started) / steps)
            gc.collect()
            alone.append(plain.replay(track, dt))
            deviation = max(deviation, float(np.abs(plain.positions() - final).max()))
            del plain
            gc.collect()
            plain = PlainSpace(scenario, settings)
            gc.collect()
            reading.append(plain.replay(track, dt, read=True))
            del plain
        del track
        row = {"case": case.name, "label": case.label, "n_agents": n, "steps": steps,
               "dt": dt, "repeats": len(whole), "whole_ms": 1e3 * statistics.median(whole),
               "loop_ms": 1e3 * statistics.median(loop),
               "pymunk_ms": 1e3 * statistics.median(alone),
               "pymunk_read_ms": 1e3 * statistics.median(reading),
               "pymunk_build_ms": 1e3 * statistics.median(built), "contact_episodes": contacts,
               "replay_max_deviation_m": deviation}
        row["whole_over_pymunk"] = row["whole_ms"] / row["pymunk_ms"]
        row["whole_over_pymunk_built"] = row["whole_ms"] / (row["pymunk_ms"]
                                                            + row["pymunk_build_ms"])
        row["loop_over_pymunk"] = row["loop_ms"] / row["pymunk_ms"]
        row["read_over_pymunk"] = row["pymunk_read_ms"] / row["pymunk_ms"]
        row["loop_over_pymunk_read"] = row["loop_ms"] / row["pymunk_read_ms"]
        row["agent_steps_per_s_whole"] = n * 1e3 / row["whole_ms"]
        row["agent_steps_per_s_loop"] = n * 1e3 / row["loop_ms"]
        print(f"{case.name:<15} {steps:>6} {row['whole_ms']:>8.3f}ms {row['loop_ms']:>8.3f}ms "
              f"{row['pymunk_ms']:>8.3f}ms {row['whole_over_pymunk']:>9.2f} "
              f"{row['loop_over_pymunk']:>8.2f} {row['pymunk_build_ms']:>7.3f}ms "
              f"{row['whole_over_pymunk_built']:>17.2f} {row['read_over_pymunk']:>9.2f} "
              f"{row['loop_over_pymunk_read']:>15.2f} {row['agent_steps_per_s_whole']:>14,.0f} "
              f"{contacts:>9} {deviation:>10.2g}", flush=True)
        if case.big:
            row["fresh_process"] = [load_and_peak_memory(scenario.with_overrides(
                {"simulation.record_every": every})) for every in (
                scenario.data["simulation"]["record_every"], 1)]
            for load in row["fresh_process"]:
                print(f"{'':<15} fresh process, record_every = {load['record_every']}: import "
                      f"{load['import_s']:.2f} s, TOML to Scenario "
                      f"{load['file_to_scenario_s']:.2f} s (dict {load['dict_to_scenario_s']:.2f}"
                      f" s), Scenario to first step {load['scenario_to_first_step_s']:.2f} s, "
                      f"file to first step {load['file_to_first_step_s']:.2f} s, "
                      f"{load['steps']} steps in {load['whole_call_s']:.1f} s, peak RSS "
                      f"{load['peak_rss_mb']:.0f} MB", flush=True)
        rows.append(row)
    return rows


# ------------------------------------------------------------------ stages of the loop

LOOP_STAGES = (
    ("compiled substeps (substeps.glide: physics, measure, record)", substeps, "glide"),
    ("pymunk Space.step", pymunk.Space, "step"),
    ("state read (BatchIO.state)", world.BatchIO, "state"),
    ("force write (BatchIO.push_forces)", world.BatchIO, "push_forces"),
    ("contact episodes (BatchContactRecorder.record)", world.BatchContactRecorder, "record"),
    ("controller (FormationController.__call__)", FormationController, "__call__"),
    ("closest agent pairs (AgentClearance.min_gap)", proximity.AgentClearance, "min_gap"),
    ("obstacle and wall gaps (ObstacleClearance.min_gaps)", proximity.ObstacleClearance,
     "min_gaps"),
    ("formation summary (kernels.formation_summary)", kernels, "formation_summary"),
    ("recording (_Recorder.append)", loop._Recorder, "append"),
    ("stop checks (_Run.checks)", loop._Run, "checks"),
)
"""The parts of a physics step the stages section times: (label, owner, attribute). None
calls another, so their times add up; the rest of the loop is what they leave."""


@contextlib.contextmanager
def timed_stages() -> Iterator[dict[str, float]]:
    """While in the block, every part of :data:`LOOP_STAGES` adds the seconds of each of its
    calls to the dict yielded (a wrapper around each, about half a microsecond per call),
    counted afresh when a run has started (``_Run.start``: the first control tick and
    sample, before ``simulate`` times its loop)."""
    spent = dict.fromkeys((label for label, _, _ in LOOP_STAGES), 0.0)
    originals = [(owner, name, getattr(owner, name)) for _, owner, name in LOOP_STAGES]
    start = loop._Run.start

    def start_afresh(run):
        state = start(run)
        spent.update(dict.fromkeys(spent, 0.0))
        return state

    def timed(label, function):
        @functools.wraps(function)
        def wrapper(*args, **kwargs):
            started = time.perf_counter()
            try:
                return function(*args, **kwargs)
            finally:
                spent[label] += time.perf_counter() - started
        return wrapper

    for (label, _, _), (owner, name, function) in zip(LOOP_STAGES, originals, strict=True):
        setattr(owner, name, timed(label, function))
    loop._Run.start = start_afresh
    try:
        yield spent
    finally:
        for owner, name, function in originals:
            setattr(owner, name, function)
        loop._Run.start = start


def bench_stages(cases, quick: bool) -> list[dict]:
    """Per case, milliseconds per physics step of each part of pmform's loop
    (:data:`LOOP_STAGES`) in one run after an untimed one, and the rest of the loop."""
    print("stages of the loop: ms per physics step, one run under timing wrappers")
    rows = []
    for case in cases:
        scenario = case.scenario(quick)
        pmform.simulate(scenario)
        gc.collect()
        with timed_stages() as spent:
            result = pmform.simulate(scenario)
        steps, loop_s = result.metrics["steps"], result.metrics["wall_time"]
        per_step = {label: 1e3 * seconds / steps for label, seconds in spent.items()}
        row = {"case": case.name, "steps": steps, "loop_ms": 1e3 * loop_s / steps,
               "stages_ms": per_step,
               "rest_of_loop_ms": 1e3 * (loop_s - sum(spent.values())) / steps}
        print(f"{case.name}: {steps} steps, loop {row['loop_ms']:.4f} ms")
        for label, ms in sorted(per_step.items(), key=lambda item: -item[1]):
            if ms > 0:
                print(f"  {label:<60} {ms:9.4f} ms")
        print(f"  {'rest of the loop':<60} {row['rest_of_loop_ms']:9.4f} ms", flush=True)
        rows.append(row)
    return rows


# ------------------------------------------------------------------------- safety filter

SAFETY_PERIODS = 40


def safety_states(n: int, slots: str) -> tuple[pmform.Scenario,
                                              list[tuple[np.ndarray, np.ndarray]]]:
    """A team of ``n`` forming a grid from random starts with the barrier filter on, its
    slots taken by ``slots`` (``formation.assign``: by ``"index"``, so that agents cross,
    or ``"nearest"``, the default's choice here), and the states of its first control
    periods (recorded once, untimed)."""
    sc = grid_scenario(n).with_overrides({"control.safety": "cbf", "control.accel_limit": 20.0,
                                          "formation.assign": slots})
    world, controller = build_world(sc), FormationController.from_scenario(sc)
    dt, states = sc.data["simulation"]["dt"], []
    for step in range(SAFETY_PERIODS):
        x, v = world.state()
        states.append((x.copy(), v.copy()))
        u, _ = controller(x, v, step * dt)
        world.apply_accelerations(u)
        world.step(dt)
    return sc, states


def bench_safety(sizes, repeats: int) -> list[dict]:
    """Per control period, median over the recorded states: the controller with the filter
    off (the law: consensus, detection, planner, teammates) and the filter alone, for both
    solvers; the filter's cost as a multiple of the law's."""
    print(f"safety filter: median ms per control period over {SAFETY_PERIODS} states, "
          f"{repeats} passes (the same states for every column)")
    print(f"{'N':>6} {'slots':>8} {'law':>10} {'local':>10} {'clarabel':>10} {'local/law':>10} "
          f"{'clarabel/law':>13}")
    rows = []
    for n, slots in itertools.product(sizes, ("index", "nearest")):
        sc, states = safety_states(n, slots)
        controllers = {name: FormationController.from_scenario(sc.with_overrides(o))
                       for name, o in (("law", {"control.safety": "none"}),
                                       ("local", {"control.cbf_solver": "local"}),
                                       ("clarabel", {"control.cbf_solver": "clarabel"}))}
        times = {name: [] for name in controllers}
        for _ in range(repeats):            # interleaved, so drifts in load hit all three
            for x, v in states:
                for name, controller in controllers.items():
                    xs = x.copy()            # a fresh state array, as each step gives
                    started = time.perf_counter()
                    controller(xs, v, 0.0)
                    times[name].append(time.perf_counter() - started)
        law, local, qp = (statistics.median(times[k]) for k in ("law", "local", "clarabel"))
        print(f"{n:>6} {slots:>8} {law * 1e3:>8.3f}ms {(local - law) * 1e3:>8.3f}ms "
              f"{(qp - law) * 1e3:>8.3f}ms {(local - law) / law:>10.2f} "
              f"{(qp - law) / law:>13.2f}", flush=True)
        rows.append({"n_agents": n, "slots": slots, "periods": SAFETY_PERIODS,
                     "repeats": repeats, "law_ms": law * 1e3,
                     "local_filter_ms": (local - law) * 1e3,
                     "clarabel_filter_ms": (qp - law) * 1e3,
                     "local_over_law": (local - law) / law,
                     "clarabel_over_law": (qp - law) / law})
    return rows


# ----------------------------------------------------------------------------- rendering

RENDER_FRAMES = 96
_PEAK_RSS = _PEAK_MB + """
import sys
import pmform
from pmform import render
render.render_frames(pmform.Result.load(sys.argv[1]), sys.argv[2], every=int(sys.argv[3]),
                     workers=1)
print(peak_mb())
"""


def render_case(n: int) -> pmform.Result:
    """The run to draw: the paper scenario for N = 4, else the loop section's grid scenario
    (240 steps)."""
    if n == 4:
        return pmform.simulate(pmform.load_scenario(pmform.PAPER_SCENARIO))
    return pmform.simulate(grid_scenario(n, steps=240))


def time_plain_frames(result: pmform.Result, samples, folder: Path) -> float:
    """(p) seconds per frame of a plain loop: a new pyplot figure each frame with one Circle
    patch per obstacle and per agent (coloured by mode), the target and the time, saved."""
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    sc, style = result.scenario, FrameStyle()
    xmin, xmax, ymin, ymax = camera(result)
    started = time.perf_counter()
    for number, k in enumerate(samples):
        fig, ax = plt.subplots(figsize=(style.size[0] / 100, style.size[1] / 100), dpi=100)
        for c, r in zip(sc.obstacle_centers, sc.obstacle_radii, strict=True):
            ax.add_patch(Circle(c, r, color=OBSTACLE_COLOR))
        for i in range(sc.n_agents):
            ax.add_patch(Circle(result.positions[k, i], sc.radius[i],
                                color=MODE_COLORS[int(result.modes[k, i])]))
        ax.plot(*sc.goal, marker="*", color="gold")
        ax.set_xlim(xmin, xmax)
        ax.set_ylim(ymin, ymax)
        ax.set_aspect("equal")
        ax.set_title(f"t = {result.t[k]:.2f} s")
        fig.savefig(folder / f"plain_{number:05d}.png")
        plt.close(fig)
    return (time.perf_counter() - started) / len(samples)


def time_pmform_frames(result: pmform.Result, every: int, folder: Path, workers: int) -> float:
    """(r) seconds per frame of ``pmform.output.render.render_frames``, worker start-up included."""
    started = time.perf_counter()
    frames = render_frames(result, folder, every=every, workers=workers)
    return (time.perf_counter() - started) / len(frames)


def peak_rss_mb(run: Path, every: int, folder: Path) -> float:
    """Peak resident memory (MB) of a fresh process rendering a saved run with one worker."""
    done = subprocess.run([sys.executable, "-c", _PEAK_RSS, str(run), str(folder), str(every)],
                          capture_output=True, text=True, check=True)
    return float(done.stdout.split()[-1])


def bench_render(sizes, repeats: int, n_frames: int) -> list[dict]:
    """Per size, frames per second of (p) and (r) with one and two workers, their ratios,
    and the peak memory of a one-worker render of few and of many frames."""
    print(f"rendering: median frames per second over {repeats} runs of up to {n_frames} "
          f"frames ({FrameStyle().size[0]}x{FrameStyle().size[1]} px), {os.cpu_count()} cores")
    print(f"{'N':>6} {'(p) plain':>10} {'(r) x1':>8} {'(r) x2':>8} {'r2/p':>6} {'r1/p':>6}"
          f"   peak RSS, x1: {n_frames // 2} / {2 * n_frames} frames")
    rows = []
    for n in sizes:
        result = render_case(n)
        every = math.ceil(len(result.t) / n_frames)
        samples = frame_samples(len(result.t), every)
        with tempfile.TemporaryDirectory() as tmp:
            tmp = Path(tmp)
            run = result.save(tmp / "run", plots=False)
            plain, one, two = [], [], []
            for _ in range(repeats):            # interleaved, so drifts in load hit all three
                plain.append(time_plain_frames(result, samples, tmp))
                one.append(time_pmform_frames(result, every, tmp / "frames", workers=1))
                two.append(time_pmform_frames(result, every, tmp / "frames", workers=2))
            memory = [peak_rss_mb(run, math.ceil(len(result.t) / frames), tmp / "memory")
                      for frames in (n_frames // 2, 2 * n_frames)]
        p, r1, r2 = (1 / statistics.median(s) for s in (plain, one, two))
        print(f"{n:>6} {p:>8.1f}/s {r1:>6.1f}/s {r2:>6.1f}/s {r2 / p:>6.2f} {r1 / p:>6.2f}"
              f"   {memory[0]:.0f} MB / {memory[1]:.0f} MB", flush=True)
        rows.append({"n_agents": n, "frames": len(samples), "repeats": repeats,
                     "plain_fps": p, "pmform_1_worker_fps": r1, "pmform_2_workers_fps": r2,
                     "r2_over_p": r2 / p, "r1_over_p": r1 / p,
                     "peak_rss_mb_few_frames": memory[0],
                     "peak_rss_mb_many_frames": memory[1]})
    return rows


# ----------------------------------------------------------------------------- sweeps

SWEEP_RUNS = 32


def time_sweep(base: pmform.Scenario, runs: int, *, workers: int | None = None,
               dask: str | None = None) -> tuple[float, float, list[dict]]:
    """Seconds of a sweep of ``runs`` paper runs into a fresh folder, seconds of running it
    again (every run complete: plan, resume check, table and plot), and its rows. The paper
    scenario has fixed starts, so its seeds give the same work under different run ids."""
    spec = pmform.SweepSpec(seeds=runs)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "sweep"
        started = time.perf_counter()
        rows = pmform.sweep(base, spec, out=out, workers=workers, dask=dask)
        elapsed = time.perf_counter() - started
        started = time.perf_counter()
        pmform.sweep(base, spec, out=out, workers=workers, dask=dask)
        return elapsed, time.perf_counter() - started, rows


def bench_sweep(runs: int, repeats: int) -> dict:
    """Sweeps of the paper scenario: runs per second with 1 and 2 local workers (alternating,
    in one run); the sweep's time beyond its runs' own time (their loops' ``wall_time``,
    measured in the same sweep, so the machine's load weighs on both), all included and
    without the per-sweep costs (worker start and kernel loading, table, plot: what a sweep
    of one run takes beyond that run); a rerun of the complete sweep; and a local Dask
    cluster of 2 workers, whose rows must equal those of local processes.
    Beside the 2-worker ratio, the same ratio for a plain CPU-bound task (measured between
    the sweeps) says what the shared machine allowed at the time."""
    base = pmform.load_scenario(pmform.PAPER_SCENARIO)
    print(f"\nSweeps of the paper scenario, {runs} runs, median of {repeats} "
          f"(load average before: {_load_average()})", flush=True)
    one, two, overhead, per_run, fixed, resume, machine = [], [], [], [], [], [], []
    for _ in range(repeats):
        t1, again, rows = time_sweep(base, runs, workers=1)
        own = sum(row["wall_time"] for row in rows)
        single, _, single_rows = time_sweep(base, 1, workers=1)
        fixed.append(single - single_rows[0]["wall_time"])
        one.append(t1)
        resume.append(again)
        overhead.append((t1 - own) / own)
        per_run.append((t1 - own - fixed[-1]) / own)
        two.append(time_sweep(base, runs, workers=2)[0])
        machine.append(machine_scaling())
    ratios = [a / b for a, b in zip(one, two, strict=True)]
    print(f"  local, 1 worker         {runs / statistics.median(one):7.3f} runs/s   time "
          f"beyond the runs' own: {100 * statistics.median(overhead):+.1f} % all included, "
          f"{100 * statistics.median(per_run):+.1f} % without the per-sweep costs "
          f"({statistics.median(fixed):.2f} s: a 1-run sweep beyond its run)", flush=True)
    print(f"  local, 2 workers        {runs / statistics.median(two):7.3f} runs/s   "
          f"2 workers / 1 worker: {statistics.median(ratios):.2f}x "
          f"(each pair: {', '.join(f'{r:.2f}' for r in ratios)}); a plain CPU-bound "
          f"task: {statistics.median(machine):.2f}x", flush=True)
    print(f"  rerun, all complete     {statistics.median(resume):7.3f} s (plan, resume check, "
          f"table, plot)", flush=True)
    numbers = {"runs": runs, "repeats": repeats,
               "runs_per_s_1_worker": runs / statistics.median(one),
               "runs_per_s_2_workers": runs / statistics.median(two),
               "two_over_one": statistics.median(ratios), "two_over_one_each": ratios,
               "plain_task_two_over_one": statistics.median(machine),
               "beyond_runs_all_included": statistics.median(overhead),
               "beyond_runs_per_run": statistics.median(per_run),
               "per_sweep_cost_s": statistics.median(fixed),
               "rerun_complete_s": statistics.median(resume)}
    try:
        t_dask, _, dask_rows = time_sweep(base, runs, workers=2, dask="local")
    except pmform.PmformError as exc:
        print(f"  dask: skipped ({exc})")
    else:
        same = [_without_wall_time(r) for r in dask_rows] == [
            _without_wall_time(r) for r in rows]
        print(f"  dask local, 2 workers   {runs / t_dask:7.3f} runs/s   (cluster start "
              f"included), rows equal to local processes: {same}", flush=True)
        numbers.update(dask_runs_per_s=runs / t_dask, dask_rows_equal=same)
    print(f"  load average after: {_load_average()}")
    return numbers


def _busy(n: int) -> int:
    total = 0
    for i in range(n):
        total += i * i % 7
    return total


def machine_scaling(tasks: int = 8, size: int = 3_000_000) -> float:
    """Runs per second of a plain CPU-bound Python task on 2 processes over 1, measured now:
    what this machine, with its current load, allows a 2-worker sweep at best."""
    seconds = []
    for workers in (1, 2):
        with ProcessPoolExecutor(workers) as pool:
            list(pool.map(_busy, [1000] * workers))  # start the workers
            started = time.perf_counter()
            list(pool.map(_busy, [size] * tasks))
            seconds.append(time.perf_counter() - started)
    return seconds[0] / seconds[1]


def _load_average() -> str:
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


def _without_wall_time(row: dict) -> dict:
    return {k: v for k, v in row.items() if k != "wall_time"}


SECTIONS = ("loop", "pymunk", "stages", "safety", "render", "sweep")
QUICK = {"sizes": [4, 100], "repeats": 1, "big_repeats": 1, "render_sizes": [4],
         "render_repeats": 1, "frames": 8, "sweep_runs": 4, "sweep_repeats": 1}
"""The defaults under ``--quick`` (a smoke run of every section); the pymunk section's
cases then simulate a few steps (:data:`PYMUNK_CASES`)."""


def main(argv: list[str] | None = None) -> dict:
    """Run the sections asked for; returns (and with ``--json`` writes) their numbers."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[4, 100, 1000])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--sections", nargs="+", choices=SECTIONS,
                        default=[name for name in SECTIONS if name != "stages"])
    parser.add_argument("--cases", nargs="+", choices=[c.name for c in PYMUNK_CASES],
                        default=[c.name for c in PYMUNK_CASES])
    parser.add_argument("--big-repeats", type=int, default=2)
    parser.add_argument("--render-sizes", type=int, nargs="+", default=[4, 1000])
    parser.add_argument("--render-repeats", type=int, default=3)
    parser.add_argument("--frames", type=int, default=RENDER_FRAMES)
    parser.add_argument("--sweep-runs", type=int, default=SWEEP_RUNS)
    parser.add_argument("--sweep-repeats", type=int, default=3)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--json", type=Path, metavar="PATH")
    if parser.parse_known_args(argv)[0].quick:
        parser.set_defaults(**QUICK)                # what is given explicitly still wins
    args = parser.parse_args(argv)
    numbers: dict = {"cores": os.cpu_count(), "load_average_before": os.getloadavg(),
                     "quick": args.quick}
    if "loop" in args.sections:
        numbers["loop"] = bench_loop(args.sizes, args.repeats)
    if "pymunk" in args.sections:
        cases = [c for c in PYMUNK_CASES if c.name in args.cases]
        numbers["pymunk"] = bench_pymunk(cases, args.repeats, args.big_repeats, args.quick)
    if "stages" in args.sections:
        cases = [c for c in PYMUNK_CASES if c.name in args.cases]
        numbers["stages"] = bench_stages(cases, args.quick)
    if "safety" in args.sections:
        numbers["safety"] = bench_safety(args.sizes, args.repeats)
    if "render" in args.sections:
        numbers["render"] = bench_render(args.render_sizes, args.render_repeats, args.frames)
    if "sweep" in args.sections:
        numbers["sweep"] = bench_sweep(args.sweep_runs, args.sweep_repeats)
    numbers["load_average_after"] = os.getloadavg()
    if args.json is not None:
        args.json.write_text(json.dumps(numbers, indent=2) + "\n")
    return numbers


if __name__ == "__main__":
    main()
