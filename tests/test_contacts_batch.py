"""Contact episodes from one batch arbiter read per step against the per-contact callbacks.

``World(contacts="batch")`` (the default, :class:`pmform.sim.world.BatchContactRecorder`)
must give the episodes of ``World(contacts="callbacks")`` (:class:`ContactRecorder`, the
reference) field for field, bit for bit and in the same order, at every step (a script reads
them while the run goes on), and the same trajectories.
"""

import collections
import dataclasses
import math

import numpy as np
import pymunk
import pytest

import pmform
import pmform.sim.loop as loop
from pmform.core.contacts import AGENT_AGENT, AGENT_OBSTACLE, AGENT_WALL
from pmform.output.result import ARRAYS, OPTIONAL_ARRAYS
from pmform.scenario import LIBRARY
from pmform.sim import arbiters
from pmform.sim.events import Event, RemoveObstacle
from pmform.sim.script import Script
from pmform.sim.world import AGENT, OBSTACLE, WALL, World

DT = 0.01


def frozen(episodes):
    """The episodes as exact text (nan equal to nan, -0.0 told from 0.0)."""
    return [repr(dataclasses.astuple(e)) for e in episodes]


# ------------------------------------------------------------------ a crowded scene

def crowd(contacts, n=300, seed=5):
    """``n`` agents on a jittered grid inside four walls, three standing obstacles (one in
    the middle of the crowd) and one moving obstacle driven through it."""
    rng = np.random.default_rng(seed)
    side = math.ceil(math.sqrt(n))
    grid = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)[:n]
    start = grid * 1.25 + rng.uniform(-0.1, 0.1, (n, 2))
    half = side * 1.25 / 2
    center = np.array([half, half])
    reach = 1.25 * half
    corners = center + reach * np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    world = World(start, rng.normal(0.0, 0.5, (n, 2)), radius=rng.uniform(0.4, 0.55, n),
                  mass=rng.uniform(0.5, 2.0, n),
                  obstacle_centers=center + np.array([[0.0, 0.0], [0.5 * half, 0.2 * half],
                                                      [-0.5 * half, -0.3 * half],
                                                      [-1.1 * half, 0.0]]),
                  obstacle_radii=[2.5, 1.5, 1.5, 1.2],
                  obstacle_moving=np.array([False, False, False, True]),
                  walls=(corners, np.roll(corners, -1, axis=0), np.full(4, 0.2)),
                  contacts=contacts)
    return world, center, half


def run_crowd(contacts, steps=900):
    """Push the crowd together (bouncing, elasticity 0.5; every sixth agent pushes out, to
    the walls), drive the moving obstacle through it, and at fixed steps remove the middle
    obstacle while agents press on it, add one, move one and remove the moving one; returns
    the states, the episodes at a few steps, the final episodes and the world."""
    world, center, half = crowd(contacts)
    world.set_obstacle_velocities([3], np.array([[2.0, 0.3]]))
    path, snapshots = [], []
    for k in range(steps):
        x, v = world.state()
        path.append(np.concatenate([x, v]))
        toward = center - x
        u = 4.0 * toward / (np.linalg.norm(toward, axis=1, keepdims=True) + 1.0) - 0.2 * v
        u[::6] *= -1.0          # a sixth of the crowd pushes out, against the walls
        world.apply_accelerations(u)
        if k == 300:
            snapshots.append(("before removal", frozen(world.contacts.episodes)))
            world.remove_obstacle(0)
        elif k == 420:
            world.add_obstacle(4, center + [0.1 * half, 0.1 * half], 1.0)
        elif k == 520:
            world.move_obstacle(1, center + [0.3 * half, -0.1 * half])
        elif k == 700:
            world.remove_obstacle(3)
        world.step(DT)
        if k % 97 == 0:
            snapshots.append((k, frozen(world.contacts.episodes)))
    return np.array(path), snapshots, [dataclasses.replace(e) for e in
                                       world.contacts.episodes], world


