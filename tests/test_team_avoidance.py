"""Teammates as obstacles (control.team_avoidance) and the CBF safety filter
(control.safety = "cbf") in runs, each zero-contact case beside its ablation."""

from __future__ import annotations

import dataclasses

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


def _escape_pair(positions):
    """A leader (agent 0) and a follower whose slot is 4 m behind it, a circle of radius 3
    at (6, 0) and the goal at (40, 0)."""
    from pmform.sim.control import FormationController

    sc = pmform.Scenario.from_dict({
        "agents": {"count": 2, "leader": 0, "positions": positions},
        "graph": {"kind": "complete"},
        "formation": {"shape": "offsets", "offsets": [[0.0, 0.0], [-4.0, 0.0]]},
        "control": {"escape": "boundary", "escape_time": 1.0},
        "obstacles": [{"x": 6.0, "y": 0.0, "radius": 3.0}],
        "goal": {"x": 40.0, "y": 0.0}})
    return FormationController.from_scenario(sc)


FOLLOWER = [0.0, -0.5]
"""Standing 2 m from the circle with the circle between it and its slot (beyond it)."""


def test_a_follower_behind_a_moving_formation_is_not_trapped():
    """A follower standing still while its slot moves (the leader drives on) is being
    brought along by its law, not trapped; once the slot holds still, it is."""
    controller = _escape_pair([[16.0, 0.0], FOLLOWER])
    v = np.zeros((2, 2))
    for t in np.arange(0.0, 3.01, 0.25):                   # leader 2 m/s: slot moves
        controller(np.array([[16.0 + 2.0 * t, 0.0], FOLLOWER]), v, t)
    assert not controller.escape.following.any()
    x = np.array([[22.0, 0.0], FOLLOWER])
    for t in np.arange(3.25, 5.01, 0.25):                  # leader holds: slot holds
        controller(x, v, t)
    assert controller.escape.following[1] and not controller.escape.following[0]


def test_a_follower_leaves_the_boundary_when_its_slot_moves_on():
    controller = _escape_pair([[16.0, 0.0], FOLLOWER])
    x, v = np.array([[16.0, 0.0], FOLLOWER]), np.zeros((2, 2))
    for t in (0.0, 0.5, 1.5):
        controller(x, v, t)
    assert controller.escape.following[1]
    controller(np.array([[17.5, 0.0], FOLLOWER]), v, 1.75)      # slot moved 1.5 m > 1 m
    assert not controller.escape.following[1]


def test_an_agent_with_a_free_way_or_no_obstacle_near_is_not_trapped():
    """Standing still beyond the circle (the way to the goal does not climb its potential),
    or far from every obstacle, is no trap to follow round."""
    for leader in ([12.0, 0.0], [-30.0, 0.0]):             # past the circle; 35 m before it
        x, v = np.array([leader, [leader[0], leader[1] - 8.0]]), np.zeros((2, 2))
        controller = _escape_pair(x.tolist())
        for t in (0.0, 0.5, 1.5, 2.5):
            controller(x, v, t)
        assert not controller.escape.following[0], leader
    assert controller.escape.episodes == 0                  # far from it: the follower too


def test_closer_to_the_target_is_not_enough_to_leave_while_the_way_climbs_the_potential():
    """Bug2's leave: 1 m closer and a free direction. Pressed toward the circle, closer but
    facing it, the leader keeps following; round its side, the way to the goal is free."""
    controller = _escape_pair([[0.0, -0.5], [-4.0, -0.5]])
    v = np.zeros((2, 2))
    x = np.array([[0.0, -0.5], [-4.0, -0.5]])
    for t in (0.0, 0.5, 1.5):
        controller(x, v, t)
    assert controller.escape.following[0]
    facing = np.array([[1.5, -0.5], [-2.5, -0.5]])        # 1.5 m closer, toward the circle
    controller(facing, v, 1.75)
    assert controller.escape.following[0]
    past = np.array([[9.0, -6.0], [5.0, -6.0]])            # round its side: the way is free
    controller(past, v, 2.0)
    assert not controller.escape.following[0]


