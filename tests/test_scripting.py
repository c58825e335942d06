"""Scripts (events, hooks, custom controllers), moving obstacles and walls, against outcomes
worked out by hand: when avoidance may start, what the formation error is measured against,
how many contact episodes a collision makes, and the wall potential against finite
differences."""

import math

import numpy as np
import pytest

import pmform
from pmform import formation
from pmform.core.modes import AVOIDING, CUSTOM, LEADER
from pmform.core.potentials import (
    PotentialParams,
    nearest_wall_points,
    obstacle_gradient,
    obstacle_potential,
    wall_distance,
    wall_gradient,
    wall_potential,
)
from pmform.scenario import ScenarioError
from pmform.sim.events import (
    AddObstacle,
    Event,
    MoveObstacle,
    RemoveObstacle,
    SetFormation,
    SetGains,
    SetGoal,
)
from pmform.sim.script import Controller, Script

# ----------------------------------------------------------------------------- wall potential

WALL_STARTS = np.array([[0.0, 0.0], [5.0, 5.0], [-3.0, 4.0]])
WALL_ENDS = np.array([[4.0, 0.0], [5.0, 9.0], [-1.0, 7.0]])
WALL_RADII = np.array([0.3, 0.5, 0.2])


def finite_difference(f, p, h=1e-6):
    return np.stack([(f(p + e) - f(p - e)) / (2 * h) for e in np.eye(2) * h], axis=-1)


@pytest.mark.parametrize("kind", ["gaussian", "classical"])
def test_wall_gradient_matches_finite_differences(kind):
    rng = np.random.default_rng(5)
    p = rng.uniform(-3.0, 8.0, (40, 2))
    radius = rng.uniform(0.2, 0.6, 40)
    params = PotentialParams(kind=kind, sigma=2.0, rho0=4.0, w2=3.0, eta=2.0)
    clear = (wall_distance(p, WALL_STARTS, WALL_ENDS, WALL_RADII, radius) > 0.05).all(axis=1)
    p, radius = p[clear], radius[clear]
    grad = wall_gradient(p, WALL_STARTS, WALL_ENDS, WALL_RADII, radius, params)
    fd = finite_difference(
        lambda q: wall_potential(q, WALL_STARTS, WALL_ENDS, WALL_RADII, radius, params), p)
    assert np.abs(grad).max() > 1e-3                    # the points feel the walls
    np.testing.assert_allclose(grad, fd, rtol=1e-5, atol=1e-8)


@pytest.mark.parametrize("kind", ["gaussian", "classical"])
def test_a_wall_acts_like_a_circle_at_its_nearest_point(kind):
    params = PotentialParams(kind=kind, sigma=1.5, rho0=3.0)
    p = np.array([[2.0, 2.5], [-1.0, -1.0], [6.0, 0.5]])       # beside, before, after wall 0
    nearest = nearest_wall_points(p, WALL_STARTS[:1], WALL_ENDS[:1])[:, 0]
    assert nearest.tolist() == [[2.0, 0.0], [0.0, 0.0], [4.0, 0.0]]
    for point, q in zip(p, nearest, strict=True):
        wall = wall_potential(point, WALL_STARTS[:1], WALL_ENDS[:1], [0.3], 0.5, params)
        circle = obstacle_potential(point, [q], [0.3], 0.5, params)
        assert wall == pytest.approx(circle, rel=1e-12)
        np.testing.assert_allclose(
            wall_gradient(point, WALL_STARTS[:1], WALL_ENDS[:1], [0.3], 0.5, params),
            obstacle_gradient(point, [q], [0.3], 0.5, params), rtol=1e-12)


# ----------------------------------------------------------------------------- events

def lone_leader(duration=20.0, obstacles=(), **script):
    """One leader cruising from the origin along +x to (80, 0) at 2 m/s."""
    raw = {"simulation": {"duration": duration},
           "agents": {"count": 1, "leader": 0, "positions": [[0.0, 0.0]]},
           "graph": {"kind": "complete"}, "formation": {"shape": "line"},
           "obstacles": list(obstacles), "goal": {"x": 80.0, "y": 0.0}}
    return pmform.Scenario.from_dict(raw, script=Script(**script) if script else None)


def avoiding_times(res):
    return res.t[(res.modes == AVOIDING).any(axis=1)]


