"""Tests of pmform.kernels, the compiled per-step loops.

Each kernel is checked against an independent oracle: brute force over all pairs for the
distances, the dense matrix product for the consensus law, the NumPy statement of the
switching scheme (``pmform.core.switching``, on ``potentials.plan_headings``) for the compiled
planner, and plain NumPy expressions for the rest. Random cases are seeded.
"""

import doctest
import math

import numpy as np
import pytest
import scipy.sparse

from pmform import formation, kernels, potentials
from pmform.core import switching
from pmform.sim.proximity import AgentClearance


def brute_gaps(x, radius):
    """Surface gap of every pair ``i < j`` (all N² distances, then the upper triangle)."""
    i, j = np.triu_indices(len(x), k=1)
    gap = np.hypot(*(x[i] - x[j]).T) - radius[i] - radius[j]
    return dict(zip(zip(i.tolist(), j.tolist(), strict=True), gap.tolist(), strict=True))


def brute_min_gap(x, radius, cap):
    i, j = np.triu_indices(len(x), k=1)
    return min(float((np.hypot(*(x[i] - x[j]).T) - radius[i] - radius[j]).min()), cap)


def layout(seed, kind):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 160))
    if kind == "uniform":
        x = rng.uniform(0, 60, (n, 2))
    elif kind == "clustered":                   # a few dense clumps far apart
        x = rng.normal(0, 1.5, (n, 2)) + 200 * rng.integers(0, 3, (n, 1))
    elif kind == "far_apart":                   # one agent ran away: a huge bounding box
        x = rng.uniform(0, 30, (n, 2))
        x[0] = [9000.0, -7000.0]
    else:
        x = rng.uniform(0, 5, (n, 2))
    return x, rng.uniform(0.1, 1.0, n)


LAYOUTS = ["uniform", "clustered", "far_apart", "overlapping"]


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("kind", LAYOUTS)
def test_close_pairs_match_brute_force(seed, kind):
    x, radius = layout(seed, kind)
    truth = brute_gaps(x, radius)
    for limit in (-0.5, 0.0, 0.7, 3.0, 12.0):
        first, second, gap, finite = kernels.close_pairs(x, radius, limit)
        assert finite
        got = dict(zip(zip(first.tolist(), second.tolist(), strict=True), gap.tolist(),
                       strict=True))
        want = {pair: g for pair, g in truth.items() if g < limit}
        assert got.keys() == want.keys()
        for pair, g in want.items():
            assert got[pair] == pytest.approx(g, abs=1e-12)


def test_close_pairs_degenerate_cases():
    radius = np.full(3, 0.5)
    assert len(kernels.close_pairs(np.zeros((1, 2)), radius[:1], 5.0)[2]) == 0
    first, second, gap, _ = kernels.close_pairs(np.zeros((2, 2)), radius[:2], 5.0)
    assert (first.tolist(), second.tolist(), gap.tolist()) == ([0], [1], [-1.0])
    # zero radii and coincident points
    first, second, gap, _ = kernels.close_pairs(np.array([[0.0, 0], [3, 0], [3, 0]]),
                                                np.zeros(3), 0.5)
    assert (first.tolist(), second.tolist(), gap.tolist()) == ([1], [2], [0.0])
    assert not kernels.close_pairs(np.array([[0.0, 0.0], [np.nan, 1.0]]), radius[:2], 5.0)[3]
    assert not kernels.close_pairs(np.array([[-1e308, 0.0], [1e308, 0.0]]), radius[:2], 5.0)[3]
    # many pairs: the output grows past its first allocation
    x = np.zeros((60, 2))
    assert len(kernels.close_pairs(x, np.full(60, 0.5), 1.0)[2]) == 60 * 59 // 2


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("kind", LAYOUTS)
def test_agent_clearance_follows_moving_agents_exactly(seed, kind):
    """The Verlet list gives the brute-force minimum at every step of a random walk in
    which the team drifts, spreads and crowds."""
    rng = np.random.default_rng(seed)
    x, radius = layout(seed, kind)
    clearance = AgentClearance(radius, horizon=5.0)
    velocity = rng.normal(0, 0.5, x.shape)
    for step in range(150):
        squeeze = 0.02 if step < 75 else -0.02      # crowd, then spread
        x = x + 0.1 * velocity + rng.normal(0, 0.03, x.shape) + [0.4, 0.0]
        x = x - squeeze * (x - x.mean(axis=0))
        assert clearance.min_gap(x) == pytest.approx(brute_min_gap(x, radius, 5.0), abs=1e-12)


