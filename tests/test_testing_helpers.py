"""pmform.testing: every assertion passes on a run that satisfies it and fails, with the
documented message, on one that does not."""

import re

import numpy as np
import pytest

import pmform
from pmform.core.contacts import ContactEpisode
from pmform.testing import (
    assert_formation_holds,
    assert_min_clearance,
    assert_no_contacts,
    assert_reaches_goal,
    describe_episode,
)

PAPER = pmform.load_scenario(pmform.PAPER_SCENARIO)


@pytest.fixture(scope="module")
def good():
    """The report's case: goal reached in formation, no contact, clearance about 2.2 m."""
    return pmform.simulate(PAPER)


@pytest.fixture(scope="module")
def bad():
    """Avoidance off and too little time: obstacle contacts, goal not reached."""
    return pmform.simulate(PAPER.with_overrides({"control.detection_radius": 0.0,
                                                 "simulation.duration": 40.0}))


def failure(assertion, *args, **kwargs) -> str:
    with pytest.raises(AssertionError) as info:
        assertion(*args, **kwargs)
    return str(info.value)


EPISODE_LINE = re.compile(r"  t = \d+\.\d\d-(\d+\.\d\d s|ongoing)  agent \d+ - obstacle \d+  "
                          r"depth \d+\.\d{3} m  at \(-?\d+\.\d\d, -?\d+\.\d\d\)$")


def test_assert_no_contacts(good, bad):
    assert_no_contacts(good)
    assert_no_contacts(good, kind="agent-obstacle")
    assert_no_contacts(bad, kind="agent-wall")                   # there is no wall
    message = failure(assert_no_contacts, bad, kind="agent-obstacle")
    lines = message.splitlines()
    count = bad.contact_count("agent-obstacle")
    plural = "episode" if count == 1 else "episodes"
    assert lines[0] == f"{count} agent-obstacle contact {plural}, expected none:"
    assert all(EPISODE_LINE.match(line) for line in lines[1:min(count, 5) + 1])
    first = min(bad.contacts, key=lambda c: c.begin)
    assert lines[1] == "  " + describe_episode(first)
    with pytest.raises(ValueError, match="kind 'agent-cat'"):
        assert_no_contacts(good, kind="agent-cat")


def test_assert_no_contacts_lists_only_the_first_few(good):
    many = [ContactEpisode("agent-agent", 0, 1, begin=float(k), end=k + 0.5, x=1.0, y=2.0,
                           max_depth=0.001 * k) for k in range(7, 0, -1)]
    crowded = pmform.Result(scenario=good.scenario, t=good.t, positions=good.positions,
                            velocities=good.velocities, modes=good.modes,
                            formation_error=good.formation_error,
                            clearance_obstacle=good.clearance_obstacle,
                            clearance_agents=good.clearance_agents, contacts=many)
    lines = failure(assert_no_contacts, crowded, show=3).splitlines()
    assert lines == ["7 contact episodes, expected none:",
                     "  t = 1.00-1.50 s  agent 0 - agent 1  depth 0.001 m  at (1.00, 2.00)",
                     "  t = 2.00-2.50 s  agent 0 - agent 1  depth 0.002 m  at (1.00, 2.00)",
                     "  t = 3.00-3.50 s  agent 0 - agent 1  depth 0.003 m  at (1.00, 2.00)",
                     "  (and 4 more)"]
    assert_no_contacts(crowded, kind="agent-obstacle")


def test_assert_reaches_goal(good, bad):
    arrived = good.metrics["time_to_goal"]
    assert_reaches_goal(good)
    assert_reaches_goal(good, within=arrived + 1.0)
    assert failure(assert_reaches_goal, good, within=arrived - 1.0) == (
        f"goal reached at t = {arrived:.2f} s, later than within = {arrived - 1.0:g} s")
    message = failure(assert_reaches_goal, bad)
    assert message.startswith('goal not reached: the run ended "finished" at t = 40.00 s '
                              "(reached simulation.duration); the formation reference ended ")
    assert message.endswith(f"{bad.metrics['final_goal_distance']:.2f} m from the target "
                            "(100, 100)")


def test_assert_formation_holds(good):
    worst = int(np.argmax(good.formation_error))
    assert good.formation_error[worst] > 1.0                     # it bends round the obstacle
    assert_formation_holds(good, tol=good.formation_error[worst] + 1e-9)
    assert_formation_holds(good, after=good.t[-1])               # in formation at the goal
    message = failure(assert_formation_holds, good, after=0.0, tol=1.0)
    above = int(np.count_nonzero(good.formation_error > 1.0))
    assert message == (f"formation error {good.formation_error[worst]:.3f} m at "
                       f"t = {good.t[worst]:.2f} s, above tol = 1 m (after t = 0 s; {above} "
                       f"of {len(good.t)} samples above tol)")
    assert failure(assert_formation_holds, good, after=1e4).startswith(
        "no samples at or after t = 10000 s: the run ended at t = ")


def test_assert_min_clearance(good, bad):
    clearance = good.metrics["min_clearance_obstacle"]
    assert 1.0 < clearance < 3.0
    assert_min_clearance(good, at_least=1.0)
    assert_min_clearance(good, at_least=clearance - 1e-9, kind="agent-obstacle")
    message = failure(assert_min_clearance, good, at_least=3.0, kind="agent-obstacle")
    k = int(np.argmin(good.clearance_obstacle))
    gaps = (np.linalg.norm(good.positions[k] - PAPER.obstacle_centers[0], axis=1)
            - PAPER.radius - PAPER.obstacle_radii[0])
    assert message == (f"clearance {clearance:.3f} m (agent-obstacle) near t = "
                       f"{good.t[k]:.2f} s, expected at least 3 m; closest then: agent "
                       f"{int(np.argmin(gaps))} - obstacle 0")
    assert re.match(r"clearance -\d\.\d{3} m \(agent-obstacle\) near t = \d+\.\d\d s, "
                    r"expected at least 0 m; closest then: agent \d - obstacle 0$",
                    failure(assert_min_clearance, bad))
    assert "(agent-agent)" in failure(assert_min_clearance, good, at_least=4.5,
                                      kind="agent-agent")
    with pytest.raises(ValueError, match="clearance_horizon"):
        assert_min_clearance(good, at_least=6.0)
