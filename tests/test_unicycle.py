"""Unicycle robots (``agents.model = "unicycle"``): the point ahead against its oracles.

* the point ahead of a robot moves as a pymunk point mass under the same input (the
  reference implementation), and as the closed form of the discrete double integrator,
  within the derived bound of the continuous one (``|u| t dt / 2``);
* the step-exact law (eq. U2, U3) tends to the continuous near-identity law of the notes
  (``v' = u·e + l ω²``, ``ω' = (u·n - v ω) / l``) at first order in ``dt``;
* the exact-tracking speed (eq. U5) is the brute-force minimum over directions of the
  largest speed within the wheel limit; below it a command is met exactly, above it the
  point keeps the commanded direction and at least that speed (eq. U6);
* in a whole run the bodies never slip sideways (their displacement over each step, read
  from pymunk's positions, is along the heading they had) and no wheel exceeds its limit;
* the CBF filter, given the disc of radius ``R + l`` around the point ahead, keeps the
  bodies apart.
"""

import dataclasses

import numpy as np
import pytest

import pmform
from pmform.core import unicycle
from pmform.core.unicycle import UnicycleParams, exact_tracking_speed
from pmform.output.render.frames import FrameRenderer, heading_segments
from pmform.scenario import LIBRARY
from pmform.sim.world import World
from pmform.testing import assert_within_limits

DT = 0.01
LOOKAHEAD = 0.5
WIDE_OPEN = UnicycleParams(LOOKAHEAD, 1.6, np.inf)


def robots(n, rng, params=WIDE_OPEN, speeds=None):
    """``n`` robots far apart with random headings (and forward speeds ``speeds``)."""
    x = np.stack([np.arange(n) * 50.0, np.zeros(n)], axis=1)
    heading = rng.uniform(-np.pi, np.pi, n)
    v = None if speeds is None else speeds[:, None] * np.stack([np.cos(heading),
                                                                np.sin(heading)], axis=1)
    world = World(x, v, radius=1.0, mass=rng.uniform(0.5, 2.0, n), unicycle=params,
                  headings=heading, dt=DT)
    world.state()
    return world


def test_point_ahead_moves_as_a_pymunk_point_mass():
    rng = np.random.default_rng(1)
    world = robots(5, rng)
    start, _ = world.control_points()
    mass = World(start, radius=1.0, mass=world.mass)
    for step in range(1500):
        if step % 5 == 0:                                       # held for a control period
            u = rng.normal(0.0, 0.5, (5, 2))
            world.apply_accelerations(u)
            mass.apply_accelerations(u)
        world.step(DT)
        mass.step(DT)
        world.state()
        p, q = world.control_points()
        x, v = mass.state()
        assert np.abs(p - x).max() < 1e-8 and np.abs(q - v).max() < 1e-9, step


def test_point_ahead_tracks_the_closed_form_within_the_derived_bound():
    """From rest under a constant u, pymunk's point mass is at ``p0 + u t (t - dt) / 2``;
    the continuous double integrator at ``p0 + u t² / 2``, ``|u| t dt / 2`` away."""
    rng = np.random.default_rng(2)
    world = robots(4, rng)
    p0, _ = world.control_points()
    u = rng.normal(0.0, 0.3, (4, 2))
    world.apply_accelerations(u)
    worst = 0.0
    for k in range(1, 1001):
        world.step(DT)
        world.state()
        p, _ = world.control_points()
        t = k * DT
        assert np.abs(p - (p0 + u * t * (t - DT) / 2)).max() < 1e-8
        gap = np.linalg.norm(p - (p0 + u * t * t / 2), axis=1)
        bound = np.linalg.norm(u, axis=1) * t * DT / 2
        assert np.all(gap <= bound + 1e-8)
        worst = max(worst, float((gap / bound).max()))
    assert worst > 0.99                                          # the bound is tight


@pytest.mark.parametrize("theta, v, w, ux, uy", [(0.3, 1.2, 0.4, 0.5, -0.2),
                                                  (2.5, -0.7, -1.1, -0.3, 0.8)])