def test_a_leader_gives_up_after_escape_limit_and_the_run_stalls():
    """A leader that follows for escape_limit seconds without getting out is not trapped
    again (its target, the goal, does not move), so the stall watch ends the run. With the
    limit too short to get round u_trap's walls, it ends stalled (without the give-up rule
    the leader was trapped again after escape_time, over and over, to the 300 s limit)."""
    controller = _escape_pair([[0.0, -0.5], [-4.0, -0.5]])
    params = controller.escape.params                          # limit 1 s
    controller.escape.params = dataclasses.replace(params, time=np.ones(1),
                                                   progress=np.ones(1), limit=np.ones(1))
    x, v = np.array([[0.0, -0.5], [-4.0, -0.5]]), np.zeros((2, 2))
    for t in (0.0, 0.5, 1.5):
        controller(x, v, t)
    assert controller.escape.following[0]
    for t in np.arange(1.75, 10.0, 0.25):                  # held still: it never gets out
        controller(x, v, t)
    assert not controller.escape.following[0] and controller.escape.gave_up[0]
    res = pmform.simulate(pmform.load_scenario("u_trap").with_overrides(
        {"control.escape_limit": 10.0}))
    assert res.metrics["status"] == "stalled" and res.t[-1] < 150.0
    assert res.metrics["escape_episodes"] >= 1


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


def test_the_entry_gap_is_where_h_dot_plus_s1_h_changes_sign():
    """core.barriers.entry_gap against the nested barrier it states: at centre distance
    d = D + gap a pair closing at c has h' + s1 h = -2 d c + s1 (d² - D²) = 0, positive
    farther out and negative nearer (s1 the slower root of s² + k1 s + k0)."""
    from pmform.core.barriers import entry_gap

    for k0, k1 in ((4.0, 4.0), (1.0, 3.0), (2.0, 6.0)):
        s1 = min(np.roots([1.0, k1, k0]).real * -1)
        for c, contact in ((0.5, 1.1), (12.0, 2.1), (40.0, 1.0)):
            d = contact + entry_gap(c, contact, k0, k1)
            psi = [-2 * r * c + s1 * (r * r - contact * contact) for r in (d - 1e-6, d, d + 1e-6)]
            assert psi[0] < 0 < psi[2] and abs(psi[1]) < 1e-6 * (1 + c * d)


def test_the_filter_widens_its_range_for_a_pair_closing_fast():
    """Two agents 30 m apart driven at each other (their slots swapped, alpha 4) close at
    up to 45 m/s: with the filter's range held at cbf_range (6 m) they enter it closing
    faster than the barrier covers and touch; widened to the entry gap, they never do."""
    import pmform.sim.laws.safety as laws_safety

    sc = pmform.Scenario.from_dict({
        "simulation": {"duration": 6.0},
        "agents": {"count": 2, "radius": 0.5, "leader": "none",
                   "positions": [[0.0, 0.0], [30.0, 0.3]]},
        "graph": {"kind": "complete"},
        "formation": {"shape": "offsets", "offsets": [[30.0, 0.0], [0.0, 0.0]]},
        "control": {"mode": "blended", "team_avoidance": False, "safety": "cbf",
                    "alpha": 4.0, "beta": 0.5, "accel_limit": 20.0},
        "goal": {"x": 200.0, "y": 0.0}})
    widened = pmform.simulate(sc)
    assert widened.contact_count() == 0 and widened.metrics["min_clearance_agents"] > 0.1
    assert np.hypot(*widened.velocities.reshape(-1, 2).T).max() > 15.0
    fixed_range = laws_safety.filter_reach
    try:
        laws_safety.filter_reach = lambda c, v: (c.params.cbf_range, c.params.cbf_range)
        held = pmform.simulate(sc)
    finally:
        laws_safety.filter_reach = fixed_range
    assert held.contact_count("agent-agent") >= 1


def test_agents_started_at_random_take_the_nearest_slots_and_placed_ones_keep_theirs():
    raw = {"agents": {"count": 7, "leader": 2, "box": [0, 0, 30, 30]},
           "graph": {"kind": "knn", "k": 3}, "formation": {"shape": "grid", "spacing": 3.0}}
    index = pmform.Scenario.from_dict(raw).with_overrides({"formation.assign": "index"})
    h = index.offsets
    auto = pmform.Scenario.from_dict(raw)
    slot = pmform.formation.assign(auto.positions, h, fixed=2)
    assert not np.array_equal(slot, np.arange(7))               # the case reassigns
    np.testing.assert_array_equal(auto.offsets, h[slot])
    assert np.array_equal(auto.offsets[2], [0.0, 0.0])          # the leader keeps its slot
    keep = [{"control.team_avoidance": False},                  # the report's law
            {"agents.positions": auto.positions.tolist()},      # placed by the user
            {"agents.start": "formation"}]                      # started on the slots
    for overrides in keep:
        np.testing.assert_array_equal(auto.with_overrides(overrides).offsets, h)
    placed = auto.with_overrides({"agents.positions": auto.positions.tolist(),
                                  "formation.assign": "nearest"})
    np.testing.assert_array_equal(placed.offsets, h[slot])