def test_an_obstacle_added_on_the_path_at_5_s_causes_avoidance_after_5_s_and_not_before():
    # surface of the obstacle at x = 15: detected (10 m) once the leader passes x = 4, at
    # about t = 2.6 s; added at t = 5 s, when the leader is already inside that range.
    obstacle = {"x": 18.0, "y": 0.5, "radius": 3.0}
    present = pmform.simulate(lone_leader(obstacles=[obstacle]))
    assert avoiding_times(present).min() < 4.0               # the same obstacle from t = 0

    added = pmform.simulate(lone_leader(events=[
        Event(at=5.0, do=AddObstacle(obstacle["x"], obstacle["y"], obstacle["radius"]))]))
    times = avoiding_times(added)
    assert times.size and times.min() > 5.0                  # not before t = 5
    assert times.min() <= 5.0 + 0.05 + 0.01                  # the first control tick after
    assert added.contact_count() == 0
    # the added obstacle is numbered after the scenario's (none here) and recorded from t = 5
    assert added.obstacle_radii.tolist() == [3.0]
    before = added.t < 5.0
    assert np.isnan(added.obstacle_positions[before]).all()
    assert (added.obstacle_positions[added.t > 5.0] == [18.0, 0.5]).all()


def free_square(duration, **script):
    raw = {"simulation": {"duration": duration, "control_period": 0.01},
           "agents": {"count": 4, "leader": "none",
                      "positions": [[0, 0], [6, 0], [6, 6], [0, 6]]},
           "graph": {"kind": "complete"}, "formation": {"shape": "rectangle", "size": [6, 6]},
           "goal": {"x": 1000.0, "y": 0.0}}
    return pmform.Scenario.from_dict(raw, script=Script(**script))


def test_a_formation_change_event_changes_the_formation_errors_reference():
    # a column along y whose slots the square's corners reach without crossing paths
    column = dict(shape="line", spacing=4.0, rotation=90.0)
    sc = free_square(30.0, events=[Event(at=10.0, do=SetFormation(**column))])
    res = pmform.simulate(sc)
    line = formation.offsets("line", 4, spacing=4.0, rotation=math.radians(90.0))
    before, after = res.t <= 10.0, res.t > 10.0
    assert res.formation_error[before].max() < 1e-9            # they start in the square
    np.testing.assert_allclose(res.formation_error[before],
                               formation.formation_error(res.positions[before], sc.offsets))
    np.testing.assert_allclose(res.formation_error[after],
                               formation.formation_error(res.positions[after], line))
    assert res.formation_error[after][0] > 1.0                 # the square is far from a line
    assert res.formation_error[-1] < 1e-3                      # which they then form
    assert res.contact_count() == 0


def test_a_formation_change_may_assign_the_new_slots_by_where_agents_are():
    """assign="nearest": the line's slots are :func:`pmform.formation.assign`'s at the
    positions of the tick the event fires at (t = 10 s); by index the team would cross."""
    line = dict(shape="line", spacing=4.0, rotation=180.0)
    by_index = formation.offsets("line", 4, spacing=4.0, rotation=math.radians(180.0))
    sc = free_square(30.0, events=[Event(at=10.0, do=SetFormation(**line, assign="nearest"))])
    res = pmform.simulate(sc)
    fired = int(np.flatnonzero(np.isclose(res.t, 10.0))[0])
    slot = formation.assign(res.positions[fired], by_index)
    assert not np.array_equal(slot, np.arange(4))              # the case reassigns
    after = res.t > 10.0
    np.testing.assert_allclose(res.formation_error[after],
                               formation.formation_error(res.positions[after], by_index[slot]))
    assert res.formation_error[-1] < 1e-3 and res.contact_count() == 0


def test_a_condition_event_fires_once_when_it_first_holds_and_the_goal_moves():
    seen = []

    def far_enough(view):
        seen.append(view.t)
        return view.positions[0, 0] > 20.0

    sc = lone_leader(60.0, events=[Event(when=far_enough, do=SetGoal(x=40.0, y=20.0))])
    res = pmform.simulate(sc)
    assert res.metrics["status"] == "goal_reached"
    assert np.linalg.norm(res.positions[-1, 0] - [40.0, 20.0]) < 1.0
    fired = seen[-1]
    assert 9.0 < fired < 12.0 and seen == sorted(seen)       # asked every tick until true
    k = res.t.searchsorted(fired)
    assert res.positions[k - 1, 0, 0] <= 20.0 + 0.05 * 2.0 + 1e-9
    assert res.metrics["final_goal_distance"] < 1.0          # measured to the new target