def test_agent_clearance_reuses_its_list_while_the_team_moves_together():
    rng = np.random.default_rng(1)
    x, radius = rng.uniform(0, 40, (80, 2)), np.full(80, 0.5)
    clearance = AgentClearance(radius, horizon=5.0, skin=1.0)
    rebuilds = 0
    for _ in range(100):               # 20 m of common motion, 1 cm of jitter per step
        x = x + [0.2, 0.1] + rng.normal(0, 0.01, x.shape)
        built = clearance._built_at
        assert clearance.min_gap(x) == pytest.approx(brute_min_gap(x, radius, 5.0), abs=1e-12)
        rebuilds += clearance._built_at is not built
    assert rebuilds <= 5


def test_agent_clearance_edge_cases():
    assert AgentClearance([0.5], 5.0).min_gap(np.zeros((1, 2))) == 5.0
    far = np.array([[0.0, 0.0], [100.0, 0.0]])
    assert AgentClearance([0.5, 0.5], 5.0).min_gap(far) == 5.0
    assert np.isnan(AgentClearance([0.5, 0.5], 5.0).min_gap(np.array([[0.0, 0.0],
                                                                      [np.inf, 0.0]])))


def capsule_case(seed):
    """Random agents, circles (zero-length capsules) and walls, one capsule list of pairs."""
    rng = np.random.default_rng(seed)
    x, radius = rng.uniform(-5, 25, (30, 2)), rng.uniform(0.2, 0.8, 30)
    centers = rng.uniform(0, 20, (7, 2))
    starts, ends = rng.uniform(0, 20, (4, 2)), rng.uniform(0, 20, (4, 2))
    ends[3] = starts[3]                                     # a wall of zero length
    capsule_starts = np.concatenate([centers, starts])
    capsule_ends = np.concatenate([centers, ends])
    radii = rng.uniform(0.1, 3.0, 11)
    is_wall = np.arange(11) >= 7
    agent, capsule = rng.integers(0, 30, 60), rng.integers(0, 11, 60)
    every = np.concatenate(                                # the NumPy statements, (30, 11)
        [potentials.surface_distance(x, centers, radii[:7], radius),
         potentials.wall_distance(x, starts, ends, radii[7:], radius)], axis=1)
    return (x, agent, capsule, capsule_starts, capsule_ends, radius[agent] + radii[capsule],
            is_wall, every[agent, capsule])


def test_listed_gaps_of_circles_and_walls_and_flags():
    x, agent, capsule, starts, ends, radius_sum, is_wall, expected = capsule_case(3)
    gap = kernels.listed_gaps(x, agent, capsule, starts, ends, radius_sum)
    np.testing.assert_allclose(gap, expected, rtol=0, atol=1e-12)
    assert len(kernels.listed_gaps(x, agent[:0], capsule[:0], starts, ends,
                                   radius_sum[:0])) == 0
    built = x + [0.3, 0.4]                                 # every agent moved 0.5
    stale, current_gap = kernels.current_listed_gaps(
        x, built, 0.5 + 1e-9, starts, starts.copy(), agent, capsule, ends, radius_sum)
    assert not stale
    np.testing.assert_array_equal(current_gap, gap)
    assert kernels.current_listed_gaps(x, built, 0.49, starts, starts, agent, capsule, ends,
                                       radius_sum)[0]
    moved = starts.copy()
    moved[2] += [0.0, 0.6]                                 # an obstacle moved 0.6
    assert kernels.current_listed_gaps(x, x, 0.5, starts, moved, agent, capsule, ends,
                                       radius_sum)[0]
    # the minima over obstacles and walls, the same gaps, and how far things moved
    smallest, smallest_wall, distance = kernels.listed_capsule_minima(
        x, built, starts, moved, agent, capsule, ends, radius_sum, is_wall)
    assert smallest == gap[~is_wall[capsule]].min()
    assert smallest_wall == gap[is_wall[capsule]].min()
    assert distance == pytest.approx(0.5 + 0.6, abs=1e-12)
    assert kernels.listed_capsule_minima(x, x, starts, starts, agent[:0], capsule[:0], ends,
                                         radius_sum[:0], is_wall) == (np.inf, np.inf, 0.0)
    x[agent[0], 0] = np.nan                    # the minimum of its pair's kind, and the move
    minima = kernels.listed_capsule_minima(x, built, starts, starts, agent, capsule, ends,
                                           radius_sum, is_wall)
    assert np.isnan(minima[1 if is_wall[capsule[0]] else 0]) and np.isnan(minima[2])
    for distance in (4.0, -10.0):
        out, anyone = kernels.flag_agents(30, agent, gap, distance)
        truth = np.zeros(30, dtype=bool)
        truth[agent[expected < distance]] = True
        np.testing.assert_array_equal(out, truth)
        assert anyone == truth.any()