def test_a_large_team_started_at_random_is_assigned_too():
    """3000 agents, beyond the exact assignment's block: the scenario's slots are
    :func:`pmform.formation.assign`'s, a permutation that keeps the leader's, and they put
    the agents far nearer their slots than index order (costs taken with both point sets
    centred, so that only the assignment counts)."""
    raw = {"agents": {"count": 3000, "radius": 0.1, "leader": 0, "box": [0, 0, 60, 60]},
           "graph": {"kind": "knn", "k": 3}, "formation": {"shape": "grid", "spacing": 1.0}}
    auto = pmform.Scenario.from_dict(raw)
    x, h = auto.positions, auto.with_overrides({"formation.assign": "index"}).offsets
    np.testing.assert_array_equal(auto.offsets, h[pmform.formation.assign(x, h, fixed=0)])
    np.testing.assert_array_equal(auto.offsets[0], h[0])

    def cost(offsets):
        return float(((x - x.mean(axis=0) - offsets + offsets.mean(axis=0)) ** 2).sum())

    assert cost(auto.offsets) < 0.1 * cost(h)


@pytest.mark.parametrize("seed", [4, 8, 9])
def test_the_wedge_forms_up_without_contact_by_assigned_slots_or_by_closing_teammates(wedge,
                                                                                       seed):
    """wedge8 with other seeds: with the slots by index and no teammate counted as detected
    (``team_horizon = 0``) agents collide while forming up (seeds 4, 8 and 9: 3, 5 and 8
    episodes); either the assigned slots or the closing teammates' detection alone, and
    both (the defaults), leave none."""
    sc = wedge.with_overrides({"simulation.seed": seed})
    neither = {"formation.assign": "index", "control.team_horizon": 0.0}
    assert pmform.simulate(sc.with_overrides(neither)).contact_count("agent-agent") > 0
    for overrides in ({}, {"formation.assign": "index"}, {"control.team_horizon": 0.0}):
        run = pmform.simulate(sc.with_overrides(overrides))
        assert run.metrics["status"] == "goal_reached" and run.contact_count() == 0, overrides


def test_flag_closing_marks_the_pairs_that_would_touch_within_the_horizon():
    """Against the plain statement over every pair: gap below the detection radius and
    below horizon times the closing speed, which must be positive."""
    rng = np.random.default_rng(4)
    x, v = rng.uniform(0, 20, (40, 2)), rng.normal(0, 3, (40, 2))
    radius = rng.uniform(0.3, 0.8, 40)
    first, second = np.triu_indices(40, k=1)
    before = np.zeros(40, dtype=bool)
    before[:3] = True                                  # set before: kept
    near, added = kernels.flag_closing(before, x, v, radius, first, second, 5.0, 1.2)
    assert added and before.sum() == 3                 # a copy, the input as it was
    every, added = kernels.flag_closing_all(before, x, v, radius, 5.0, 1.2)
    assert added
    np.testing.assert_array_equal(every, near)
    want = np.zeros(40, dtype=bool)
    want[:3] = True
    for i, j in zip(first, second, strict=True):
        d = x[i] - x[j]
        gap = np.hypot(*d) - radius[i] - radius[j]
        closing = -d @ (v[i] - v[j]) / np.hypot(*d)
        if gap < 5.0 and closing > 0 and gap < 1.2 * closing:
            want[i] = want[j] = True
    assert 3 < want.sum() < 40                          # the case has both kinds
    np.testing.assert_array_equal(near, want)


@pytest.mark.parametrize("field", [7])
def test_a_follower_coming_out_of_avoidance_does_not_run_into_a_teammate(field):
    """Random-start wedge field 7 under paper+team+escape: a follower that leaves the
    planner far behind its slot is driven by consensus at 11-14 m/s into a teammate still
    avoiding (one episode with ``team_horizon = 0``); counted as detected, the pair plans
    and does not touch."""
    from pmform.fields import FieldSpec, random_field

    from pmform.sweeps.compare import method_overrides

    sc = random_field(field, FieldSpec(team="wedge", starts="random")).with_overrides(
        method_overrides("paper+team+escape"))
    assert pmform.simulate(sc.with_overrides({"control.team_horizon": 0.0})).contact_count(
        "agent-agent") > 0
    run = pmform.simulate(sc)
    assert run.metrics["status"] == "goal_reached" and run.contact_count() == 0
