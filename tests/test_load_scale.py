"""From file to first step in O(N log N) time and O(N) memory, with results bit for bit as
the plain O(N²) statements give them.

Random starts are tested against the placement that tries every candidate against every
placed agent (written out here, drawing the same numbers one call at a time); the grid of
placed agents, the block screen against obstacles and walls, the start check over capsules
against the dense table of gaps, the sparse edge list and the dense adjacency checks
against brute force; the batched pymunk build against the agent-by-agent one. The scaling
checks count work and memory, not time; the last test loads 100 000 agents and takes one
step.
"""

import dataclasses
import math
import tracemalloc

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.spatial import cKDTree

import pmform
from pmform.core import capsules, graph
from pmform.core.potentials import wall_distance
from pmform.errors import ScenarioError
from pmform.scenario import derive
from pmform.sim import world as world_module
from pmform.sim.loop import build_world
from pmform.sim.world import AGENT, World

NO_WALLS = (np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0))


def reference_positions(n, radius, box, centers, radii, walls, seed):
    """The placement as first written: each candidate drawn by itself and tested against
    every obstacle, wall and placed agent. None where it gives up."""
    rng = np.random.default_rng(seed)
    low, high = np.array(box[:2]), np.array(box[2:])
    placed = np.empty((n, 2))
    for i in range(n):
        for _ in range(1000):
            p = rng.uniform(low, high)
            clear_obstacles = np.all(np.linalg.norm(centers - p, axis=1) > radii + radius[i])
            clear_agents = np.all(np.linalg.norm(placed[:i] - p, axis=1)
                                  > radius[:i] + radius[i])
            clear_walls = np.all(wall_distance(p, *walls, radius[i]) > 0)
            if clear_obstacles and clear_agents and clear_walls:
                placed[i] = p
                break
        else:
            return None
    return placed


def fast_positions(n, radius, box, centers, radii, walls, seed):
    try:
        return derive._random_positions(n, radius, box, centers, radii, walls, seed, "test")
    except ScenarioError:
        return None


def _walls(starts, ends, radius):
    starts, ends = np.array(starts, dtype=float), np.array(ends, dtype=float)
    return starts, ends, np.full(len(starts), radius)


# n, radius (a number, or (low, high) for per-agent radii drawn at random), box,
# obstacles [(x, y, r)], walls [((ax, ay), (bx, by))], wall half-thickness
PLACEMENTS = {
    "sparse-box": (300, 0.5, [0.0, 0.0, 30.0, 30.0], [], [], 0.1),
    "mixed-radii-obstacles-walls": (250, (0.2, 1.0), [-20.0, -10.0, 25.0, 30.0],
                                    [(0.0, 0.0, 3.0), (10.0, 20.0, 2.0), (-15.0, 25.0, 1.0)],
                                    [((-20.0, 5.0), (5.0, 8.0)), ((20.0, -10.0), (20.0, 30.0))],
                                    0.3),
    "crowded-48-percent": (420, 0.5, [0.0, 0.0, 26.0, 26.0], [(13.0, 13.0, 1.0)], [], 0.1),
    "crowded-mixed-radii": (260, (0.3, 0.9), [0.0, 0.0, 28.0, 28.0], [], [], 0.1),
    "tiny-radii-far-from-origin": (300, 1e-3, [1e5, -1e5, 1e5 + 0.5, -1e5 + 0.5], [], [], 0.1),
    "huge-box": (200, 1.0, [-1e6, -1e6, 1e6, 1e6], [(0.0, 0.0, 5e5)], [], 0.1),
    "thin-strip": (300, 0.3, [0.0, 0.0, 400.0, 2.0], [], [((0.0, 1.0), (50.0, 1.0))], 0.05),
    "too-crowded-gives-up": (600, 0.5, [0.0, 0.0, 26.0, 26.0], [], [], 0.1),
}