@pytest.fixture(scope="module")
def crowd_runs():
    return {contacts: run_crowd(contacts) for contacts in ("batch", "callbacks")}


def test_crowd_gives_the_callbacks_episodes_and_trajectories(crowd_runs):
    path, snapshots, episodes, _ = crowd_runs["batch"]
    path_ref, snapshots_ref, episodes_ref, _ = crowd_runs["callbacks"]
    assert np.array_equal(path, path_ref)
    assert snapshots == snapshots_ref
    assert frozen(episodes) == frozen(episodes_ref)


def test_crowd_covers_every_kind_of_change(crowd_runs):
    """The comparison above means something: many episodes of every kind, begun and
    ended, with impulses and penetration, some ended by a removal."""
    episodes = crowd_runs["batch"][2]
    kinds = {kind: [e for e in episodes if e.kind == kind]
             for kind in (AGENT_AGENT, AGENT_OBSTACLE, AGENT_WALL)}
    assert len(kinds[AGENT_AGENT]) > 1000
    assert len(kinds[AGENT_OBSTACLE]) > 50 and len(kinds[AGENT_WALL]) > 10
    ended = [e for e in episodes if not math.isnan(e.end)]
    assert 0.5 * len(episodes) < len(ended) < len(episodes)
    assert sum(e.peak_impulse > 0 for e in episodes) > 0.9 * len(episodes)
    assert sum(e.max_depth > 0 for e in episodes) > 0.9 * len(episodes)
    assert {e.b for e in kinds[AGENT_OBSTACLE]} == {0, 1, 2, 3, 4}
    removal = 300 * DT          # the world's time when step 300 begins
    on_removed = [e for e in kinds[AGENT_OBSTACLE] if e.b == 0 and e.end == pytest.approx(
        removal, abs=1e-9)]
    assert len(on_removed) > 5  # pressed on the middle obstacle when it went
    moving = [e for e in kinds[AGENT_OBSTACLE] if e.b == 3]
    assert any(e.end == pytest.approx(700 * DT, abs=1e-9) for e in moving)


def test_many_episodes_open_and_close_in_one_step(crowd_runs):
    """Several episodes begin in the same step (their order is the callbacks' order)."""
    begins = collections.Counter(e.begin for e in crowd_runs["batch"][2])
    assert max(begins.values()) > 10


# ------------------------------------------------------------------ pmform.simulate

def simulate_with(scenario, contacts, monkeypatch):
    """``pmform.simulate(scenario)`` with the world recording contacts as ``contacts``."""

    class Recording(World):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, contacts=contacts, **kwargs)

    with monkeypatch.context() as patch:
        patch.setattr(loop, "World", Recording)
        return pmform.simulate(scenario)


def assert_same_result(result, reference):
    for name in ARRAYS + OPTIONAL_ARRAYS:
        array, expected = getattr(result, name), getattr(reference, name)
        assert (array is None) == (expected is None), name
        if array is not None:
            assert array.dtype == expected.dtype and array.shape == expected.shape, name
            assert np.array_equal(array, expected, equal_nan=array.dtype.kind == "f"), name
    assert frozen(result.contacts) == frozen(reference.contacts)
    drop = ("wall_time",)
    assert ({k: v for k, v in result.metrics.items() if k not in drop}
            == {k: v for k, v in reference.metrics.items() if k not in drop})


def paper(**changes):
    scenario = pmform.load_scenario(LIBRARY / "paper.toml")
    return scenario.with_overrides(changes) if changes else scenario


def touching(view):
    return view.contact_count("agent-obstacle") >= 2