def test_step_law_tends_to_the_continuous_near_identity_law(theta, v, w, ux, uy):
    """The accelerations implied by eq. U2-U3 over one step against ``v' = u·e + l ω²``,
    ``ω' = (u·n - v ω) / l`` (the transformation of Lawton, Beard & Young): the error halves
    with the step."""
    e, n = np.array([np.cos(theta), np.sin(theta)]), np.array([-np.sin(theta), np.cos(theta)])
    u = np.array([ux, uy])
    want = np.array([u @ e + LOOKAHEAD * w * w, (u @ n - v * w) / LOOKAHEAD])
    errors = []
    for dt in (1e-2, 5e-3, 2.5e-3):
        after = theta + w * dt
        c1, s1 = np.cos(after), np.sin(after)
        q = np.array(unicycle.point_velocity(v, e[0], e[1], c1, s1, LOOKAHEAD, dt)) + u * dt
        v1, w1 = unicycle.step_velocities(dt * (q @ [c1, s1]), dt * (q @ [-s1, c1]),
                                          LOOKAHEAD, dt)
        errors.append(np.abs(np.array([v1 - v, w1 - w]) / dt - want).max())
    assert errors[0] < 0.05
    assert 1.8 < errors[0] / errors[1] < 2.2 and 1.8 < errors[1] / errors[2] < 2.2


@pytest.mark.parametrize("ahead, b, s", [(0.5, 1.6, 4.0), (0.05, 0.16, 0.22), (2.0, 0.5, 1.0)])
def test_exact_tracking_speed_is_the_slowest_direction_at_the_limit(ahead, b, s):
    """Brute force over the directions of p' in the body frame, ``(v, l ω)``: the largest
    speed with both wheels within s is ``s / (|cos φ| + b |sin φ| / (2 l))``."""
    phi = np.linspace(0.0, 2 * np.pi, 200_001)
    largest = s / (np.abs(np.cos(phi)) + b * np.abs(np.sin(phi)) / (2 * ahead))
    assert exact_tracking_speed(ahead, b, s) == pytest.approx(largest.min(), rel=1e-9)
    v, w = largest * np.cos(phi), largest * np.sin(phi) / ahead
    right, left = unicycle.wheel_speeds(v, w, b)
    assert np.allclose(np.maximum(np.abs(right), np.abs(left)), s)


def test_commands_below_the_exact_speed_are_met_and_above_it_keep_direction_and_speed():
    """One step of many robots with random headings, speeds and inputs: a wanted point
    velocity below eq. U5 is reached exactly; above it, the reached one points the same way
    (within the turn of one step, ``|q| dt / l`` rad: the scaled eq. U3 is linear in the
    command only to first order in dt) and is at least as fast as eq. U5 less the step's
    shortening of the forward motion in eq. U3, ``l ω² dt / 2`` with the fastest turn
    ``ω = 2 s / b``; no wheel exceeds the limit (eq. U6)."""
    rng = np.random.default_rng(3)
    n, params = 400, UnicycleParams(LOOKAHEAD, 1.6, 4.0)
    rho = params.exact_speed
    world = robots(n, rng, params, speeds=rng.uniform(-1.0, 1.0, n))
    _, q = world.control_points()
    u = rng.normal(0.0, 1.0, (n, 2)) * rng.choice([5.0, 100.0, 400.0], (n, 1))
    world.apply_accelerations(u)
    world.step(DT)
    world.state()
    _, reached = world.control_points()
    wanted = q + u * DT
    speed = np.linalg.norm(wanted, axis=1)
    below, above = speed < 0.95 * rho, speed > rho
    assert below.sum() > 50 and above.sum() > 50
    assert np.abs(reached[below] - wanted[below]).max() < 1e-9
    cos = (reached[above] * wanted[above]).sum(axis=1) / (
        np.linalg.norm(reached[above], axis=1) * speed[above])
    angle = np.arccos(np.minimum(cos, 1.0))
    assert np.all(angle <= speed[above] * DT / LOOKAHEAD)
    shortening = LOOKAHEAD * (2 * 4.0 / 1.6) ** 2 * DT / 2
    assert np.linalg.norm(reached[above], axis=1).min() >= rho - shortening
    assert np.abs(world.wheel_speeds).max() <= 4.0 + 1e-12