def test_moved_beyond():
    x0 = np.zeros((5, 2))
    x = x0.copy()
    x[3] = [0.6, 0.8]                                      # moved exactly 1.0
    assert not kernels.moved_beyond(x, x0, 1.0)
    assert kernels.moved_beyond(x, x0, 0.999)
    x[1, 0] = np.nan
    assert kernels.moved_beyond(x, x0, 10.0)


@pytest.mark.parametrize("seed", range(3))
def test_laplacian_feedback_matches_dense_product(seed):
    rng = np.random.default_rng(seed)
    n = 40
    adjacency = rng.uniform(0.1, 2.0, (n, n)) * (rng.random((n, n)) < 0.15)
    np.fill_diagonal(adjacency, 0.0)
    lap = np.diag(adjacency.sum(axis=1)) - adjacency
    x, v, h = (rng.normal(size=(n, 2)) for _ in range(3))
    alpha, beta = 1.3, 0.7
    csr = scipy.sparse.csr_array(lap)
    u = kernels.laplacian_feedback(csr.indptr, csr.indices, csr.data, x, v, h, alpha, beta)
    np.testing.assert_allclose(u, -alpha * lap @ (x - h) - beta * lap @ v, atol=1e-12)


def switching_case(seed, kind, leader):
    """A random team near random obstacles and walls, with per-agent neighbour lists."""
    rng = np.random.default_rng(seed)
    params = potentials.PotentialParams(kind=kind, headings=int(rng.integers(3, 40)),
                                        sigma=float(rng.uniform(1, 5)), rho0=6.0)
    n, m, n_walls = 12, 9, 3
    case = dict(
        params=params, leader=leader, x=rng.uniform(0, 30, (n, 2)), v=rng.normal(0, 1, (n, 2)),
        goal=rng.uniform(0, 30, 2), offsets=rng.uniform(-4, 4, (n, 2)),
        centers=rng.uniform(0, 30, (m, 2)), radii=rng.uniform(0.5, 3.0, m),
        radius=rng.uniform(0.2, 0.8, n), near=rng.random(n) < 0.5,
        walls=(rng.uniform(0, 30, (n_walls, 2)), rng.uniform(0, 30, (n_walls, 2)),
               rng.uniform(0.1, 0.5, n_walls)),
        gains=np.array([1.5, 3.0, 2.0, 10.0]))   # track_gain, max_speed, cruise, slow radius
    case["near"][0] = True
    # each agent's capsules: some circles, circle 8 for everyone, some walls (rows 9..11)
    case["seen"] = [sorted(o for o in range(8) if rng.random() < 0.6) for _ in range(n)]
    case["seen_walls"] = [sorted(w for w in range(n_walls) if rng.random() < 0.5)
                          for _ in range(n)]
    return case