SCENARIOS = {
    "paper": lambda: paper(),
    # avoidance off: the team runs into the obstacle and slides around it
    "paper, no avoidance": lambda: paper(**{"control.detection_radius": 0.0,
                                            "simulation.duration": 60.0}),
    # the moving obstacle of crossing.py runs into the team
    "crossing, no avoidance": lambda: pmform.load_scenario(LIBRARY / "crossing.py")
    .with_overrides({"control.detection_radius": 0.0, "simulation.duration": 60.0}),
    # removed (by an event reading the live episodes) while agents touch it
    "paper, obstacle removed": lambda: paper(**{"control.detection_radius": 0.0,
                                                "simulation.duration": 60.0})
    .with_script(Script(events=[Event(when=touching, do=RemoveObstacle(0))])),
}


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_simulate_gives_the_same_result_with_either_recorder(name, monkeypatch):
    scenario = SCENARIOS[name]()
    result = simulate_with(scenario, "batch", monkeypatch)
    reference = simulate_with(scenario, "callbacks", monkeypatch)
    assert_same_result(result, reference)
    if name != "paper":
        assert len(result.contacts) > 0
    if name == "paper, obstacle removed":
        assert sum(not math.isnan(e.end) for e in result.contacts) >= 2


def test_simulate_records_with_the_batch_recorder_by_default():
    world = loop.build_world(paper())
    assert type(world.contacts).__name__ == "BatchContactRecorder"


def test_with_the_begin_callback_taken_off_nothing_is_recorded():
    """As ``scripts/bench.py`` measures pymunk alone: handlers reset to pymunk's empty
    callback leave no episodes (and the batch read stops once nothing is open)."""
    world, center, _ = crowd("batch", n=100)
    for kind in (OBSTACLE, AGENT, WALL):
        world.space.on_collision(AGENT, kind, begin=pymunk.empty_callback,
                                 post_solve=pymunk.empty_callback,
                                 separate=pymunk.empty_callback)
    for _ in range(200):
        x, _v = world.state()
        world.apply_accelerations(center - x)
        world.step(DT)
    assert world.contacts.episodes == []


def test_unknown_recorder_is_refused():
    with pytest.raises(ValueError, match="contacts="):
        World([[0.0, 0.0]], contacts="sometimes")


# ------------------------------------------------------------------ the compiled diff

def test_impulse_norm_is_pymunks_vec2d_length_bit_for_bit():
    rng = np.random.default_rng(4)
    xy = rng.standard_normal((200_000, 2)) * rng.uniform(0.0, 50.0, (200_000, 1))
    short = np.array([(2.0**27 - k) * 2.0**-24 for k in range(1, 20_000, 2)])
    xy = np.concatenate([xy, np.stack([short, -short], axis=1), [[0.0, 0.0], [-0.0, 3.0]]])
    got = [arbiters.impulse_norm(x, y, 2.0) for x, y in xy.tolist()]
    assert got == [abs(pymunk.Vec2d(x, y)) for x, y in xy.tolist()]
    # the plain sqrt(x*x + y*y) would not do
    plain = np.sqrt(xy[:, 0] * xy[:, 0] + xy[:, 1] * xy[:, 1])
    assert np.count_nonzero(plain != np.array(got)) > 50


def test_id_table_finds_every_id_and_no_other():
    rng = np.random.default_rng(0)
    ids = np.unique(rng.integers(1, 2**46, 3000) * 16)
    codes = rng.permutation(len(ids))
    pairs = arbiters.OpenPairs(10, np.arange(9))
    pairs.bind(ids, codes)
    found = np.empty(len(ids) + 1, dtype=np.int64)
    arbiters.codes_of(np.append(ids, 12345 * 16 + 8), pairs._keys, pairs._values, found)
    assert found.tolist() == [*codes.tolist(), -1]


# columns: ints (body A, body B, count); floats (impulse 2, normal 2, pa1 2, pb1 2, pa2 2, pb2 2)
COLS = np.array([0, 1, 2, 0, 2, 4, 6, 8, 10])