@pytest.fixture(scope="module")
def paper_run():
    scenario = pmform.load_scenario(LIBRARY / "paper_unicycle.toml")
    return pmform.simulate(scenario.with_overrides({"simulation.record_every": 1}))


def test_bodies_never_slip_sideways_and_wheels_keep_their_limits(paper_run):
    """From pymunk's recorded positions: over every step a body moves along the heading it
    had, by its recorded speed (the mean of its wheels); its heading turns by the wheels'
    difference over the wheelbase. Stated tolerance: 1e-8 m/s sideways."""
    res = paper_run
    agents = res.scenario.data["agents"]
    assert res.metrics["reached_goal"] and res.contact_count() == 0
    dt = np.diff(res.t)[:, None]
    step = np.diff(res.positions, axis=0)
    theta = res.headings[:-1]
    lateral = (-step[..., 0] * np.sin(theta) + step[..., 1] * np.cos(theta)) / dt
    forward = (step[..., 0] * np.cos(theta) + step[..., 1] * np.sin(theta)) / dt
    right, left = res.wheel_speeds[:-1, :, 0], res.wheel_speeds[:-1, :, 1]
    assert np.abs(lateral).max() < 1e-8
    assert np.abs(forward - (right + left) / 2).max() < 1e-8
    turn = np.diff(res.headings, axis=0) / dt
    assert np.abs(turn - (right - left) / agents["wheelbase"]).max() < 1e-8
    assert_within_limits(res)
    assert np.abs(res.wheel_speeds).max() == pytest.approx(agents["max_wheel_speed"])


def test_assert_within_limits_names_the_wheel_agent_and_time(paper_run):
    fast = paper_run.wheel_speeds.copy()
    fast[100, 2, 1] = 4.5
    with pytest.raises(AssertionError, match=r"^left wheel of agent 2 at 4\.500 m/s at "
                                             r"t = 1\.00 s, above agents\.max_wheel_speed "
                                             r"= 4 m/s \(1 of \d+ samples above\)$"):
        assert_within_limits(dataclasses.replace(paper_run, wheel_speeds=fast))
    with pytest.raises(AssertionError, match="agent"):
        assert_within_limits(paper_run, max_wheel_speed=3.0)
    point_masses = pmform.simulate(pmform.load_scenario(LIBRARY / "paper.toml").with_overrides(
        {"simulation.duration": 0.1}))
    with pytest.raises(ValueError, match="point masses"):
        assert_within_limits(point_masses)


def test_cbf_on_the_larger_disc_keeps_the_bodies_apart():
    """wedge8 without the teammates' repulsion collides; with the CBF filter on the discs
    of radius R + l around the points ahead, the gap of every pair of those discs that
    starts non-negative stays so (one pair starts overlapping, its random headings pointing
    the points ahead at one another, and gets no closer), and each body gap is at least its
    pair's disc gap."""
    base = pmform.load_scenario(LIBRARY / "wedge8.toml").with_overrides(
        {"agents.model": "unicycle", "control.team_avoidance": False})
    assert pmform.simulate(base).contact_count("agent-agent") > 0
    res = pmform.simulate(base.with_overrides({"control.safety": "cbf"}))
    assert res.contact_count() == 0 and res.metrics["reached_goal"]
    sc = res.scenario
    p = unicycle.points_ahead(res.positions.reshape(-1, 2), res.headings.reshape(-1),
                              sc.unicycle.lookahead).reshape(res.positions.shape)
    i, j = np.triu_indices(sc.n_agents, 1)
    disc_gap = (np.linalg.norm(p[:, i] - p[:, j], axis=-1)
                - sc.control_radius[i] - sc.control_radius[j])
    body_gap = (np.linalg.norm(res.positions[:, i] - res.positions[:, j], axis=-1)
                - sc.radius[i] - sc.radius[j])
    assert np.all(disc_gap.min(axis=0) >= np.minimum(disc_gap[0], 0.0) - 1e-3)
    assert (disc_gap[0] < 0).sum() == 1 and (disc_gap[0] >= 0).sum() == len(i) - 1
    assert np.all(body_gap >= disc_gap - 1e-12)