def run_switching(case, consensus_rows):
    p, n = case["params"], len(case["x"])
    m = len(case["radii"])
    lists = [seen + [8] + [m + w for w in walls]
             for seen, walls in zip(case["seen"], case["seen_walls"], strict=True)]
    first = np.cumsum([0] + [len(c) for c in lists])
    capsule = np.array([c for listed in lists for c in listed], dtype=np.intp)
    starts, ends, thickness = case["walls"]
    potential = np.array([p.step, p.w_a, *p.arguments()])
    term, _ = kernels.kind_callbacks(p.kind)
    return kernels.switching_inputs(
        consensus_rows.copy(), np.full(n, -1, dtype=np.int8), case["x"], case["v"],
        case["near"], -1 if case["leader"] is None else case["leader"], case["goal"],
        case["offsets"], first, capsule, np.concatenate([case["centers"], starts]),
        np.concatenate([case["centers"], ends]), np.concatenate([case["radii"], thickness]),
        case["radius"], potentials.heading_directions(p.headings), term, potential,
        np.zeros(n + 1, np.int64), np.zeros(0, np.int64), term, np.zeros(3), case["gains"],
        (0, 1, 2))


@pytest.mark.parametrize("kind", ["gaussian", "classical"])
@pytest.mark.parametrize("leader", [None, 3])
@pytest.mark.parametrize("seed", range(3))
def test_switching_inputs_match_the_numpy_statement_of_the_scheme(kind, leader, seed):
    case = switching_case(seed, kind, leader)
    consensus_rows = np.random.default_rng(99).normal(size=case["x"].shape)
    u, modes = run_switching(case, consensus_rows)
    starts, ends, thickness = case["walls"]

    def obstacles_of(i):
        seen, w = case["seen"][i] + [8], case["seen_walls"][i]
        return (case["centers"][seen], case["radii"][seen],
                (starts[w], ends[w], thickness[w]) if w else None)

    expected_u, expected_modes = switching.switching_scheme(
        case["x"], case["v"], consensus_rows, case["near"], leader, case["goal"],
        case["offsets"], case["radius"], case["params"], case["gains"], obstacles_of)
    np.testing.assert_allclose(u, expected_u, atol=1e-12)
    np.testing.assert_array_equal(modes, expected_modes)
    clear_followers = ~case["near"] & (np.arange(len(u)) != leader)
    np.testing.assert_array_equal(u[clear_followers], consensus_rows[clear_followers])


@pytest.mark.parametrize("leader", [None, 2])
def test_formation_summary_matches_formation_module(leader):
    rng = np.random.default_rng(5)
    h = formation.offsets("grid", 9, spacing=2.0, leader=leader)
    x = h + rng.normal(0, 0.4, h.shape) + [30.0, -4.0]
    goal = np.array([35.0, 2.0])
    error, cx, cy, spread, leader_distance = kernels.formation_summary(
        x, h, -1 if leader is None else leader, goal)
    assert error == pytest.approx(formation.formation_error(x, h, leader), rel=1e-12)
    np.testing.assert_allclose([cx, cy], formation.reference(x, h, leader), rtol=1e-12)
    assert spread == np.abs(x - goal).max()
    if leader is None:
        assert np.isnan(leader_distance)
    else:
        assert leader_distance == pytest.approx(np.linalg.norm(x[leader] - goal), rel=1e-12)
    x[4, 1] = np.inf
    assert np.isnan(kernels.formation_summary(x, h, 0, goal)[3])


def test_gather_state():
    rows = np.arange(24, dtype=float).reshape(6, 4)
    index = np.array([4, 1, 2], dtype=np.intp)
    recording = np.full((2, 3, 2), np.nan)
    x, v = recording[1], np.empty((3, 2))                 # into a row of a recording
    kernels.gather_state(rows, index, x, v)
    np.testing.assert_array_equal(recording[1], rows[index, 0:2])
    np.testing.assert_array_equal(v, rows[index, 2:4])
    assert np.isnan(recording[0]).all()


def test_cached_finds_the_compiled_kernels(tmp_path):
    kernels.moved_beyond(np.zeros((1, 2)), np.zeros((1, 2)), 1.0)      # compiled or loaded
    assert kernels.cached()
    assert not kernels.cached(tmp_path)                                 # an empty cache