def rows(*arbiters_):
    """Arbiter rows from ``(id_a, id_b, count, impulse, normal, pa, pb)`` tuples."""
    ints = np.array([[a, b, c] for a, b, c, *_ in arbiters_], dtype=np.int64).reshape(-1, 3)
    floats = np.array([[*imp, *n, *pa, *pb, 0, 0, 0, 0] for *_, imp, n, pa, pb in arbiters_],
                      dtype=float).reshape(-1, 12)
    return ints, floats


def test_open_pairs_begin_update_and_end():
    n = 3                       # agents 0, 1, 2 with ids 16, 32, 48; obstacle 0 id 64
    pairs = arbiters.OpenPairs(n, COLS)
    pairs.bind(np.array([16, 32, 48, 64]), np.array([0, 1, 2, arbiters.obstacle_code(n, 0)]))
    # step 1: agents 1-0 touch (body A = agent 1), obstacle-agent 2 touch (body A = obstacle),
    # a separated pair (count 0) and an unknown body are ignored
    new, xy, changed, values, closed = pairs.update(*rows(
        (32, 16, 1, (3.0, 4.0), (1.0, 0.0), (1.0, 2.0), (0.9, 2.0)),
        (64, 48, 1, (0.0, 1.0), (0.0, 1.0), (5.0, 5.0), (5.0, 4.5)),
        (16, 48, 0, (9.0, 9.0), (1.0, 0.0), (0.0, 0.0), (0.0, 0.0)),
        (16, 999 * 16, 1, (9.0, 9.0), (1.0, 0.0), (0.0, 0.0), (0.0, 0.0))))
    assert new[:, 1:].tolist() == [[0, 1], [2, arbiters.obstacle_code(n, 0)]]
    assert xy.tolist() == [[1.0, 2.0], [5.0, 4.5]]    # the point on the agent's surface
    slot_01, slot_2o = new[:, 0].tolist()
    assert pairs.depth[slot_01] == pytest.approx(0.1) and pairs.depth[slot_2o] == 0.5
    assert changed[:, 1].tolist() == [arbiters.DEPTH_ROSE | arbiters.PEAK_ROSE] * 2
    assert values[0].tolist() == [5.0, pairs.depth[slot_01]] and len(closed) == 0
    # step 2: pair 0-1 again (now body A = agent 0), shallower and a weaker impulse
    new, xy, changed, values, closed = pairs.update(*rows(
        (16, 32, 1, (0.0, 1.0), (-1.0, 0.0), (0.95, 2.0), (1.0, 2.0))))
    assert len(new) == 0 and len(changed) == 0 and closed.tolist() == [slot_2o]
    # step 3: deeper, same impulse: the depth alone grows
    new, xy, changed, values, closed = pairs.update(*rows(
        (16, 32, 1, (-4.0, 3.0), (-1.0, 0.0), (0.5, 2.0), (1.0, 2.0))))
    assert changed.tolist() == [[slot_01, arbiters.DEPTH_ROSE]]
    assert values.tolist() == [[5.0, 0.5]] and len(new) == len(closed) == 0
    # step 4: nothing touches
    new, xy, changed, values, closed = pairs.update(*rows())
    assert closed.tolist() == [slot_01] and pairs.size - pairs.counters[0] == 0


def test_open_pairs_grow_and_close_an_obstacle():
    n = 200
    pairs = arbiters.OpenPairs(n, COLS)
    code = arbiters.obstacle_code(n, 7)
    ids = np.arange(1, n + 2) * 16
    pairs.bind(ids, np.append(np.arange(n), code))
    touching = rows(*[(ids[i], ids[n], 1, (1.0, 0.0), (1.0, 0.0), (0.0, 0.0), (0.0, 0.0))
                      for i in range(n)])
    new, *_ = pairs.update(*touching)
    assert sorted(new[:, 1].tolist()) == list(range(n)) and pairs.size >= n
    assert len(pairs.close(code)) == n
    new, *_, closed = pairs.update(*touching)      # touching again: new episodes
    assert len(new) == n and len(closed) == 0