@pytest.mark.parametrize("seed", [0, 1, 7])
@pytest.mark.parametrize("case", list(PLACEMENTS), ids=str)
def test_random_placement_is_the_brute_force_placement(case, seed):
    n, r, box, obstacles, walls, thickness = PLACEMENTS[case]
    rng = np.random.default_rng(seed + 100)
    radius = np.full(n, r) if np.ndim(r) == 0 else rng.uniform(*r, n)
    centers = np.array([o[:2] for o in obstacles], dtype=float).reshape(-1, 2)
    radii = np.array([o[2] for o in obstacles], dtype=float)
    wall_arrays = _walls([w[0] for w in walls], [w[1] for w in walls], thickness) if walls \
        else NO_WALLS
    expected = reference_positions(n, radius, box, centers, radii, wall_arrays, seed)
    got = fast_positions(n, radius, box, centers, radii, wall_arrays, seed)
    if case == "too-crowded-gives-up":
        assert expected is None and got is None
        return
    assert expected is not None
    assert got.dtype == expected.dtype and np.array_equal(got, expected)


def test_scenario_random_starts_are_the_brute_force_placement():
    raw = {"simulation": {"seed": 5},
           "agents": {"count": 200, "radius": 0.6, "leader": "none", "box": [0, 0, 30, 30]},
           "graph": {"kind": "knn", "k": 4}, "formation": {"shape": "grid"},
           "obstacles": [{"x": 15, "y": 15, "radius": 4}],
           "walls": [{"a": [0, 20], "b": [10, 20]}], "goal": {"x": 15, "y": 40}}
    scenario = pmform.Scenario.from_dict(raw)
    expected = reference_positions(200, np.full(200, 0.6), [0, 0, 30, 30],
                                   np.array([[15.0, 15.0]]), np.array([4.0]),
                                   _walls([[0, 20]], [[10, 20]], 0.25), seed=5)
    assert np.array_equal(scenario.positions, expected)


def test_one_draw_of_many_points_is_many_draws_of_one():
    for seed, box in [(0, [0.0, 0.0, 10.0, 10.0]), (3, [-1e6, 5.0, 1e6, 5.5])]:
        low, high = np.array(box[:2]), np.array(box[2:])
        one_by_one = np.random.default_rng(seed)
        expected = np.array([one_by_one.uniform(low, high) for _ in range(1000)])
        many = np.random.default_rng(seed)
        got = np.concatenate([many.uniform(low, high, size=(m, 2)) for m in (1, 16, 500, 483)])
        assert np.array_equal(got, expected)


# ----------------------------------------------------------- neighbour search, brute force

def _brute_clear(placed, placed_radius, x, y, r):
    if len(placed) == 0:
        return True
    return bool(np.all(np.linalg.norm(placed - np.array([x, y]), axis=1) > placed_radius + r))


@pytest.mark.parametrize("box, radii", [
    ([0.0, 0.0, 20.0, 20.0], (0.5, 0.5)),
    ([-7.0, 3.0, 9.0, 11.0], (0.1, 1.3)),
    ([1e5, -1e5, 1e5 + 1.0, -1e5 + 1.0], (1e-3, 2e-3)),
    ([-1e6, -1e6, 1e6, 1e6], (0.5, 4e4)),
])
def test_grid_finds_every_overlap_brute_force_finds(box, radii):
    rng = np.random.default_rng(11)
    low, high = np.array(box[:2]), np.array(box[2:])
    reach = radii[1]
    grid = derive._Grid(reach, low, high)
    placed = rng.uniform(low, high, size=(300, 2))
    placed_radius = rng.uniform(*radii, 300)
    for (x, y), r in zip(placed.tolist(), placed_radius.tolist(), strict=True):
        grid.add(x, y, r)
    # queries at random, and just at, inside and beyond touching distance of placed agents,
    # in every direction (so across cell borders)
    queries = [(x, y, r) for (x, y), r in zip(rng.uniform(low, high, (2000, 2)).tolist(),
                                              rng.uniform(*radii, 2000).tolist(), strict=True)]
    for k in rng.integers(0, 300, 600):
        r = float(rng.uniform(*radii))
        angle = rng.uniform(0, 2 * np.pi)
        for scale in (1 - 1e-12, 1.0, 1 + 1e-12, 1.5, 2.0):
            d = (placed_radius[k] + r) * scale
            queries.append((float(placed[k, 0] + d * np.cos(angle)),
                            float(placed[k, 1] + d * np.sin(angle)), r))
    outcomes = set()
    for x, y, r in queries:
        expected = _brute_clear(placed, placed_radius, x, y, r)
        assert grid.clear(x, y, r) == expected, (x, y, r)
        outcomes.add(expected)
    assert outcomes == {True, False}