def test_every_registered_kind_compiles_to_the_same_values_as_its_numpy_form():
    from pmform.core import kinds

    rng = np.random.default_rng(5)
    d2 = rng.uniform(0.0, 400.0, 50)
    args = {"gaussian": (100.0, 4.0, 0.0), "classical": (50.0, 8.0, 1e-3)}
    for kind in kinds.KINDS:
        value, slope = kernels.kind_callbacks(kind.name)
        for compiled, plain in ((value, kind.value), (slope, kind.slope)):
            got = [compiled(d, 1.0, 0.5, *args[kind.name]) for d in d2]
            # NumPy's vectorised exp may differ from the scalar one in the last bit
            np.testing.assert_allclose(got, plain(d2, 1.0, 0.5, *args[kind.name]), rtol=1e-14)
    with pytest.raises(ValueError, match="potential.kind = 'nope': expected one of"):
        kernels.kind_callbacks("nope")


def test_the_speed_rules_by_hand_and_their_doctests():
    """Cruise 2 m/s slowing inside 10 m; approach at gain 2 capped at 4 m/s."""
    assert switching.cruise_speed(3.0, 2.0, 10.0) == pytest.approx(0.6)
    assert switching.cruise_speed(0.0, 2.0, 10.0) == 0.0
    assert switching.approach_speed(3.0, 2.0, 4.0) == 4.0
    assert switching.approach_speed(1.5, 2.0, 4.0) == 3.0
    assert doctest.testmod(switching).failed == 0


@pytest.mark.parametrize("kind", ["gaussian", "classical"])
def test_potential_gradient_over_lists_matches_the_numpy_gradient(kind):
    """The blended law's compiled gradient against the dense NumPy statement (eq. 21, 9)."""
    rng = np.random.default_rng(11)
    n, m, w = 30, 12, 3
    x = rng.uniform(-20, 20, (n, 2))
    centers, radii = rng.uniform(-20, 20, (m, 2)), rng.uniform(0.5, 2.0, m)
    starts, ends = rng.uniform(-20, 20, (w, 2)), rng.uniform(-20, 20, (w, 2))
    thickness, radius = rng.uniform(0.1, 0.5, w), rng.uniform(0.3, 0.8, n)
    p = potentials.PotentialParams(kind=kind, w2=100.0, sigma=4.0, eta=50.0, rho0=8.0)
    capsule = np.tile(np.arange(m + w), n)               # every capsule listed for everyone
    first = np.arange(n + 1) * (m + w)
    _, slope = kernels.kind_callbacks(kind)
    got = kernels.potential_gradient(x, first, capsule, np.concatenate([centers, starts]),
                                     np.concatenate([centers, ends]),
                                     np.concatenate([radii, thickness]), radius, slope,
                                     np.array(p.arguments()))
    want = (potentials.obstacle_gradient(x, centers, radii, radius, p)
            + potentials.wall_gradient(x, starts, ends, thickness, radius, p))
    assert np.abs(want).max() > 1e-3                   # the case exercises the potential
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())


@pytest.mark.parametrize("kind", ["gaussian", "classical"])
def test_field_at_one_point_matches_the_numpy_potential_and_gradient(kind):
    """The escape's compiled field at a point against the NumPy statement (eq. 21, 9):
    circles and walls, value and gradient."""
    rng = np.random.default_rng(12)
    m, w = 9, 3
    centers, radii = rng.uniform(-10, 10, (m, 2)), rng.uniform(0.5, 2.0, m)
    starts, ends = rng.uniform(-10, 10, (w, 2)), rng.uniform(-10, 10, (w, 2))
    thickness = rng.uniform(0.1, 0.5, w)
    p = potentials.PotentialParams(kind=kind, w2=100.0, sigma=4.0, eta=50.0, rho0=8.0)
    term, slope = kernels.kind_callbacks(kind)
    for point in rng.uniform(-12, 12, (20, 2)):
        value, gx, gy = kernels.field_at(point[0], point[1], 0.6,
                                         np.concatenate([centers, starts]),
                                         np.concatenate([centers, ends]),
                                         np.concatenate([radii, thickness]), term, slope,
                                         np.array(p.arguments()))
        want_value = (potentials.obstacle_potential(point, centers, radii, 0.6, p)
                      + potentials.wall_potential(point, starts, ends, thickness, 0.6, p))
        want_grad = (potentials.obstacle_gradient(point, centers, radii, 0.6, p)
                     + potentials.wall_gradient(point, starts, ends, thickness, 0.6, p))
        np.testing.assert_allclose(value, want_value, rtol=1e-12)
        np.testing.assert_allclose([gx, gy], want_grad, rtol=1e-12,
                                   atol=1e-12 * np.abs(want_grad).max())


