"""Teammates as obstacles (control.team_avoidance) and the CBF safety filter
(control.safety = "cbf") in runs, each zero-contact case beside its ablation."""

from __future__ import annotations

import numpy as np
import pytest

import pmform
from pmform.core import potentials
from pmform.scenario.load import LIBRARY
from pmform.sim import kernels


def test_pairs_by_agent_lists_each_pair_both_ways():
    first, second = np.array([0, 0, 2, 1]), np.array([1, 3, 3, 2])
    start, other = kernels.pairs_by_agent(5, first, second)
    listed = {i: sorted(other[start[i]:start[i + 1]].tolist()) for i in range(5)}
    pairs = list(zip(first, second, strict=True))
    brute = {i: sorted([b for a, b in pairs if a == i] + [a for a, b in pairs if b == i])
             for i in range(5)}
    assert listed == brute


def test_team_gradient_is_eq21_with_the_other_agents_as_obstacles():
    rng = np.random.default_rng(2)
    x = rng.uniform(0, 8, (12, 2))
    radius = rng.uniform(0.3, 0.7, 12)
    first, second, _, _ = kernels.close_pairs(x, radius, 100.0)        # every pair
    _, slope = kernels.kind_callbacks("gaussian")
    got = kernels.team_gradient(x, first, second, radius, slope, np.array([100.0, 1.5, 0.0]))
    for i in range(12):                                                # brute force, NumPy
        others = np.delete(np.arange(12), i)
        want = potentials.gaussian_obstacle_gradient(x[i], x[others], radius[others],
                                                     radius[i], 100.0, 1.5)
        np.testing.assert_allclose(got[i], want, rtol=1e-10, atol=1e-12)


@pytest.fixture(scope="module")
def wedge():
    return pmform.load_scenario(LIBRARY / "wedge8.toml")


def test_the_wedge_reaches_the_goal_without_contact_and_the_reports_law_does_not(wedge):
    on = pmform.simulate(wedge)
    assert on.metrics["status"] == "goal_reached"
    assert on.contact_count() == 0 and on.metrics["min_clearance"] > 0
    off = pmform.simulate(wedge.with_overrides({"control.team_avoidance": False}))
    assert off.contact_count("agent-agent") > 20
    assert off.contact_count("agent-obstacle") == 0      # obstacles were avoided either way


@pytest.mark.parametrize("solver", ["local", "clarabel"])
def test_the_barrier_filter_alone_prevents_every_contact(wedge, solver):
    sc = wedge.with_overrides({"control.team_avoidance": False, "control.safety": "cbf",
                               "control.cbf_solver": solver})
    res = pmform.simulate(sc)
    m = res.metrics
    assert m["status"] == "goal_reached" and res.contact_count() == 0
    assert m["safety_infeasible_periods"] == 0
    assert m["safety_interventions"] > 0 and m["safety_largest_change"] > 0
    # sampled with a zero-order hold the condition holds at the sampling instants only, so h
    # may dip a little below zero: never so far that two surfaces touch (h = 4 - (2 + m)^2)
    margin = sc.data["control"]["cbf_margin"]
    assert m["safety_smallest_barrier"] > 2.0**2 - (2.0 + margin) ** 2
    assert m["safety_smallest_barrier"] > -0.05


def test_pmform_check_judges_the_barrier_gains_against_the_period(wedge):
    ok = pmform.check(wedge.with_overrides({"control.safety": "cbf"}))
    assert any("barrier" in c.name and c.holds for c in ok.conditions)
    fast = pmform.check(wedge.with_overrides({"control.safety": "cbf", "control.cbf_k0": 400.0,
                                              "control.cbf_k1": 40.0}))
    assert any("barrier" in c.name and c.holds is False for c in fast.conditions)


def test_a_formation_that_holds_feels_no_repulsion_and_a_squeezed_pair_does():
    from pmform.sim.control import FormationController

    sc = pmform.Scenario.from_dict({
        "agents": {"count": 5, "leader": "none", "box": [0, 0, 20, 20]},
        "graph": {"kind": "complete"}, "formation": {"shape": "polygon", "size": 4.0},
        "goal": {"x": 100.0, "y": 100.0}})
    controller = FormationController.from_scenario(sc)
    x = sc.offsets + np.array([50.0, 50.0])           # on the slots: gaps 2.7 m < team_range
    assert np.abs(controller.team_force(x)).max() == 0.0
    squeezed = x.copy()
    squeezed[1] = x[0] + 0.5 * (x[1] - x[0])          # agent 1 halfway to agent 0
    controller.new_state()
    force = controller.team_force(squeezed)
    away = squeezed[1] - squeezed[0]
    assert force[1] @ away > 0 and force[0] @ away < 0  # pushed apart, equal and opposite
    np.testing.assert_allclose(force[0], -force[1])


def test_a_trapped_agent_follows_the_level_set_round_the_obstacle():
    """Boundary following (control.escape): beside one circle the escape velocity is the
    circle's tangent (perpendicular to x - c, by hand), on the side toward the target."""
    from pmform.sim.control import FormationController

    sc = pmform.Scenario.from_dict({
        "agents": {"count": 1, "leader": 0, "positions": [[0.0, -0.5]]},
        "graph": {"kind": "complete"}, "formation": {"shape": "line"},
        "control": {"escape": "boundary", "escape_time": 1.0, "track_gain": 2.0},
        "obstacles": [{"x": 6.0, "y": 0.0, "radius": 3.0}],
        "goal": {"x": 40.0, "y": 0.0}})
    controller = FormationController.from_scenario(sc)
    x, v = np.array([[0.0, -0.5]]), np.zeros((1, 2))
    for t in (0.0, 0.5, 1.5):                        # standing still: trapped after 1 s
        u, _ = controller(x, v, t)
    assert controller.escaping and controller.escape.episodes == 1
    radial = (x[0] - [6.0, 0.0]) / np.hypot(*(x[0] - [6.0, 0.0]))
    direction = u[0] / np.hypot(*u[0])               # v = 0: u = k (speed * direction)
    assert abs(direction @ radial) < 1e-9            # on the level set: tangent to the circle
    assert direction[1] < 0                           # the side the goal lies on (below)
    np.testing.assert_allclose(np.hypot(*u[0]), 2.0 * sc.data["control"]["cruise_speed"])