def test_obstacles_moved_and_removed_by_events_leave_the_world_too():
    # an obstacle on the leader's path is moved away at t = 1 and another removed at t = 2:
    # no avoidance and no contact where they stood at the start
    sc = lone_leader(30.0, obstacles=[{"x": 12.0, "y": 0.0, "radius": 2.0},
                                      {"x": 30.0, "y": 0.0, "radius": 2.0}],
                     events=[Event(at=1.0, do=MoveObstacle(0, 12.0, 40.0)),
                             Event(at=2.0, do=RemoveObstacle(1))])
    res = pmform.simulate(sc)
    assert res.contact_count() == 0 and avoiding_times(res).max() < 2.0
    assert res.positions[-1, 0, 0] > 40.0
    late = res.t > 2.0
    assert (res.obstacle_positions[late, 0] == [12.0, 40.0]).all()
    assert np.isnan(res.obstacle_positions[late, 1]).all()


def test_a_gain_event_takes_effect_at_its_tick():
    # detection off from t = 0 to 5 s, then the report's 10 m: avoidance only afterwards
    sc = lone_leader(20.0, obstacles=[{"x": 15.0, "y": 0.5, "radius": 2.0}],
                     events=[Event(at=0.0, do=SetGains(detection_radius=0.0)),
                             Event(at=5.0, do=SetGains(detection_radius=10.0))])
    times = avoiding_times(pmform.simulate(sc))
    assert times.size and times.min() > 5.0


# ----------------------------------------------------------------------------- moving obstacles

def stationary_agent(detection_radius):
    """A lone agent (no leader, so no law moves it) and an obstacle driven at it at 1 m/s."""
    return pmform.Scenario.from_dict({
        "simulation": {"duration": 25.0},
        "agents": {"count": 1, "leader": "none", "positions": [[0.0, 0.0]]},
        "graph": {"kind": "complete"}, "formation": {"shape": "line"},
        "control": {"detection_radius": detection_radius},
        "obstacles": [{"x": 20.0, "y": 0.0, "radius": 2.0, "velocity": [-1.0, 0.0]}],
        "goal": {"x": 0.0, "y": -200.0}})


def test_a_moving_obstacle_driven_into_a_stationary_agent_touches_it_exactly_once():
    res = pmform.simulate(stationary_agent(0.0))
    (episode,) = res.contacts
    assert (episode.kind, episode.a, episode.b) == ("agent-obstacle", 0, 0)
    # surfaces 17 m apart closing at 1 m/s
    assert episode.begin == pytest.approx(17.0, abs=0.02)
    assert episode.x == pytest.approx(1.0, abs=0.02)         # on the agent's surface
    # before the hit the agent did not move; afterwards it was knocked away in -x
    assert (res.positions[res.t < 16.9] == 0.0).all()
    assert res.positions[-1, 0, 0] < -1.0
    # the obstacle went where its velocity takes it
    np.testing.assert_allclose(res.obstacle_positions[:, 0, 0], 20.0 - res.t, atol=1e-9)


def test_with_avoidance_on_the_agent_gets_out_of_the_way():
    res = pmform.simulate(stationary_agent(10.0))
    assert res.contact_count() == 0
    assert res.metrics["min_clearance_obstacle"] > 0
    assert (res.modes == AVOIDING).any()


def test_an_obstacle_on_a_path_visits_its_waypoints():
    sc = pmform.Scenario.from_dict({
        "simulation": {"duration": 6.0},
        "agents": {"count": 1, "leader": "none", "positions": [[-50.0, -50.0]]},
        "graph": {"kind": "complete"},
        "obstacles": [{"x": 0.0, "y": 0.0, "radius": 1.0, "path": [[2.0, 4.0, 0.0],
                                                                  [4.0, 4.0, 3.0]]}],
        "goal": {"x": 100.0, "y": 100.0}})
    res = pmform.simulate(sc)
    at = {t: res.obstacle_positions[res.t.searchsorted(t - 1e-9), 0] for t in (1, 2, 3, 4, 6)}
    np.testing.assert_allclose([at[1], at[2], at[3], at[4], at[6]],
                               [[2, 0], [4, 0], [4, 1.5], [4, 3], [4, 3]], atol=1e-9)


