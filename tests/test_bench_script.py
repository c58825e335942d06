"""scripts/bench.py's pymunk section: its plain space holds what pmform's World holds, its
replay meets the motion of pmform's run bit for bit, and the script runs and writes its
numbers as JSON."""

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pymunk
import pytest

import pmform
from pmform.sim.loop import build_world

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "bench.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_script", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _shapes(space):
    """Every shape of ``space`` in its order: body type and mass, geometry, material."""
    rows = []
    for shape in space.shapes:
        body = shape.body
        mass = body.mass if body.body_type == pymunk.Body.DYNAMIC else None
        if isinstance(shape, pymunk.Circle):
            geometry = ("circle", shape.radius, tuple(shape.offset))
        else:
            geometry = ("segment", shape.radius, tuple(shape.a), tuple(shape.b))
        rows.append((body.body_type, mass, tuple(body.position), geometry, shape.elasticity,
                     shape.friction))
    return rows


def test_plain_space_holds_the_bodies_and_settings_of_pmforms_world(bench):
    scenario = pmform.Scenario.from_dict({
        "simulation": {"elasticity": 0.3, "friction": 0.7},
        "agents": {"count": 12, "radius": [0.4 + 0.05 * i for i in range(12)],
                   "mass": [1.0 + i for i in range(12)], "leader": 0,
                   "box": [0.0, 0.0, 20.0, 20.0]},
        "graph": {"kind": "knn", "k": 3},
        "obstacles": [{"x": 30.0, "y": 5.0, "radius": 2.0}, {"x": 40.0, "y": 15.0,
                                                            "radius": 1.5}],
        "walls": [{"a": [-5.0, -5.0], "b": [60.0, -5.0]},
                  {"a": [-5.0, 30.0], "b": [60.0, 30.0], "radius": 0.5}],
        "goal": {"x": 50.0, "y": 10.0},
    })
    world = build_world(scenario)
    plain = bench.PlainSpace(scenario, bench.space_settings(scenario))
    assert _shapes(plain.space) == _shapes(world.space)
    assert len(plain.space.bodies) == len(world.space.bodies) == 12 + 2 + 2
    for name in bench.SPACE_SETTINGS:
        assert getattr(plain.space, name) == getattr(world.space, name)
    assert plain.n_rows == 16
    np.testing.assert_array_equal(plain.positions(), scenario.positions)


def test_replay_meets_pmforms_motion_bit_for_bit_through_contacts(bench):
    scenario = pmform.Scenario.from_dict(bench.form_up_raw(1000, 0.3))
    settings = bench.space_settings(scenario)
    track, final = bench.velocity_track(scenario, bench.PlainSpace(scenario, settings))
    result = pmform.simulate(scenario)
    assert len(result.contacts) > 20                   # the replay goes through contacts
    assert len(track) == result.metrics["steps"] == 30
    np.testing.assert_array_equal(final, result.positions[-1])
    plain = bench.PlainSpace(scenario, settings)
    assert plain.replay(track, scenario.data["simulation"]["dt"]) > 0
    np.testing.assert_array_equal(plain.positions(), final)
    # the comparison tells spaces apart: with velocities imposed, positions move by the
    # velocity and the solver's penetration correction, which the collision slop sets
    slop = bench.PlainSpace(scenario, {**settings, "collision_slop": settings[
        "collision_slop"] / 2})
    slop.replay(track, scenario.data["simulation"]["dt"])
    assert np.abs(slop.positions() - final).max() > 1e-6


def test_script_writes_every_number_of_the_section_as_json(tmp_path):
    out = tmp_path / "bench.json"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run([sys.executable, str(SCRIPT), "--sections", "pymunk", "--quick",
                           "--cases", "form-up-1k", "paper", "--json", str(out)],
                          capture_output=True, text=True, env=env, timeout=120)
    assert done.returncode == 0, done.stderr
    numbers = json.loads(out.read_text())
    assert numbers["quick"] is True and "loop" not in numbers
    form_up, paper = numbers["pymunk"]
    assert (form_up["case"], paper["case"]) == ("form-up-1k", "paper")
    assert (form_up["steps"], paper["steps"]) == (50, 500)        # 0.5 s and 5 s of 0.01 s
    assert paper["n_agents"] == 4 and form_up["contact_episodes"] > 0
    for row in (form_up, paper):
        assert row["replay_max_deviation_m"] == 0.0
        assert 0 < row["pymunk_ms"] and 0 < row["loop_ms"] <= row["whole_ms"]
        assert row["loop_over_pymunk"] == pytest.approx(row["loop_ms"] / row["pymunk_ms"])
        assert row["whole_over_pymunk"] == pytest.approx(row["whole_ms"] / row["pymunk_ms"])
        assert 0 < row["pymunk_build_ms"] and row["whole_over_pymunk_built"] == pytest.approx(
            row["whole_ms"] / (row["pymunk_ms"] + row["pymunk_build_ms"]))
        assert row["agent_steps_per_s_loop"] == pytest.approx(
            row["n_agents"] * 1e3 / row["loop_ms"])
        assert row["read_over_pymunk"] == pytest.approx(row["pymunk_read_ms"]
                                                        / row["pymunk_ms"])
        assert row["loop_over_pymunk_read"] == pytest.approx(row["loop_ms"]
                                                             / row["pymunk_read_ms"])
    assert "form-up-1k" in done.stdout and "paper" in done.stdout


def test_timed_stages_add_up_within_the_loop_and_are_taken_off_after(bench):
    originals = [getattr(owner, name) for _, owner, name in bench.LOOP_STAGES]
    scenario = pmform.load_scenario(pmform.PAPER_SCENARIO).with_overrides(
        {"simulation.duration": 2.0})
    with bench.timed_stages() as spent:
        result = pmform.simulate(scenario)
    assert [getattr(owner, name) for _, owner, name in bench.LOOP_STAGES] == originals
    assert spent["pymunk Space.step"] > 0 and spent["controller (FormationController.__call__)"] > 0
    assert sum(spent.values()) < result.metrics["wall_time"]   # only what the loop timed
    assert spent["obstacle and wall gaps (ObstacleClearance.min_gaps)"] > 0