def test_block_screen_is_the_point_by_point_check():
    rng = np.random.default_rng(2)
    points = rng.uniform(-10, 10, (3000, 2))
    centers = rng.uniform(-10, 10, (7, 2))
    radii = rng.uniform(0.5, 2.0, 7)
    walls = (rng.uniform(-10, 10, (4, 2)), rng.uniform(-10, 10, (4, 2)),
             rng.uniform(0.05, 0.3, 4))
    reach = 0.8
    screened = derive._screen(points, capsules.as_capsules(centers, radii, walls), reach)

    def clear(p, r):
        return bool(np.all(np.linalg.norm(centers - p, axis=1) > radii + r)
                    and np.all(wall_distance(p, *walls, r) > 0))

    assert screened == [clear(p, reach) for p in points]
    assert True in screened and False in screened
    # clear at the largest radius: clear at any smaller one
    smaller = rng.uniform(0.01, reach, len(points))
    assert all(clear(p, r) for p, r, s in zip(points, smaller, screened, strict=True) if s)
    nothing = capsules.as_capsules(centers[:0], radii[:0], NO_WALLS)
    assert derive._screen(points, nothing, reach) == [True] * 3000


@pytest.mark.parametrize("seed", range(4))
def test_start_check_names_the_deepest_overlap_of_the_dense_table(seed):
    """The start check over capsules (k-d trees) against the plain N x (M + W) table of
    obstacle and wall gaps: it names the agent and the obstacle or wall of the table's
    smallest gap (ties to the first in agent-major order, as ``numpy.argmin`` picks)."""
    rng = np.random.default_rng(seed)
    positions = rng.uniform(0, 10, (503, 2))
    positions[400] = positions[17]                         # ties: the first one counts
    radius = rng.uniform(0.1, 0.3, 503)
    radius[400] = radius[17]
    centers, radii = rng.uniform(0, 10, (5, 2)), rng.uniform(0.2, 0.6, 5)
    walls = (rng.uniform(0, 10, (9, 2)), rng.uniform(0, 10, (9, 2)), rng.uniform(0.1, 0.2, 9))
    table = np.concatenate([np.linalg.norm(positions[:, None] - centers, axis=2)
                            - radius[:, None] - radii,
                            wall_distance(positions, *walls, radius)], axis=1)
    i, j = np.unravel_index(np.argmin(table), table.shape)
    assert table[i, j] < 0
    named = f"wall {j - 5} " if j >= 5 else f"obstacle {j} "
    with pytest.raises(ScenarioError, match=f"agents\\.positions\\.{i} = .*{named}"):
        derive._check_start(positions, radius, centers, radii, walls, "test")
    clear = table.min(axis=1) >= 0                         # the agents that overlap nothing
    derive._check_start(positions[clear][:1], radius[clear][:1], centers, radii, walls, "test")


def test_sparse_edges_hold_the_entries_of_the_dense_matrix():
    rng = np.random.default_rng(8)
    for n in (1, 2, 7, 40):
        pairs = {(int(i), int(j)) for i, j in rng.integers(0, n, (3 * n, 2)) if i != j}
        edges = [[i, j] if rng.uniform() < 0.5 else [i, j, float(rng.uniform(0.1, 5))]
                 for i, j in sorted(pairs, key=lambda _: rng.uniform())]
        dense = graph.adjacency_from_edges(edges, n)
        sparse = graph.adjacency_from_edges(edges, n, sparse=True)
        assert isinstance(dense, np.ndarray) and sp.issparse(sparse)
        assert sparse.has_canonical_format and sparse.dtype == dense.dtype
        assert np.array_equal(sparse.toarray(), dense)
        expected = np.zeros((n, n))
        for edge in edges:
            expected[edge[0], edge[1]] = edge[2] if len(edge) == 3 else 1.0
        assert np.array_equal(dense, expected)
    with pytest.raises(ValueError, match=r"edge \[1, 1\] is a self loop"):
        graph.adjacency_from_edges([[0, 1], [1, 1]], 3, sparse=True)


def test_edge_graphs_beyond_the_dense_limit_are_sparse(monkeypatch):
    raw = {"agents": {"count": 30, "radius": 0.2, "leader": 0,
                      "positions": [[float(i), 0.0] for i in range(30)]},
           "graph": {"edges": [[i, i - 1] for i in range(1, 30)] + [[0, 29, 2.0]]},
           "formation": {"shape": "line", "spacing": 1.0}, "goal": {"x": 15.0, "y": 5.0}}
    dense = pmform.Scenario.from_dict(raw).adjacency
    monkeypatch.setattr(derive, "MAX_DENSE_GRAPH", 29)
    sparse = pmform.Scenario.from_dict(raw).adjacency
    assert isinstance(dense, np.ndarray) and sp.issparse(sparse)
    assert np.array_equal(sparse.toarray(), dense)
    assert dense[0].sum() == 0                     # the leader listens to no one