# ----------------------------------------------------------------------------- controllers

def trio(**script):
    return pmform.Scenario.from_dict({
        "simulation": {"duration": 6.0, "elasticity": 0.0},
        "agents": {"count": 3, "leader": 0, "positions": [[0.0, 0.0], [0.0, 5.0], [0.0, -5.0]]},
        "graph": {"kind": "complete"}, "formation": {"shape": "wedge"},
        "walls": [{"a": [6.0, -20.0], "b": [6.0, 20.0], "radius": 0.5}],
        "goal": {"x": -80.0, "y": 0.0}}, script=Script(**script))


def test_a_custom_controller_returning_zero_leaves_the_agents_at_rest():
    res = pmform.simulate(trio(controllers=[lambda state, t: np.zeros((state.n_agents, 2))]))
    assert (res.positions == res.positions[0]).all() and (res.velocities == 0).all()
    assert (res.modes == CUSTOM).all()
    assert res.contact_count() == 0


def test_a_custom_controller_pushing_one_agent_into_a_wall_makes_an_agent_wall_episode():
    push = Controller(lambda state, t: np.array([[2.0, 0.0]]), agents=[1])
    res = pmform.simulate(trio(controllers=[push]))
    walls = [c for c in res.contacts if c.kind == "agent-wall"]
    assert len(walls) == 1 and (walls[0].a, walls[0].b) == (1, 0)
    # surface distance 6 - 0.5 - 1 = 4.5 m at 2 m/s^2: t = sqrt(4.5) s
    assert walls[0].begin == pytest.approx(math.sqrt(4.5), abs=0.02)
    assert walls[0].x == pytest.approx(5.5, abs=0.05)           # one step at 4.2 m/s
    assert res.contact_count("agent-wall") == 1 == res.metrics["contacts_agent_wall"]
    assert res.metrics["min_clearance_walls"] < 0.01
    assert (res.modes[1:, 1] == CUSTOM).all() and (res.modes[:, 0] != CUSTOM).all()
    assert res.modes[-1, 0] == LEADER                          # the rest kept their law


def test_a_wrapper_sees_the_built_in_law_and_passing_it_on_changes_nothing():
    plain = pmform.simulate(trio())
    seen = []

    def identity(state, t):
        seen.append(state.accelerations.copy())
        return state.accelerations

    wrapped = pmform.simulate(trio(controllers=[Controller(identity, wrap=True)]))
    assert np.array_equal(wrapped.positions, plain.positions)
    assert np.array_equal(wrapped.modes, plain.modes)
    assert np.abs(seen[1]).max() > 0


def test_a_hook_sees_a_read_only_view_and_can_stop_the_run():
    calls = []

    def watch(view):
        calls.append(view.step)
        with pytest.raises(ValueError):
            view.positions[0, 0] = 1.0
        if view.t >= 2.0:
            view.stop("seen enough")

    res = pmform.simulate(lone_leader(hooks=[watch]))
    assert res.metrics["status"] == "stopped" and "seen enough" in res.metrics["reason"]
    assert res.t[-1] == pytest.approx(2.0)
    assert calls == list(range(1, len(calls) + 1))            # after every physics step


# ----------------------------------------------------------------------------- validation

@pytest.mark.parametrize("script, path, expected", [
    (dict(events=[Event(at=1.0, do=RemoveObstacle(3))]), "script.events.0.do.index",
     "an obstacle present"),
    (dict(events=[Event(at=1.0, do=AddObstacle(1.0, 2.0, -1.0))]), "script.events.0.do.radius",
     "a positive distance"),
    (dict(events=[Event(at=1.0, do=SetFormation(shape="hexagon"))]),
     "script.events.0.do.shape", "one of rectangle"),
    (dict(events=[Event(at=1.0, do=[SetGoal(x=5.0), SetGains(betta=1.0)])]),
     "script.events.0.do.1.betta", "one of the keys"),
    (dict(events=[Event(do=SetGoal(x=5.0))]), "script.events.0", "exactly one of at= or when="),
    (dict(events=[Event(at=-1.0, do=SetGoal(x=5.0))]), "script.events.0.at", "a time >= 0"),
    (dict(controllers=[Controller(np.zeros, agents=[5])]), "script.controllers.0.agents",
     "agent indices 0..0"),
    (dict(hooks=[42]), "script.hooks.0", "on_step"),
])
def test_script_errors_name_the_field(script, path, expected):
    with pytest.raises(ScenarioError) as info:
        lone_leader(**script)
    assert f": {path} = " in str(info.value) and expected in str(info.value)