def test_headings_random_from_the_seed_and_positions_unchanged():
    raw = {"agents": {"count": 6, "leader": 0, "model": "unicycle"}, "graph": {"kind": "complete"}}
    one = pmform.Scenario.from_dict(raw)
    again = pmform.Scenario.from_dict(raw)
    other = one.with_overrides({"simulation.seed": 1})
    assert np.array_equal(one.headings, again.headings)
    assert not np.allclose(one.headings, other.headings)
    assert np.all((-np.pi <= one.headings) & (one.headings < np.pi))
    point_masses = one.with_overrides({"agents.model": "double-integrator"})
    assert np.array_equal(one.positions, point_masses.positions)
    assert point_masses.headings is None and point_masses.unicycle is None
    given = one.with_overrides({"agents.headings": [0.0, 1.0, 2.0, 3.0, -1.0, -2.0]})
    assert given.headings.tolist() == [0.0, 1.0, 2.0, 3.0, -1.0, -2.0]
    world = World(given.positions, unicycle=given.unicycle, headings=given.headings)
    assert [body.angle for body in world.bodies] == given.headings.tolist()
    assert world.bodies[0].moment == pytest.approx(0.5 * 1.0 * 1.0 ** 2)   # m R² / 2


def test_result_folders_keep_headings_and_old_ones_load(tmp_path, paper_run):
    short = pmform.simulate(paper_run.scenario.with_overrides({"simulation.duration": 2.0}))
    loaded = pmform.Result.load(short.save(tmp_path / "robots", plots=False))
    assert np.array_equal(loaded.headings, short.headings)
    assert np.array_equal(loaded.wheel_speeds, short.wheel_speeds)
    old = pmform.simulate(pmform.load_scenario(LIBRARY / "paper.toml").with_overrides(
        {"simulation.duration": 2.0}))
    folder = old.save(tmp_path / "points", plots=False)
    with np.load(folder / "result.npz") as npz:
        assert "headings" not in npz and "wheel_speeds" not in npz
    assert pmform.Result.load(folder).headings is None


def test_frames_draw_the_headings(paper_run):
    x = np.array([[1.0, 2.0], [0.0, 0.0]])
    segments = heading_segments(x, np.array([0.0, np.pi / 2]), np.array([0.5, 2.0]))
    assert np.allclose(segments, [[[1.0, 2.0], [1.5, 2.0]], [[0.0, 0.0], [0.0, 2.0]]])
    k = len(paper_run.t) // 2
    renderer = FrameRenderer(paper_run)
    renderer.draw(k)
    drawn = renderer.image()
    turned = dataclasses.replace(paper_run, headings=paper_run.headings + np.pi)
    renderer = FrameRenderer(turned)
    renderer.draw(k)
    assert not np.array_equal(drawn, renderer.image())


def test_check_states_what_the_theory_covers_for_unicycles():
    robots = pmform.load_scenario(LIBRARY / "paper_unicycle.toml")
    report = pmform.check(robots)
    assert report.ok
    names = [c.name for c in report.conditions]
    assert "one-step linearisation of the unicycles (eq. U3)" in names
    text = str(report)
    assert "up to 2.12 m/s" in text                     # 2 * 0.5 * 4 / sqrt(1.6² + 1)
    assert "control.cruise_speed = 2 m/s is below it" in text
    assert "control.max_speed = 4 m/s is above it" in text
    # max_speed * dt = 4 * 0.01 = 0.04 m: a lookahead of 0.03 m cannot meet it
    short = pmform.check(robots.with_overrides({"agents.lookahead": 0.03}))
    assert [c.name for c in short.failures] == ["one-step linearisation of the unicycles "
                                                "(eq. U3)"]
    fast = str(pmform.check(robots.with_overrides({"control.cruise_speed": 3.0})))
    assert "control.cruise_speed = 3 m/s is above it" in fast
    points = pmform.check(pmform.load_scenario(LIBRARY / "paper.toml"))
    assert len(points.conditions) == len(report.conditions) - 1
    assert "unicycle robots" not in str(points)


