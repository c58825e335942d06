"""Contact counting against scripted truths, and the batch adapter against the per-body path."""

import numpy as np
import pytest

from pmform.sim.world import AGENT_AGENT, AGENT_OBSTACLE, World


def run_free(world: World, steps: int, dt: float = 0.01) -> None:
    """Step with zero control force."""
    world.apply_accelerations(np.zeros((len(world.bodies), 2)))
    for _ in range(steps):
        world.step(dt)


@pytest.mark.parametrize("batch", [True, False])
def test_head_on_agents_touch_exactly_once(batch):
    # Two unit discs 10 m apart closing at 2 m/s each: surfaces meet after 8 m / 4 m/s = 2 s.
    # Inelastic contact (elasticity 0): they stop together and stay touching, one episode.
    world = World([[0.0, 0.0], [10.0, 0.0]], [[2.0, 0.0], [-2.0, 0.0]], radius=1.0,
                  elasticity=0.0, batch=batch)
    run_free(world, 150)
    assert world.contacts.episodes == []          # 1.5 s: not yet
    run_free(world, 100)
    (episode,) = world.contacts.episodes
    assert episode.kind == AGENT_AGENT and (episode.a, episode.b) == (0, 1)
    assert 1.99 <= episode.begin <= 2.02
    assert episode.x == pytest.approx(5.0, abs=0.05)
    assert episode.peak_impulse > 0


def test_elastic_head_on_bounce_is_one_episode_that_ends():
    world = World([[0.0, 0.0], [10.0, 0.0]], [[2.0, 0.0], [-2.0, 0.0]], radius=1.0,
                  elasticity=1.0)
    run_free(world, 400)
    (episode,) = world.contacts.episodes
    assert episode.end > episode.begin
    _, v = world.state()
    assert v[0, 0] < 0 < v[1, 0]                   # they bounced apart


def test_agent_driven_into_obstacle_gives_one_episode_with_impulse():
    world = World([[0.0, 0.0]], radius=1.0, mass=2.0, obstacle_centers=[[10.0, 0.0]],
                  obstacle_radii=[3.0], elasticity=0.0)
    for _ in range(600):                            # push +x at 1 m/s^2 for 6 s
        world.apply_accelerations(np.array([[1.0, 0.0]]))
        world.step(0.01)
    (episode,) = world.contacts.episodes
    assert episode.kind == AGENT_OBSTACLE and (episode.a, episode.b) == (0, 0)
    # surfaces 6 m apart: 0.5 t^2 = 6  ->  t = 3.46 s
    assert episode.begin == pytest.approx(np.sqrt(12.0), abs=0.03)
    assert episode.peak_impulse > 0
    assert np.isnan(episode.end)                    # still pressed against it
    x, _ = world.state()
    assert x[0, 0] == pytest.approx(6.0, abs=0.1)   # held at the obstacle's surface


def test_agent_never_touches_itself():
    world = World([[0.0, 0.0]], [[3.0, 1.0]], radius=2.0)
    run_free(world, 300)
    assert world.contacts.episodes == []


def test_three_agents_touching_pairwise_give_three_episodes():
    # Equilateral triangle of side 4 with radius-2 discs pushed toward the centroid.
    corners = 4.0 * np.array([[0.0, 0.0], [1.0, 0.0], [0.5, np.sqrt(3) / 2]]) * 1.2
    world = World(corners, radius=2.0, elasticity=0.0)
    centroid = corners.mean(axis=0)
    for _ in range(300):
        x, _ = world.state()
        world.apply_accelerations(centroid - x)
        world.step(0.01)
    pairs = sorted((e.a, e.b) for e in world.contacts.episodes)
    assert pairs == [(0, 1), (0, 2), (1, 2)]
    assert all(e.kind == AGENT_AGENT for e in world.contacts.episodes)


def test_batch_and_per_body_give_bit_identical_trajectories():
    rng = np.random.default_rng(3)
    start = rng.uniform(0, 30, (30, 2))
    masses = rng.uniform(1.0, 2.0, 30)
    trajectories = []
    for batch in (True, False):
        world = World(start, radius=0.4, mass=masses,
                      obstacle_centers=[[15.0, 15.0], [5.0, 25.0]], obstacle_radii=[3.0, 2.0],
                      batch=batch)
        path = []
        for _ in range(400):
            x, v = world.state()
            world.apply_accelerations(np.array([15.0, 15.0]) - x - 0.5 * v)
            world.step(0.01)
            path.append(np.concatenate([x, v]))
        trajectories.append((np.array(path), [(e.kind, e.a, e.b, e.begin, e.end)
                                               for e in world.contacts.episodes]))
    (path_batch, contacts_batch), (path_body, contacts_body) = trajectories
    assert np.array_equal(path_batch, path_body)
    assert contacts_batch == contacts_body
    assert len(contacts_batch) > 0     # the comparison covered contacts too


@pytest.mark.parametrize("order", ["added first", "after a static body", "shuffled"])
def test_batch_forces_reach_each_agents_own_body(order):
    """BatchIO's held forces land on the right bodies whether the agents' batch rows form
    one block (a copy) or not (a scatter): read back through each body's own ``force``."""
    import pymunk

    from pmform.sim.world import BatchIO

    space = pymunk.Space()
    if order != "added first":
        static = pymunk.Body(body_type=pymunk.Body.STATIC)
        space.add(static, pymunk.Circle(static, 1.0, offset=(50.0, 50.0)))
    bodies = [pymunk.Body(1.0, float("inf")) for _ in range(6)]
    for k, body in enumerate(bodies):
        body.position = (3.0 * k, 0.0)
        space.add(body, pymunk.Circle(body, 0.5))
    if order == "shuffled":
        bodies = [bodies[k] for k in (4, 0, 5, 2, 1, 3)]
    io = BatchIO(space, bodies)
    # Chipmunk lists the dynamic bodies in the order they came, before the static ones
    assert isinstance(io._held_rows, slice) == (order != "shuffled")
    forces = np.arange(12.0).reshape(6, 2) + 1.0
    io.hold_forces(forces)
    io.push_forces()
    np.testing.assert_array_equal([tuple(b.force) for b in bodies], forces)
    x, v = io.state(np.empty((6, 2)), np.empty((6, 2)))
    np.testing.assert_array_equal(x, [tuple(b.position) for b in bodies])