def reference_as_adjacency_checks(A):
    """The dense checks as first written, over the list of non-zero entries."""
    rows, cols = np.nonzero(A)
    values = A[rows, cols]
    checks = ((~np.isfinite(values), "is not finite; entries must be finite numbers"),
              (values < 0, "is negative; weights must be >= 0"),
              (rows == cols, "is on the diagonal (a self loop); the diagonal must be 0"))
    for bad, problem in checks:
        if bad.any():
            k = np.flatnonzero(bad)[0]
            return f"adjacency entry A[{rows[k]}, {cols[k]}] = {values[k]} {problem}"
    return None


def test_dense_adjacency_checks_name_the_entry_the_non_zero_list_names():
    rng = np.random.default_rng(9)
    seen = set()
    for trial in range(300):
        n = int(rng.integers(1, 9))
        A = rng.choice([0.0, 0.0, 1.0, 0.5, 3.0], size=(n, n))
        if trial % 2:
            np.fill_diagonal(A, 0.0)
        for _ in range(int(rng.integers(0, 3))):
            A[rng.integers(n), rng.integers(n)] = rng.choice([np.nan, np.inf, -np.inf, -1.0,
                                                              -0.0, 2.0])
        expected = reference_as_adjacency_checks(A)
        if expected is None:
            assert np.array_equal(graph.as_adjacency(A), A)
        else:
            with pytest.raises(ValueError) as refused:
                graph.as_adjacency(A)
            assert str(refused.value) == expected
            seen.add(next(p for p in ("finite", "negative", "diagonal") if p in expected))
    assert seen == {"finite", "negative", "diagonal"}     # each check refused something


def test_dense_laplacian_is_diag_minus_a_bit_for_bit():
    rng = np.random.default_rng(10)
    for n in (1, 3, 20):
        A = rng.choice([0.0, 0.0, 1.0, 0.1, 7.3], size=(n, n))
        np.fill_diagonal(A, 0.0)
        L = graph.laplacian(A)
        expected = np.diag(A.sum(axis=1)) - A
        assert L.dtype == expected.dtype and L.tobytes() == expected.tobytes()  # signed zeros
        assert np.array_equal(A, graph.as_adjacency(A))   # the input is left alone


# ------------------------------------------------------------------- the pymunk world

class OneByOne(World):
    """The world built agent by agent (a Body, its position and velocity, a Circle, one
    ``Space.add`` each), as before the batched build: the reference."""

    def _add_agents(self, positions, velocities):
        pymunk = world_module.pymunk
        bodies = []
        for i in range(len(positions)):
            body = pymunk.Body(self.mass[i], float("inf"))
            body.position = tuple(positions[i])
            body.velocity = tuple(velocities[i])
            self._add(pymunk.Circle(body, self.radius[i]), AGENT, i, body)
            bodies.append(body)
        return bodies


