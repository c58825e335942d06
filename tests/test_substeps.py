"""The compiled substeps (``pmform.sim.substeps``) run a scenario bit for bit as the loop's
stages do step by step, the reference: same recorded arrays, contact episodes and metrics,
on every way a call hands a step back (control tick, contact, list rebuild, divergence,
goal) and with every recorded option it writes (walls, ``record_every``)."""

import collections
import dataclasses

import numpy as np
import pytest

import pmform
from pmform.output.result import ARRAYS, OPTIONAL_ARRAYS
from pmform.sim import kernels, loop, substeps
from pmform.sim.world import World

PAPER = pmform.load_scenario(pmform.PAPER_SCENARIO)


def _grid_team(n: int, duration: float, **simulation) -> pmform.Scenario:
    """N agents on their grid slots, blended, crossing obstacles in the lanes between
    rows (as the benchmark's formation case, smaller)."""
    side = int(np.ceil(np.sqrt(n)))
    rng = np.random.default_rng(3)
    lanes = rng.integers(0, side - 1, 4)
    xs = rng.uniform(11.0, 5.0 + (side - 1) * 6.0, 4)
    return pmform.Scenario.from_dict({
        "simulation": {"duration": duration, **simulation},
        "agents": {"count": n, "radius": 0.5, "leader": 0, "start": "formation",
                   "box": [0.0, 0.0, 10.0, 10.0]},
        "graph": {"kind": "knn", "k": 4},
        "formation": {"shape": "grid", "spacing": 6.0},
        "control": {"mode": "blended"},
        "obstacles": [{"x": float(x), "y": 5.0 + (lane + 0.5) * 6.0, "radius": 1.0}
                      for x, lane in zip(xs, lanes, strict=True)],
        "goal": {"x": 400.0, "y": 5.0},
    })


def _form_up(n: int, duration: float) -> pmform.Scenario:
    """N agents forming a grid from random starts in a 40 m box, through 4 obstacles, team
    avoidance off: agents run into one another (contacts begin between control ticks)."""
    centers = np.random.default_rng(5).uniform(5.0, 35.0, (4, 2))
    return pmform.Scenario.from_dict({
        "simulation": {"duration": duration},
        "agents": {"count": n, "radius": 0.5, "leader": 0, "box": [0.0, 0.0, 40.0, 40.0]},
        "graph": {"kind": "knn", "k": 4},
        "formation": {"shape": "grid", "spacing": 2.0, "assign": "index"},
        "control": {"mode": "blended", "team_avoidance": False},
        "obstacles": [{"x": float(x), "y": float(y), "radius": 2.0} for x, y in centers],
        "goal": {"x": 100.0, "y": 20.0},
    })


def _both(scenario: pmform.Scenario, monkeypatch: pytest.MonkeyPatch):
    """The run with the compiled substeps and step by step; how many steps the substeps
    kept, and why each call handed its last step back."""
    made, why = [], collections.Counter()
    glide, path = substeps.glide, loop._Run.glide

    def counted(*args):
        step, reason = glide(*args)
        why[reason] += 1
        return step, reason

    def kept(run):
        made.append(path(run))
        return made[-1]

    runs = []

    def stepwise(run):
        runs.append(run)

    monkeypatch.setattr(substeps, "glide", counted)
    monkeypatch.setattr(loop._Run, "glide", kept)
    fast = pmform.simulate(scenario)
    monkeypatch.setattr(loop._Run, "glide", stepwise)
    reference = pmform.simulate(scenario)
    # the clearances' lists end as they do step by step (what their next rebuild starts from)
    for name in ("obstacle_gaps", "agent_gaps"):
        a, b = getattr(made[0], name), getattr(runs[0], name)
        assert a.last == b.last, name
        for attribute in ("_built_at", "agent", "capsule", "_first", "_second"):
            if hasattr(b, attribute):
                assert np.array_equal(getattr(a, attribute), getattr(b, attribute)), name
    return fast, reference, made[0].steps_taken, why


def _assert_same(fast, reference):
    for name in ARRAYS + OPTIONAL_ARRAYS:
        a, b = getattr(fast, name), getattr(reference, name)
        assert (a is None) == (b is None), name
        if a is not None:
            assert a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True), name
    assert [dataclasses.astuple(e) for e in fast.contacts] == [
        dataclasses.astuple(e) for e in reference.contacts]
    drop = {"wall_time"}
    assert ({k: v for k, v in fast.metrics.items() if k not in drop}
            == {k: v for k, v in reference.metrics.items() if k not in drop})