def test_boundary_inputs_match_the_numpy_statement():
    """The following agents' inputs (``pmform.sim.escape``) against the NumPy statement:
    ``k_v·(speed·unit(τ - κ(U - U_hit)/|g|·ĝ) - v) + team``, τ = side·ĝ⊥, the leader at the
    cruise speed, the others at the top speed; the rows of agents not following untouched."""
    rng = np.random.default_rng(5)
    n, m = 12, 6
    centers, radii = rng.uniform(-10, 10, (m, 2)), rng.uniform(0.5, 2.0, m)
    p = potentials.PotentialParams(kind="gaussian", w2=100.0, sigma=4.0)
    term, slope = kernels.kind_callbacks("gaussian")
    x, v = rng.uniform(-12, 12, (n, 2)), rng.normal(size=(n, 2))
    radius = rng.uniform(0.5, 1.0, n)
    following = rng.random(n) < 0.6
    following[0] = True
    side, level = rng.choice([-1.0, 1.0], n), rng.uniform(0, 50, n)
    team, u = rng.normal(size=(n, 2)), rng.normal(size=(n, 2))
    got = u.copy()
    kernels.boundary_inputs(got, x, v, following, side, level, centers, centers, radii,
                            radius, term, slope, np.array(p.arguments()), 0, 1.0, 2.0, 4.0,
                            2.5, team)
    for i in range(n):
        if not following[i]:
            np.testing.assert_array_equal(got[i], u[i])
            continue
        value = potentials.obstacle_potential(x[i], centers, radii, radius[i], p)
        g = potentials.obstacle_gradient(x[i], centers, radii, radius[i], p)
        normal = g / np.linalg.norm(g)
        direction = side[i] * np.array([-normal[1], normal[0]]) - (
            (value - level[i]) / np.linalg.norm(g) * normal)
        speed = 2.0 if i == 0 else 4.0
        want = 2.5 * (speed * direction / np.linalg.norm(direction) - v[i]) + team[i]
        np.testing.assert_allclose(got[i], want, rtol=1e-9, atol=1e-12)
    assert following.sum() < n


def test_the_escape_watch_anchors_only_agents_near_an_obstacle():
    """An agent away from every obstacle has no anchor, so its trap clock starts when it
    comes near (``kernels.escape_watch``); one near is anchored where it is, at that time,
    and trapped once it has stayed still for the wait."""
    from pmform.sim.escape import BoundaryEscape, EscapeParams

    class Control:
        escape_time, escape_progress, escape_limit, escapes = 5.0, 1.0, 120.0, True

    escape = BoundaryEscape(EscapeParams.of([Control]), 3)
    x = np.array([[0.0, 0.0], [10.0, 0.0], [20.0, 0.0]])
    h = np.zeros((3, 2))
    near = np.array([False, True, True])
    goal = np.array([[100.0, 0.0]])
    for t in (0.0, 3.0, 5.5):
        _, marks, acting = escape.watch(x, h, np.zeros(1, np.intp), np.array([-1]), goal,
                                        near, t, np.array([10.0]))
        assert np.isnan(escape.anchor[0, 0]) and (escape.anchor[1:] == x[1:]).all()
        assert (escape.since[1:] == 0.0).all()
    assert marks.tolist() == [0, kernels.TRAP, kernels.TRAP] and acting.tolist() == [True]
    near[:] = [True, False, True]
    _, marks, _ = escape.watch(x, h, np.zeros(1, np.intp), np.array([-1]), goal, near, 6.0,
                               np.array([10.0]))
    assert marks.tolist() == [0, 0, kernels.TRAP]           # agent 0's clock starts now
    assert escape.since[0] == 6.0 and np.isnan(escape.anchor[1, 0])