@pytest.mark.parametrize("batch", [True, False])
def test_batched_world_build_runs_as_the_agent_by_agent_build(batch):
    rng = np.random.default_rng(12)
    n, side = 400, 22.0
    cols = 20
    start = (np.column_stack([np.arange(n) % cols, np.arange(n) // cols]) * (side / cols)
             + rng.uniform(-0.1, 0.1, (n, 2)))
    velocity = rng.normal(0, 2, (n, 2))
    kwargs = dict(radius=rng.uniform(0.3, 0.5, n), mass=rng.uniform(0.5, 2.0, n),
                  obstacle_centers=[[11.0, 11.0], [5.0, 16.0]], obstacle_radii=[2.0, 1.0],
                  obstacle_moving=np.array([False, True]),
                  walls=(np.array([[0.0, -1.0]]), np.array([[side, -1.0]]), np.array([0.3])),
                  batch=batch)
    runs = []
    for kind in (World, OneByOne):
        world = kind(start, velocity, **kwargs)
        world.set_obstacle_velocities([1], np.array([[1.0, -0.5]]))
        path = []
        for _ in range(150):
            x, v = world.state()
            path.append(np.concatenate([x, v]))
            world.apply_accelerations(np.array([side / 2, side / 2]) - x - 0.3 * v)
            world.step(0.01)
        # a snapshot (freeing a space closes its open contacts, see sim/loop.py)
        runs.append((np.array(path), [dataclasses.replace(e) for e in world.contacts.episodes],
                     [world.contacts.labels[s] for s in world.space.shapes]))
    (path, episodes, labels), (path_ref, episodes_ref, labels_ref) = runs
    assert np.array_equal(path, path_ref)
    assert episodes == episodes_ref and len(episodes) > 100
    assert labels == labels_ref


# ---------------------------------------------------------------- scaling: work, memory

class _CountingCells(dict):
    """The grid's cells, counting the placed agents handed out for comparison."""

    handed_out = 0

    def get(self, key, default=None):
        found = super().get(key, default)
        _CountingCells.handed_out += len(found)
        return found


class _CountingGrid(derive._Grid):
    def __init__(self, *args):
        super().__init__(*args)
        self.cells = _CountingCells()


def _random_raw(n, coverage=0.3, seed=0):
    side = math.sqrt(n * math.pi * 0.25 / coverage)
    return {"simulation": {"duration": 0.01, "seed": seed},
            "agents": {"count": n, "radius": 0.5, "box": [0.0, 0.0, side, side], "leader": 0},
            "graph": {"kind": "knn", "k": 6}, "formation": {"shape": "grid", "spacing": 2.0},
            "obstacles": [{"x": side * (0.2 + 0.06 * j), "y": side / 2, "radius": 1.5}
                          for j in range(10)],
            "walls": [{"a": [-1.0, -1.0], "b": [side + 1, -1.0]}],
            "goal": {"x": side / 2, "y": side + 5.0}}


def test_random_placement_compares_each_candidate_with_a_bounded_number_of_agents(monkeypatch):
    monkeypatch.setattr(derive, "_Grid", _CountingGrid)
    compared = {}
    for n in (5_000, 20_000):
        _CountingCells.handed_out = 0
        pmform.Scenario.from_dict(_random_raw(n))
        compared[n] = _CountingCells.handed_out
    # at a fixed density each candidate meets a few agents: linear in N. Against every
    # placed agent it would be N² / 2 (16 times more for 4 times the agents).
    assert compared[20_000] / compared[5_000] < 8
    assert compared[20_000] < 20 * 20_000


def test_memory_of_load_and_world_is_linear(monkeypatch):
    n = 20_000
    # an edge list beyond the dense limit: a dense matrix would be 8 n² bytes, 3.2 GB
    edges = {"simulation": {"duration": 0.01},
             "agents": {"count": n, "radius": 0.5, "leader": 0,
                        "positions": [[3.0 * (i % 150), 3.0 * (i // 150)] for i in range(n)]},
             "graph": {"edges": [[i, i - 1] for i in range(1, n)]},
             "formation": {"shape": "wedge", "spacing": 2.0},
             "goal": {"x": 225.0, "y": 200.0}}
    tracemalloc.start()
    try:
        scenario = pmform.Scenario.from_dict(edges)
        peak_edges = tracemalloc.get_traced_memory()[1]
        tracemalloc.reset_peak()
        del scenario
        scenario = pmform.Scenario.from_dict(_random_raw(n))
        world = build_world(scenario)
        peak_random = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert sp.issparse(scenario.adjacency) and len(world.bodies) == n
    # measured: about 0.25 kB and 2.7 kB per agent (most of the latter pymunk's objects)
    assert peak_edges < 4_000 * n
    assert peak_random < 8_000 * n


# --------------------------------------------------------------------- 100 000 agents

def test_hundred_thousand_agents_load_and_take_a_step():
    n = 100_000
    scenario = pmform.Scenario.from_dict(_random_raw(n, coverage=0.15, seed=3))
    x = scenario.positions
    assert x.shape == (n, 2) and sp.issparse(scenario.adjacency)
    pairs = cKDTree(x).query_pairs(1.0, output_type="ndarray")
    assert len(pairs) == 0                                     # no two starts overlap
    result = pmform.simulate(scenario)
    assert result.metrics["status"] == "finished" and result.metrics["steps"] == 1
    assert result.positions.shape[1:] == (n, 2)
    assert np.isfinite(result.positions).all()