def test_compiled_points_ahead_are_the_numpy_statement():
    rng = np.random.default_rng(4)
    world = robots(50, rng, speeds=rng.uniform(-2.0, 2.0, 50))
    world.apply_accelerations(rng.normal(0.0, 2.0, (50, 2)))
    world.step(DT)
    x, _ = world.state()
    p, q = world.control_points()
    io = world._io
    want_p, want_q = unicycle.control_points(x, io.heading, io.speed, io.turn_rate, LOOKAHEAD,
                                             DT)
    assert np.allclose(p, want_p, rtol=0, atol=1e-12)
    assert np.allclose(q, want_q, rtol=0, atol=1e-12)
    assert np.abs(io.turn_rate).max() > 0.1                    # the robots do turn
    assert world.control_points()[0] is not world.control_points()[0]


def test_a_collision_leaves_no_sideways_velocity_and_no_wheel_beyond_its_limit():
    """Two robots driven into one another off-centre: pymunk's contact impulses push them
    sideways and faster than their wheels turn; after every state read each body carries
    (as pymunk holds it) only velocity along its heading, within the limit."""
    params = UnicycleParams(LOOKAHEAD, 1.6, 2.0)
    world = World(np.array([[0.0, 0.0], [6.0, 0.8]]), radius=1.0, mass=1.0, unicycle=params,
                  headings=[0.0, np.pi], dt=DT, elasticity=0.9)
    world.apply_accelerations(np.array([[3.0, 0.0], [-3.0, 0.0]]))
    worst_slip = worst_wheel = 0.0
    for _ in range(300):
        world.step(DT)
        world.state()
        for body in world.bodies:
            (c, s), (vx, vy) = (np.cos(body.angle), np.sin(body.angle)), body.velocity
            worst_slip = max(worst_slip, abs(vy * c - vx * s))
            forward = vx * c + vy * s
            worst_wheel = max(worst_wheel, abs(forward) + 0.8 * abs(body.angular_velocity))
    assert len(world.contacts.episodes) >= 1 and world._io.corrections >= 1
    assert worst_slip <= 1e-9
    assert worst_wheel <= 2.0 + 1e-9


def test_an_obstacle_event_leaves_the_robots_driven_as_before():
    """An event adding an obstacle far from everyone rebuilds the world's batch rows; the
    robots' state is read again at once, so the run is the run without the event."""
    from pmform.sim.events import AddObstacle, Event
    from pmform.sim.script import Script

    base = pmform.load_scenario(LIBRARY / "paper_unicycle.toml").with_overrides(
        {"simulation.duration": 12.0})
    far = base.with_script(Script(events=[Event(at=5.0, do=AddObstacle(-900.0, -900.0, 1.0))]))
    plain, added = pmform.simulate(base), pmform.simulate(far)
    assert added.obstacle_radii.tolist() == [5.0, 1.0]
    assert np.array_equal(plain.positions, added.positions)
    assert np.array_equal(plain.headings, added.headings)


def test_the_recording_limit_counts_headings_and_wheel_speeds():
    """10 002 samples of 10 000 agents: 41 bytes each (3.8 GiB) fit in the 4 GiB limit,
    65 bytes each (6.1 GiB, with a heading and two wheel speeds) do not."""
    raw = {"agents": {"count": 10_000, "leader": "none", "start": "formation"},
           "graph": {"kind": "knn", "k": 2}, "formation": {"shape": "grid"},
           "simulation": {"duration": 100.0}}
    pmform.Scenario.from_dict(raw)
    raw["agents"]["model"] = "unicycle"
    with pytest.raises(pmform.ScenarioError, match=r"simulation\.record_every = 1: .*6\.05 GiB"):
        pmform.Scenario.from_dict(raw)


def test_the_module_examples_run():
    import doctest

    assert doctest.testmod(unicycle).failed == 0