def test_the_paper_run_is_the_same_and_reaches_the_goal_between_ticks(monkeypatch):
    fast, reference, kept, why = _both(PAPER, monkeypatch)
    _assert_same(fast, reference)
    assert fast.metrics["status"] == "goal_reached"
    # most steps are taken inside the calls: 4 of every 5 between ticks
    assert kept > 0.7 * fast.metrics["steps"]
    assert why[kernels.GLIDE_TICK] > 1000 and why[kernels.GLIDE_REBUILD] > 0
    # 71.52 s is not a multiple of the 0.05 s period: the call saw the goal itself
    assert why[kernels.GLIDE_GOAL] == 1


@pytest.mark.parametrize("every", [1, 3, 7])
def test_a_team_in_formation_is_the_same_whatever_it_records(monkeypatch, every):
    # 2.03 s: the last step is no control tick
    fast, reference, kept, why = _both(_grid_team(64, 2.03, record_every=every),
                                       monkeypatch)
    _assert_same(fast, reference)
    assert len(fast.t) == len(reference.t) == 203 // every + 1 + (203 % every != 0)
    assert kept > 100 and why[kernels.GLIDE_TICK] >= 30      # 40 ticks, a few of them rebuilds


def test_contacts_that_begin_between_ticks_are_the_same_episodes(monkeypatch):
    fast, reference, kept, why = _both(_form_up(60, 3.0), monkeypatch)
    _assert_same(fast, reference)
    assert len(fast.contacts) > 5
    # episodes begun inside a call: handed back at their step, begun at its time
    assert why[kernels.GLIDE_CONTACT] > 0 and kept > 0
    begins = np.array([e.begin for e in fast.contacts])
    assert np.all(np.isin(np.round(begins / 0.01), np.arange(1, 301)))


def test_walls_are_measured_and_recorded_the_same(monkeypatch):
    scenario = pmform.load_scenario(pmform.scenario.LIBRARY / "u_trap.toml")
    fast, reference, kept, _ = _both(scenario.with_overrides({"simulation.duration": 30.0}),
                                     monkeypatch)
    _assert_same(fast, reference)
    assert fast.clearance_walls is not None and np.isfinite(fast.clearance_walls).all()
    assert kept > 1000


def test_a_run_that_diverges_between_ticks_says_so_the_same(monkeypatch):
    team = pmform.Scenario.from_dict({
        "simulation": {"duration": 40.0, "control_period": 0.5},
        "agents": {"count": 4, "leader": "none", "box": [0.0, 0.0, 20.0, 20.0]},
        "graph": {"kind": "complete"},
        "control": {"alpha": 400.0, "beta": 0.0, "detection_radius": 0.0},
        "obstacles": [],
    })
    fast, reference, _, why = _both(team, monkeypatch)
    _assert_same(fast, reference)
    assert fast.metrics["status"] == "diverged"
    assert why[kernels.GLIDE_DIVERGED] == 1


def test_what_the_substeps_cannot_take_is_left_to_the_stages(monkeypatch):
    # moving obstacles and scripts have stages of their own on every step
    corridor = pmform.load_scenario(pmform.scenario.LIBRARY / "corridor.py")
    assert loop._Run(corridor).glide() is None
    moving = PAPER.with_overrides({"obstacles": [{"x": 50.0, "y": 50.0, "radius": 5.0,
                                                  "velocity": [0.1, 0.0]}]})
    assert loop._Run(moving).glide() is None
    unicycle = pmform.load_scenario(pmform.scenario.LIBRARY / "paper_unicycle.toml")
    assert loop._Run(unicycle).glide() is None
    # a world on its reference paths gives no direct steps
    for reference in ({"batch": False}, {"contacts": "callbacks"}):
        world = World([[0.0, 0.0], [5.0, 0.0]], **reference)
        world.step(0.01)
        assert world.direct_steps() is None
    world = World([[0.0, 0.0], [5.0, 0.0]])
    assert world.direct_steps() is None          # bodies still to check, as Space.step does
    world.step(0.01)
    assert world.direct_steps() is not None
    world = World([[0.0, 0.0], [1.5, 0.0]])
    world.step(0.01)
    assert world.direct_steps() is None          # touching: the arbiters are read each step