def _numpy_limit(u, limit):
    """The acceleration limit as NumPy states it: every row scaled by min(1, limit/|u|)."""
    norms = np.sqrt(u[:, 0] * u[:, 0] + u[:, 1] * u[:, 1])
    return u * np.minimum(1.0, limit / np.maximum(norms, 1e-300))[:, None]


@pytest.mark.parametrize("seed", range(4))
def test_limited_rows_fastest_speed_and_input_changes_match_numpy(seed):
    rng = np.random.default_rng(seed)
    u = rng.normal(0.0, 10.0, (50, 2))
    u[3] = 0.0                                          # a zero row stays zero
    u[7] = [3.0, 4.0]                                   # norm 5, at the limit below: kept
    limited = kernels.limited_rows(u, 5.0)
    np.testing.assert_array_equal(limited, _numpy_limit(u, 5.0))
    assert np.all(np.hypot(*limited.T) <= 5.0 * (1 + 1e-15))
    np.testing.assert_array_equal(limited[7], [3.0, 4.0])
    assert kernels.fastest_speed(u) == float(np.sqrt(np.max(u[:, 0] ** 2 + u[:, 1] ** 2)))
    assert kernels.fastest_speed(np.zeros((0, 2))) == 0.0
    changed_by_hand = u.copy()
    changed_by_hand[[2, 9]] += [[0.0, 0.5], [-2.0, 0.0]]
    changed_by_hand[11, 0] += 1e-12                     # below the tolerance
    changed, largest = kernels.input_changes(changed_by_hand, u, 1e-9)
    assert changed == 2 and largest == pytest.approx(2.0, abs=1e-13)
    assert largest == np.abs(changed_by_hand - u).max()     # the NumPy statement, exactly


def test_fastest_speed_and_input_changes_report_a_state_gone_wrong():
    v = np.array([[1.0, 0.0], [np.nan, 0.0], [5.0, 0.0]])
    assert np.isnan(kernels.fastest_speed(v))           # as NumPy's max gives
    assert kernels.fastest_speed(np.array([[np.inf, 0.0], [1.0, 0.0]])) == np.inf
    changed, largest = kernels.input_changes(v, np.zeros((3, 2)), 1e-9)
    assert changed == 2 and np.isnan(largest)
    late = np.array([[1.0, 0.0], [0.0, np.nan]])       # nan in the second component too
    assert np.isnan(kernels.input_changes(late, np.zeros((2, 2)), 1e-9)[1])


def test_slot_limits_compiled_as_the_numpy_statement():
    from pmform.sim.control import slot_limits
    rng = np.random.default_rng(4)
    offsets, radius = rng.uniform(-30, 30, (200, 2)), rng.uniform(0.2, 1.0, 200)
    first, second = rng.integers(0, 200, 5000), rng.integers(0, 200, 5000)
    np.testing.assert_array_equal(kernels.slot_limits(offsets, radius, first, second),
                                  slot_limits(offsets, radius, first, second))


def test_blended_leader_input_as_the_numpy_statements():
    from pmform.core import potentials
    from pmform.core.planar import unit
    from pmform.core.switching import cruise_speed, velocity_tracking
    rng = np.random.default_rng(8)
    for k in range(200):
        xl, vl, goal, grad = (rng.normal(0, 30, 2) for _ in range(4))
        if k == 0:
            grad = potentials.attraction_gradient(xl, goal, 0.7) * -1.0   # no descent left
        w_a, cruise, slow, gain = 0.7, rng.uniform(0.5, 3), rng.uniform(1, 40), rng.uniform(1, 5)
        descent = -(potentials.attraction_gradient(xl[None], goal, w_a) + grad[None])
        dx, dy = (goal - xl).tolist()
        speed = cruise_speed(math.sqrt(dx * dx + dy * dy), cruise, slow)
        want = velocity_tracking(vl, speed * unit(descent)[0], gain)
        got = kernels.blended_leader(xl, vl, goal, grad, w_a, cruise, slow, gain)
        assert got == tuple(want.tolist())
