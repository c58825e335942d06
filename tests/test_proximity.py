"""The one neighbour list of obstacles and walls (capsules) against brute force.

The oracle measures every agent against every obstacle (``surface_distance``) and every wall
(``wall_distance``) of :mod:`pmform.core.potentials`, densely, at every step; the list must
give the same distances below its horizon while agents, and some obstacles, move.
"""

import doctest

import numpy as np
import pytest

from pmform.core import capsules, potentials
from pmform.core.capsules import capsule_points
from pmform.sim import kernels
from pmform.sim.proximity import ObstacleClearance, ObstacleNeighbours, Obstacles


def brute(x, radius, obstacles):
    """(N, M + W) surface distances, circles then walls, by the NumPy statements."""
    parts = [potentials.surface_distance(x, obstacles.centers, obstacles.radii, radius)]
    if obstacles.walls is not None:
        parts.append(potentials.wall_distance(x, *obstacles.walls, radius))
    return np.concatenate(parts, axis=1)


def test_doctests():
    assert doctest.testmod(capsules).failed == 0


@pytest.mark.parametrize("within", [0.0, 1.5, 12.0])
def test_close_pairs_match_the_dense_table(within):
    rng = np.random.default_rng(7)
    p, radius = rng.uniform(0, 80, (300, 2)), rng.uniform(0.2, 1.0, 300)
    centers, radii = rng.uniform(0, 80, (40, 2)), rng.uniform(0.5, 4.0, 40)
    walls = (rng.uniform(0, 80, (6, 2)), rng.uniform(0, 80, (6, 2)), rng.uniform(0.05, 0.5, 6))
    starts, ends, capsule_radii = capsules.as_capsules(centers, radii, walls)
    point, capsule, gap = capsules.close_pairs(p, radius, starts, ends, capsule_radii, within)
    every = np.concatenate([potentials.surface_distance(p, centers, radii, radius),
                            potentials.wall_distance(p, *walls, radius)], axis=1)
    want = np.argwhere(every < within)                    # row-major: by point, then capsule
    np.testing.assert_array_equal(np.stack([point, capsule], axis=1).reshape(-1, 2), want)
    np.testing.assert_allclose(gap, every[point, capsule], rtol=0, atol=1e-12)
    assert within == 0.0 or len(want) > 0


@pytest.mark.parametrize("seed", range(4))
def test_compiled_capsule_pairs_find_what_the_k_d_tree_finds(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 400))
    p, radius = rng.uniform(0, 60, (n, 2)), rng.uniform(0.1, 1.2, n)
    centers, radii = rng.uniform(-10, 70, (25, 2)), rng.uniform(0.5, 4.0, 25)
    walls = (rng.uniform(-10, 70, (5, 2)), rng.uniform(-10, 70, (5, 2)),
             rng.uniform(0.05, 0.5, 5))
    starts, ends, capsule_radii = capsules.as_capsules(centers, radii, walls)
    for within in (0.0, 3.0, 20.0):
        want = capsules.close_pairs(p, radius, starts, ends, capsule_radii, within)
        got = kernels.capsule_pairs(p, radius, starts, ends, capsule_radii, within)
        np.testing.assert_array_equal(got[0], want[0])
        np.testing.assert_array_equal(got[1], want[1])
        np.testing.assert_allclose(got[2], want[2], rtol=0, atol=1e-12)
    p[3 % n, 0] = np.nan
    assert len(kernels.capsule_pairs(p, radius, starts, ends, capsule_radii, 5.0)[0]) == 0


def test_compiled_capsule_pairs_grow_their_output_past_its_first_size():
    # 3 agents beside 200 obstacles: 600 pairs, where the first allocation holds 4 N + 16
    rng = np.random.default_rng(7)
    p, radius = rng.uniform(0, 10, (3, 2)), np.full(3, 0.5)
    starts, ends, capsule_radii = capsules.as_capsules(rng.uniform(0, 10, (200, 2)),
                                                       np.full(200, 0.5), None)
    want = capsules.close_pairs(p, radius, starts, ends, capsule_radii, 50.0)
    got = kernels.capsule_pairs(p, radius, starts, ends, capsule_radii, 50.0)
    assert len(got[0]) == 600
    for g, w in zip(got[:2], want[:2], strict=True):
        np.testing.assert_array_equal(g, w)
    np.testing.assert_allclose(got[2], want[2], rtol=0, atol=1e-12)