def test_an_event_may_use_an_obstacle_only_after_adding_it():
    lone_leader(events=[Event(at=1.0, do=AddObstacle(50.0, 9.0, 1.0)),
                        Event(at=2.0, do=RemoveObstacle(0))])
    with pytest.raises(ScenarioError, match="script.events.0.do.index"):
        lone_leader(events=[Event(at=1.0, do=RemoveObstacle(0)),
                            Event(at=2.0, do=AddObstacle(50.0, 9.0, 1.0))])
    with pytest.raises(ScenarioError, match="standing obstacle"):
        stationary_agent(0.0).with_script(Script(events=[Event(at=1, do=MoveObstacle(0, 1, 1))]))


def test_walls_and_motion_are_validated_like_the_rest(tmp_path):
    bad = {"walls": [{"a": [1, 1], "b": [1, 1]}]}
    with pytest.raises(ScenarioError, match=r"walls.0.b = \[1, 1\]: expected a point other"):
        pmform.Scenario.from_dict(bad)
    with pytest.raises(ScenarioError, match="obstacles.0.path"):
        pmform.Scenario.from_dict({"obstacles": [{"x": 50, "y": 50, "radius": 1,
                                                  "path": [[2, 0, 0], [1, 5, 5]]}]})
    with pytest.raises(ScenarioError, match="agents.positions.0.*clear of wall 0"):
        pmform.Scenario.from_dict({"agents": {"positions": [[0, 0], [9, 9], [5, 9], [9, 5]]},
                                   "walls": [{"a": [-5, 0.5], "b": [5, 0.5]}]})


def test_a_python_scenario_file_reports_errors_as_its_own(tmp_path):
    file = tmp_path / "mine.py"
    file.write_text("import pmform\nfrom pmform.sim.events import Event, RemoveObstacle\n"
                    "from pmform.sim.script import Script\n"
                    "def scenario():\n"
                    "    return pmform.Scenario.from_dict({}, script=Script(events=[\n"
                    "        Event(at=1.0, do=RemoveObstacle(0))]))\n")
    with pytest.raises(ScenarioError, match=f"^{file}: script.events.0.do.index"):
        pmform.load_scenario(file)


# ----------------------------------------------------------------------------- run folders

def test_a_scripted_run_folder_holds_the_data_and_names_the_script(tmp_path):
    file = tmp_path / "crossing.py"
    file.write_text(
        "import pmform\nfrom pmform.sim.events import Event, SetGoal\n"
        "from pmform.sim.script import Script\n"
        "def scenario():\n"
        "    return pmform.Scenario.from_dict({'simulation': {'duration': 5.0},\n"
        "        'obstacles': [{'x': 40, 'y': 40, 'radius': 2, 'velocity': [0, -1]}]},\n"
        "        script=Script(events=[Event(at=1.0, do=SetGoal(x=90.0))]))\n")
    sc = pmform.load_scenario(file)
    res = pmform.simulate(sc)
    assert res.metrics["script"] == str(file)
    folder = res.save(tmp_path / "run", plots=False)
    text = (folder / "scenario.toml").read_text()
    assert text.startswith(f"# Data part of the scripted scenario {file} (1 event, 0 hooks, "
                           "0 controllers)")
    back = pmform.Result.load(folder)
    assert back.scenario.script is None and back.scenario.data == sc.data
    np.testing.assert_array_equal(back.obstacle_positions, res.obstacle_positions)
    assert back.obstacle_positions[-1, 0].tolist() == pytest.approx([40.0, 35.0])
    assert back.clearance_walls is None and back.metrics == res.metrics


def test_a_scenario_without_moving_obstacles_records_no_obstacle_positions():
    res = pmform.simulate(lone_leader(5.0, obstacles=[{"x": 40.0, "y": 9.0, "radius": 1.0}]))
    assert res.obstacle_positions is None and res.obstacle_radii is None
    assert res.clearance_walls is None and res.metrics["min_clearance_walls"] is None
    assert math.isfinite(res.metrics["min_clearance"])