def test_capsule_points_cover_each_segment_within_half_the_spacing():
    rng = np.random.default_rng(0)
    starts, ends = rng.uniform(0, 50, (6, 2)), rng.uniform(0, 50, (6, 2))
    ends[0] = starts[0]                                    # a circle: its centre alone
    points, owner = capsule_points(starts, ends, 4.0)
    assert (owner == 0).sum() == 1 and np.array_equal(points[owner == 0][0], starts[0])
    for c in range(6):
        t = np.linspace(0, 1, 400)[:, None]
        along = starts[c] + t * (ends[c] - starts[c])
        mine = points[owner == c]
        nearest = np.min(np.hypot(*(along[:, None] - mine[None]).transpose(2, 0, 1)), axis=1)
        assert nearest.max() <= 2.0 + 1e-9


@pytest.mark.parametrize("seed", range(3))
def test_list_matches_brute_force_with_moving_obstacles_and_walls(seed):
    rng = np.random.default_rng(seed)
    n, m = 60, 12
    radius = rng.uniform(0.2, 0.8, n)
    walls = (rng.uniform(0, 60, (5, 2)), rng.uniform(0, 60, (5, 2)), rng.uniform(0.05, 0.4, 5))
    moving = rng.random(m) < 0.4
    moving[0] = True
    obstacles = Obstacles(rng.uniform(0, 60, (m, 2)), rng.uniform(0.5, 3.0, m), moving,
                          walls=walls)
    lists = ObstacleNeighbours(obstacles, radius, horizon=6.0, skin=3.0)
    clearance = ObstacleClearance(obstacles, radius, horizon=6.0, skin=3.0)
    x = rng.uniform(0, 60, (n, 2))
    drift = rng.normal(0, 0.03, (n, 2))         # agents slow, some obstacles fast
    obstacle_velocity = rng.normal(0, 0.6, (int(moving.sum()), 2))
    rebuilds = clearance_rebuilds = 0
    for step in range(150):
        x = x + drift + rng.normal(0, 0.02, x.shape)
        obstacles.move(obstacles.centers[obstacles.moving_rows] + obstacle_velocity,
                       obstacle_velocity)
        built, clearance_built = lists._built_at, getattr(clearance, "_built_at", None)
        every = brute(x, radius, obstacles)
        agent, capsule, gap = lists.gaps(x)
        rebuilds += lists._built_at is not built
        np.testing.assert_allclose(gap, every[agent, capsule], rtol=0, atol=1e-12)
        close = np.argwhere(every < lists.horizon)
        listed = set(zip(agent.tolist(), capsule.tolist(), strict=True))
        assert {tuple(p) for p in close.tolist()} <= listed      # nothing below horizon lost
        obstacle_gap, wall_gap = clearance.min_gaps(x)
        clearance_rebuilds += clearance._built_at is not clearance_built
        assert obstacle_gap == pytest.approx(min(every[:, :m].min(), 6.0), abs=1e-12)
        assert wall_gap == pytest.approx(min(every[:, m:].min(), 6.0), abs=1e-12)
        assert len(clearance.agent) < len(agent)       # the closest pairs only
        near, anyone = lists.near(x, 2.5)
        np.testing.assert_array_equal(near, (every < 2.5).any(axis=1))
        assert anyone == near.any()
        who, which = lists.pairs_within(x, 4.0)
        assert set(zip(who.tolist(), which.tolist(), strict=True)) == {
            tuple(p) for p in np.argwhere(every < 4.0).tolist()}
        first, listed_capsule = lists.by_agent(x)
        for i in (0, n // 2, n - 1):
            mine = set(listed_capsule[first[i]:first[i + 1]].tolist())
            assert set(np.flatnonzero(every[i] < lists.horizon).tolist()) <= mine
        if step == 75:                              # an event replaces the obstacles
            keep = np.arange(1, m)
            obstacles.replace(obstacles.centers[keep], obstacles.radii[keep],
                              moving[keep], keep)
            m -= 1
            moving = moving[keep]
            obstacle_velocity = obstacle_velocity[1:]
    assert 2 <= rebuilds <= 100                     # rebuilt as things move, not every step
    assert 2 <= clearance_rebuilds <= 100, clearance_rebuilds


def test_no_obstacles_and_a_circle_only():
    nothing = Obstacles(np.zeros((0, 2)), np.zeros(0))
    lists = ObstacleNeighbours(nothing, [0.5, 0.5], 5.0)
    x = np.array([[0.0, 0.0], [3.0, 0.0]])
    assert ObstacleClearance(nothing, [0.5, 0.5], 5.0).min_gaps(x) == (5.0, 5.0)
    assert not lists.near(x, 5.0)[1]
    circle = Obstacles([[0.0, 2.0]], [1.0])
    one = ObstacleNeighbours(circle, [0.5, 0.5], 5.0)
    assert ObstacleClearance(circle, [0.5, 0.5], 5.0).min_gaps(x) == pytest.approx((0.5, 5.0))
    np.testing.assert_array_equal(one.near(x, 1.0)[0], [True, False])


def test_obstacle_clearance_searches_wider_when_the_agents_leave_the_obstacles():
    """An agent that leaves an obstacle fast outruns the list's bound: the list is found
    again, wider until it reaches the horizon, and the gap is exact all the way."""
    circle = Obstacles([[0.0, 0.0]], [1.0])
    clearance = ObstacleClearance(circle, [0.5], horizon=20.0, skin=1.0)
    for distance in (1.6, 1.7, 4.0, 9.0, 19.0, 30.0, 2.0):
        gap = clearance.min_gaps(np.array([[distance, 0.0]]))[0]
        assert gap == pytest.approx(min(distance - 1.5, 20.0), abs=1e-12)


def test_the_clearances_lists_measured_elsewhere_give_their_own_answer():
    """``listed`` hands out a list only while it is current, and the minima computed from
    what it hands out are those ``min_gaps`` / ``min_gap`` give (the compiled substeps
    measure with it)."""
    from pmform.sim.proximity import AgentClearance

    rng = np.random.default_rng(4)
    x = rng.uniform(0, 30, (40, 2))
    obstacles = Obstacles(rng.uniform(0, 30, (5, 2)), np.full(5, 1.0))
    near_obstacles = ObstacleClearance(obstacles, np.full(40, 0.3), horizon=10.0)
    near_agents = AgentClearance(np.full(40, 0.3), horizon=10.0)
    assert near_obstacles.listed(x) is None and near_agents.listed(x) is None   # none yet
    near_obstacles.min_gaps(x)                                       # the lists built
    near_agents.min_gap(x)
    moved = x + rng.normal(0, 0.05, x.shape)
    listed = near_obstacles.listed(moved)
    got = kernels.listed_capsule_minima(moved, *listed[:8])
    assert min(got[0], 10.0) == near_obstacles.min_gaps(moved)[0]
    assert got[1] == np.inf and near_obstacles.last[1] == 10.0               # no walls
    pairs = near_agents.listed(moved)
    assert min(kernels.listed_pair_gaps(moved, *pairs[:5])[0], 10.0) == near_agents.min_gap(
        moved)
    assert near_agents.listed(moved[:20]) is None                    # another team size
    obstacles.replace(obstacles.centers + 1.0, obstacles.radii)
    assert near_obstacles.listed(moved) is None                      # the obstacles changed
    assert AgentClearance(np.full(1, 0.3), horizon=10.0).listed(x[:1])[1].size == 0


def brute_pairs(x, radius, limit_of):
    """Every pair i < j closer than its limit, by the dense table, in (i, j) order."""
    d = np.hypot(*(x[:, None] - x[None]).transpose(2, 0, 1)) - radius[:, None] - radius
    i, j = np.triu_indices(len(x), 1)
    keep = d[i, j] < limit_of(i, j)
    return i[keep], j[keep], d[i, j][keep]


@pytest.mark.parametrize("seed", range(3))
def test_agent_pairs_match_brute_force_while_the_team_moves(seed):
    from pmform.sim.proximity import AgentPairs

    rng = np.random.default_rng(seed)
    n = 120
    radius = rng.uniform(0.2, 0.6, n)
    slots = rng.uniform(0, 40, (n, 2))

    def limits(i, j):                              # half the slots' gap, as teammates use
        return 0.5 * (np.hypot(*(slots[i] - slots[j]).T) - radius[i] - radius[j])

    pairs = AgentPairs(radius, reach=3.0, limits=limits, skin=1.0)
    x = rng.uniform(0, 40, (n, 2))
    rebuilds = 0
    for _ in range(120):                           # common motion and a little jitter
        x = x + [0.3, -0.2] + rng.normal(0, 0.03, x.shape)
        built = pairs._built_at
        first, second, gap, finite = pairs.within(x)
        rebuilds += pairs._built_at is not built
        want = brute_pairs(x, radius, lambda i, j: np.minimum(3.0, limits(i, j)))
        assert finite
        np.testing.assert_array_equal(first, want[0])
        np.testing.assert_array_equal(second, want[1])
        np.testing.assert_allclose(gap, want[2], rtol=0, atol=1e-12)
    assert 2 <= rebuilds <= 60                     # the common motion costs no rebuild
    x[5] = np.nan
    assert pairs.within(x)[3] is False


def test_sorted_pairs_and_relative_motion_by_hand():
    first = np.array([3, 0, 3, 0, 1, 3], dtype=np.int64)
    second = np.array([9, 7, 4, 2, 5, 6], dtype=np.int64)
    f, s = kernels.sorted_pairs(10, first, second)
    order = np.lexsort((second, first))
    np.testing.assert_array_equal(f, first[order])
    np.testing.assert_array_equal(s, second[order])
    x0 = np.zeros((3, 2))
    x = np.array([[1.0, 0.0], [1.0, 0.0], [4.0, 0.0]])          # mean (2, 0): worst is 2
    assert kernels.relative_motion(x, x0) == pytest.approx(2.0)
    assert kernels.relative_motion(x0 + [5.0, 5.0], x0) == 0.0  # a team moving together


def test_agent_pairs_at_a_reach_that_grows_and_shrinks_match_brute_force():
    """The safety filter asks for a reach that follows the agents' speeds: every answer is
    the brute-force set at the reach asked, the list widens when asked beyond it and, once
    the agents have moved enough to need a new list, narrows to the reach asked then."""
    from pmform.sim.proximity import GROWTH, AgentPairs

    rng = np.random.default_rng(5)
    n = 150
    radius = rng.uniform(0.2, 0.6, n)
    x = rng.uniform(0, 60, (n, 2))
    pairs = AgentPairs(radius, 3.0)
    for step, reach in enumerate([3.0, 9.0, 14.0, 14.0, 4.0, 4.0, 3.0]):
        if step >= 4:
            x = x + rng.normal(0, 1.5, x.shape)          # enough to make the list again
        first, second, gap, finite = pairs.within(x, reach)
        want = brute_pairs(x, radius, lambda i, j, r=reach: np.full(len(i), r))
        assert finite
        np.testing.assert_array_equal(first, want[0])
        np.testing.assert_array_equal(second, want[1])
        np.testing.assert_allclose(gap, want[2], rtol=1e-12, atol=1e-12)
        assert pairs.reach >= reach
    assert pairs.reach == pytest.approx(GROWTH * 3.0)    # narrowed at the last rebuild
