"""Tests of pmform.sim.safety, the control-barrier-function filter.

The oracles are independent of the module: rows worked out by hand, finite differences of
the barrier along the closed-form constant-input trajectory, SciPy's SLSQP on the same QP,
the matrix exponential of the sampled barrier, and a closed loop integrated in NumPy.
"""

import doctest
import math
import os
import statistics
import time

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.optimize import minimize
from scipy.spatial import cKDTree

from pmform.sim import safety
from pmform.sim.safety import (
    BarrierParams,
    CapsulePairs,
    barrier_constraints,
    braking_inputs,
    filter_inputs,
    gains_suit_period,
)

NO_PAIRS = np.empty((0, 2), dtype=int)


def test_doctests():
    assert doctest.testmod(safety).failed == 0


# ---------------------------------------------------------------------------- the rows

def test_two_agent_row_by_hand():
    params = BarrierParams(k0=2.0, k1=3.0, margin=0.1)
    x = [[1.0, 2.0], [3.0, 1.0], [9.0, 9.0]]
    v = [[0.5, -1.0], [-1.0, 0.5], [0.0, 0.0]]
    A, b, h = barrier_constraints(x, v, [0.3, 0.4, 1.0], [[0, 1]], params=params)
    # dp = (-2, 1), dv = (1.5, -1.5), D = 0.8: h = 5 - 0.64, h' = 2 (-3 - 1.5) = -9,
    # b = -(2 * 4.5 + 3 * (-9) + 2 * 4.36) = 9.28
    assert A.shape == (1, 6)
    np.testing.assert_allclose(A.toarray(), [[-4.0, 2.0, 4.0, -2.0, 0.0, 0.0]])
    np.testing.assert_allclose(h, [4.36])
    np.testing.assert_allclose(b, [9.28])


def test_moving_obstacle_row_by_hand():
    obstacles = CapsulePairs.discs(np.array([0]), np.array([[2.0, 0.5]]), np.array([[-0.5, 0.5]]),
                                   np.array([0.5]))
    A, b, h = barrier_constraints([[0.0, 0.0]], [[1.0, 0.0]], 0.25, None, obstacles)
    # dp = (-2, -0.5), dv = (1.5, -0.5), D = 0.75: h = 4.25 - 0.5625, h' = 2 (-3 + 0.25),
    # b = -(2 * 2.5 - 2 * 5.5 + 3.6875)
    np.testing.assert_allclose(A.toarray(), [[-4.0, -1.0]])
    np.testing.assert_allclose(h, [3.6875])
    np.testing.assert_allclose(b, [2.3125])


def test_wall_rows_by_hand_interior_and_end_point():
    walls = CapsulePairs.segments(np.array([0, 1]), np.array([[0.0, 0.0]] * 2),
                                  np.array([[4.0, 0.0]] * 2), np.array([0.1, 0.1]))
    x = [[1.0, 1.0], [5.0, 1.0]]
    v = [[2.0, -0.5], [-1.0, -1.0]]
    A, b, h = barrier_constraints(x, v, 0.4, None, walls)
    # interior: q = (1, 0), dp = (0, 1), D = 0.5, h = 0.75, h' = -1, only the normal
    # velocity counts: b = -(2 * 0.25 - 2 + 0.75) = 0.75.
    # end point: q = (4, 0), dp = (1, 1), h = 1.75, h' = -4, full velocity: b = -(4 - 8 + 1.75)
    np.testing.assert_allclose(A.toarray(), [[0.0, 2.0, 0.0, 0.0], [0.0, 0.0, 2.0, 2.0]])
    np.testing.assert_allclose(h, [0.75, 1.75])
    np.testing.assert_allclose(b, [0.75, 2.25])


def test_rows_in_order_agents_obstacles_walls():
    obstacles = CapsulePairs.discs(np.array([2]), np.array([[0.0, 5.0]]), np.zeros((1, 2)),
                                   np.array([1.0]))
    walls = CapsulePairs.segments(np.array([1]), np.array([[-5.0, -3.0]]),
                                  np.array([[5.0, -3.0]]), np.array([0.0]))
    x = [[0.0, 0.0], [2.0, 0.0], [0.0, 2.0]]
    A, b, h = barrier_constraints(x, np.zeros((3, 2)), 0.5, [[0, 1]],
                                  obstacles + walls)
    np.testing.assert_allclose(h, [4.0 - 1.0, 9.0 - 2.25, 9.0 - 0.25])
    assert A.shape == (3, 6)
    np.testing.assert_allclose(A.toarray()[1], [0, 0, 0, 0, 0, -6.0])
    np.testing.assert_allclose(A.toarray()[2], [0, 0, 0, 6.0, 0, 0])


def _barriers_along(t, x, v, u, radius, pairs, obstacles, walls, margin):
    """h of every pair at time t along p(t) = x + v t + u t^2 / 2 (independent statement)."""
    p = x + v * t + 0.5 * u * t * t
    r = np.broadcast_to(radius, (len(x),))
    out = []
    for i, j in pairs:
        d = p[i] - p[j]
        out.append(d @ d - (r[i] + r[j] + margin) ** 2)
    for a, c, _, w, R in zip(*obstacles, strict=True):
        d = p[a] - (c + w * t)
        out.append(d @ d - (r[a] + R + margin) ** 2)
    for a, s, e, _, R in zip(*walls, strict=True):
        seg = e - s
        tau = min(1.0, max(0.0, (p[a] - s) @ seg / (seg @ seg)))
        d = p[a] - (s + tau * seg)
        out.append(d @ d - (r[a] + R + margin) ** 2)
    return np.array(out)


@pytest.mark.parametrize("seed", range(6))
def test_second_derivative_by_finite_differences(seed):
    rng = np.random.default_rng(seed)
    n = 4
    x = rng.uniform(-3, 3, (n, 2))
    v = rng.normal(0, 1, (n, 2))
    u = rng.normal(0, 1, (n, 2))
    radius = rng.uniform(0.1, 0.4, n)
    pairs = np.array([[0, 1], [0, 3], [1, 2], [2, 3]])
    obstacles = CapsulePairs.discs(np.array([0, 2]), rng.uniform(-4, 4, (2, 2)),
                                   rng.normal(0, 1, (2, 2)), rng.uniform(0.2, 1.0, 2))
    # a wall whose nearest point to agent 1 is inside it, one whose nearest point to agent 3
    # is its end point
    walls = CapsulePairs.segments(np.array([1, 3]),
                                  np.array([x[1] + [-2.0, -1.0], x[3] + [0.7, 0.9]]),
                                  np.array([x[1] + [3.0, -1.5], x[3] + [3.0, 2.0]]),
                                  np.array([0.1, 0.2]))
    params = BarrierParams(k0=1.7, k1=2.9, margin=0.05)
    A, b, h = barrier_constraints(x, v, radius, pairs, obstacles + walls, params)

    def at(t):
        return _barriers_along(t, x, v, u, radius, pairs, obstacles, walls, params.margin)

    dt = 1e-4
    np.testing.assert_allclose(at(0.0), h, rtol=1e-12, atol=1e-12)
    h_dot = (at(dt) - at(-dt)) / (2 * dt)
    h_ddot = (at(dt) - 2 * at(0.0) + at(-dt)) / dt**2
    # A u - b = h'' + k1 h' + k0 h for the held input u
    np.testing.assert_allclose(A @ u.ravel() - b, h_ddot + params.k1 * h_dot + params.k0 * h,
                               rtol=1e-5, atol=1e-4)


# ---------------------------------------------------------------------------- the filter

def crowd(n, seed, spacing=1.15, radius=0.5, jitter=0.05, speed=0.5, reach=2.0,
          obstacles=False, walls=False):
    """A crowded arrangement: a jittered grid of agents 0.15 m apart, random velocities,
    nominal inputs 2 (v_goal - v) with v_goal 1 m/s towards the crowd's centre."""
    rng = np.random.default_rng(seed)
    side = math.ceil(math.sqrt(n))
    x = np.stack(np.divmod(np.arange(n), side), axis=1) * spacing
    x = x + rng.uniform(-jitter, jitter, (n, 2))
    v = rng.normal(0, speed, (n, 2))
    to_centre = x.mean(axis=0) - x
    goal = to_centre / np.maximum(np.linalg.norm(to_centre, axis=1), 1e-9)[:, None]
    u_nom = 2.0 * (goal - v)
    pairs = cKDTree(x).query_pairs(reach, output_type="ndarray").reshape(-1, 2)
    pairs.sort(axis=1)
    ob = wa = None
    if obstacles:      # discs in the gaps between grid cells, coming towards the crowd
        centers = x[:2] + spacing / 2
        near = cKDTree(x).query_ball_point(centers, reach)
        agent = np.concatenate([np.asarray(k, dtype=int) for k in near])
        which = np.repeat(np.arange(2), [len(k) for k in near])
        ob = CapsulePairs.discs(agent, centers[which], np.tile([0.2, 0.1], (len(agent), 1)),
                                np.full(len(agent), 0.05))
    if walls:          # a wall below the crowd, 0.1 m clear of the first row
        low = np.flatnonzero(x[:, 1] < spacing)
        y = x[:, 1].min() - radius - 0.15
        wa = CapsulePairs.segments(low, np.tile([-1.0, y], (len(low), 1)),
                                   np.tile([side * spacing + 1.0, y], (len(low), 1)),
                                   np.full(len(low), 0.05))
    capsules = None if ob is None and wa is None else (
        (ob or CapsulePairs.empty()) + (wa or CapsulePairs.empty()))
    return u_nom, x, v, radius, pairs, capsules


def check_solution(out, u_nom, x, v, radius, pairs, capsules, params, tol):
    """Every barrier row and the limit hold; agents outside every pair keep clipped u_nom."""
    A, b, _ = barrier_constraints(x, v, radius, pairs, capsules, params)
    norms = np.sqrt(np.asarray(A.multiply(A).sum(axis=1)).ravel())
    assert np.all(A @ out.u.ravel() - b >= -tol * norms)
    assert np.all(np.linalg.norm(out.u, axis=1) <= params.accel_limit * (1 + tol))
    free = np.setdiff1d(np.arange(len(x)), np.unique(A.tocoo().col // 2))
    nominal = u_nom[free]
    norm = np.maximum(np.linalg.norm(nominal, axis=1, keepdims=True), 1e-300)
    scale = np.minimum(1, params.accel_limit / norm)
    np.testing.assert_allclose(out.u[free], nominal * scale)


@pytest.mark.parametrize("solver, tol", [("clarabel", 1e-7), ("osqp", 1e-4)])
def test_filtered_inputs_satisfy_every_constraint(solver, tol):
    if solver == "osqp":
        pytest.importorskip("osqp")
    params = BarrierParams(k0=1.0, k1=2.0, margin=0.05, accel_limit=3.0, solver=solver)
    solved = 0
    for seed in range(20):
        case = crowd(30 + seed, seed, obstacles=seed % 2 == 0, walls=seed % 3 == 0)
        out = filter_inputs(*case, params)
        if out.infeasible:
            continue
        solved += 1
        assert out.status == "solved" and out.intervened > 0
        check_solution(out, *case, params, tol)
        assert out.change == pytest.approx(np.linalg.norm(out.u - case[0], axis=1).max())
        assert out.smallest_barrier > 0
    assert solved >= 15


def test_agents_in_no_pair_keep_their_clipped_nominal_input():
    u_nom, x, v, radius, pairs, capsules = crowd(12, 4, obstacles=True)
    far = np.array([[100.0, 0.0], [0.0, 100.0], [-100.0, -100.0]])
    u_far = np.array([[6.0, 8.0], [0.3, -0.4], [0.0, 0.0]])
    case = (np.vstack([u_nom, u_far]), np.vstack([x, far]), np.vstack([v, np.ones((3, 2))]),
            radius, pairs, capsules)
    params = BarrierParams(k0=1.0, k1=2.0, margin=0.05, accel_limit=3.0)
    out = filter_inputs(*case, params)
    assert out.status == "solved"
    np.testing.assert_allclose(out.u[-3:], [[1.8, 2.4], [0.3, -0.4], [0.0, 0.0]], rtol=1e-15)
    check_solution(out, *case, params, 1e-7)


def test_unlimited_acceleration_gives_the_linear_qp():
    params = BarrierParams(k0=1.0, k1=2.0, margin=0.05)
    for seed in range(5):
        case = crowd(25, seed, obstacles=True, walls=True)
        out = filter_inputs(*case, params)
        assert out.status == "solved"
        check_solution(out, *case, params, 1e-7)


def test_nominal_inputs_already_safe_are_kept():
    rng = np.random.default_rng(3)
    x = np.stack(np.divmod(np.arange(16), 4), axis=1) * 5.0
    v = rng.normal(0, 0.1, (16, 2))
    u_nom = rng.normal(0, 0.3, (16, 2))
    pairs = cKDTree(x).query_pairs(6.0, output_type="ndarray")
    params = BarrierParams(accel_limit=2.0)
    out = filter_inputs(u_nom, x, v, 0.5, pairs, params=params)
    assert out.status == "nominal" and not out.infeasible
    assert out.intervened == 0 and out.change == 0.0
    np.testing.assert_array_equal(out.u, u_nom)
    # the solver too returns u_nom when it is feasible
    A, b, _ = barrier_constraints(x, v, 0.5, pairs, params=params)
    for solver, tol in (("clarabel", 1e-6), ("osqp", 1e-4)):
        if solver == "osqp":
            pytest.importorskip("osqp")
        z, status = safety._solve(A, b, u_nom, BarrierParams(accel_limit=2.0, solver=solver))
        assert status == "solved"
        np.testing.assert_allclose(z, u_nom, atol=tol)


def test_no_pairs_and_no_agents():
    u_nom = np.array([[3.0, 4.0], [0.3, 0.4]])
    x, v = np.array([[0.0, 0.0], [10.0, 0.0]]), np.zeros((2, 2))
    out = filter_inputs(u_nom, x, v, 0.5, NO_PAIRS, CapsulePairs.empty(),
                        BarrierParams(accel_limit=1.0))
    assert out.status == "unconstrained" and out.smallest_barrier == math.inf
    np.testing.assert_allclose(out.u, [[0.6, 0.8], [0.3, 0.4]])
    assert out.intervened == 1 and out.change == pytest.approx(4.0)
    out = filter_inputs(np.empty((0, 2)), np.empty((0, 2)), np.empty((0, 2)), 0.5)
    assert out.u.shape == (0, 2) and out.intervened == 0 and out.change == 0.0
    A, b, h = barrier_constraints(np.empty((0, 2)), np.empty((0, 2)), 0.5)
    assert A.shape == (0, 0) and b.shape == h.shape == (0,)


def test_bad_parameters_are_refused():
    for kwargs in ({"k0": 0.0}, {"k1": -1.0}, {"margin": -0.1}, {"accel_limit": 0.0},
                   {"brake_gain": math.inf}, {"solver": "cvxopt"}, {"polygon_sides": 2}):
        with pytest.raises(ValueError):
            BarrierParams(**kwargs)
    with pytest.raises(ValueError, match="itself"):
        barrier_constraints([[0.0, 0.0]], [[0.0, 0.0]], 0.5, [[0, 0]])
    with pytest.raises(ValueError, match="outside"):
        barrier_constraints([[0.0, 0.0]], [[0.0, 0.0]], 0.5, [[0, 1]])


def slsqp(u_nom, A, b, limit):
    """The QP min |u - u_nom|^2 s.t. A u >= b, |u_i| <= limit, by SciPy's SLSQP."""
    A = A.toarray()
    target = u_nom.ravel()
    constraints = [{"type": "ineq", "fun": lambda z: A @ z - b, "jac": lambda z: A}]
    if math.isfinite(limit):
        def room(z):
            return limit**2 - np.sum(z.reshape(-1, 2) ** 2, axis=1)

        def room_jac(z):
            zz = z.reshape(-1, 2)
            J = np.zeros((len(zz), z.size))
            rows = np.arange(len(zz))
            J[rows, 2 * rows], J[rows, 2 * rows + 1] = -2 * zz[:, 0], -2 * zz[:, 1]
            return J

        constraints.append({"type": "ineq", "fun": room, "jac": room_jac})
    res = minimize(lambda z: np.sum((z - target) ** 2), np.zeros_like(target),
                   jac=lambda z: 2 * (z - target), constraints=constraints, method="SLSQP",
                   options={"ftol": 1e-12, "maxiter": 500})
    assert res.success, res.message
    return res.x.reshape(-1, 2)


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("limit", [math.inf, 1.5])
def test_same_optimum_as_slsqp(seed, limit):
    u_nom, x, v, radius, pairs, capsules = crowd(6, seed, obstacles=True, walls=True)
    params = BarrierParams(k0=1.0, k1=2.0, margin=0.05, accel_limit=limit)
    out = filter_inputs(u_nom, x, v, radius, pairs, capsules, params)
    assert out.status == "solved"
    A, b, _ = barrier_constraints(x, v, radius, pairs, capsules, params)
    np.testing.assert_allclose(out.u, slsqp(u_nom, A, b, limit), atol=1e-5)


def test_infeasible_head_on_brakes():
    # closing at 2 m/s, 1.2 m apart with discs of 1 m: h'' >= -k1 h' - k0 h asks for
    # 2.4 (u_1 - u_0)_x >= 19.2 - 8 - 1.76 = 9.44, while |u| <= 0.1 gives at most 0.48
    params = BarrierParams(k0=4.0, k1=4.0, accel_limit=0.1, brake_gain=10.0)
    x = np.array([[-0.6, 0.0], [0.6, 0.0], [20.0, 0.0]])
    v = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0]])
    u_nom = np.array([[1.0, 0.0], [0.0, 0.0], [0.05, 0.0]])
    for solver in ("clarabel", "osqp"):
        if solver == "osqp":
            pytest.importorskip("osqp")
        out = filter_inputs(u_nom, x, v, 0.5, [[0, 1]],
                            params=BarrierParams(k0=4.0, k1=4.0, accel_limit=0.1, solver=solver))
        assert out.infeasible and out.status == "infeasible"
        # full braking -a_max v / |v| for the two; agent 2 is in no pair and keeps u_nom
        np.testing.assert_allclose(out.u, [[-0.1, 0.0], [0.1, 0.0], [0.05, 0.0]])
        assert out.smallest_barrier == pytest.approx(0.44)
    # slow agents brake proportionally: -brake_gain v when that is within the limit
    np.testing.assert_allclose(braking_inputs(np.array([[0.005, 0.0], [0.0, -3.0]]), params),
                               [[-0.05, 0.0], [0.0, 0.1]])


def test_coincident_agents_are_infeasible_and_brake_proportionally():
    params = BarrierParams(brake_gain=2.0)          # no acceleration limit
    x = np.array([[1.0, 1.0], [1.0, 1.0]])
    v = np.array([[0.5, 0.0], [0.0, -0.25]])
    out = filter_inputs(np.zeros((2, 2)), x, v, 0.5, [[0, 1]], params=params)
    assert out.infeasible and out.status == "infeasible"
    np.testing.assert_allclose(out.u, [[-1.0, 0.0], [0.0, 0.5]])
    assert out.smallest_barrier == pytest.approx(-1.0)


# ------------------------------------------------------------- the period and the gains

def sampled_barrier_eigenvalues(k0, k1, T):
    """Eigenvalues of the exact zero-order-hold map of h'' = w, w = -k1 h' - k0 h held."""
    F = np.zeros((3, 3))
    F[0, 1] = F[1, 2] = 1.0
    E = expm(T * F)
    Phi = E[:2, :2] - E[:2, 2:] @ np.array([[k0, k1]])
    return np.linalg.eigvals(Phi)


def test_gains_suit_period_against_the_matrix_exponential():
    checked = 0
    for k0 in (0.25, 1.0, 4.0, 30.0):
        for k1 in (0.5, 1.0, 2.0, 4.0, 11.0, 40.0):
            for T in np.geomspace(1e-3, 2.0, 40):
                z = sampled_barrier_eigenvalues(k0, k1, T)
                if np.min(np.abs(np.concatenate([z, z - 1]))) < 1e-6:
                    continue                      # too close to the boundary to judge
                expected = (k1 * k1 >= 4 * k0 and np.all(np.abs(z.imag) < 1e-12)
                            and np.all((z.real > 0) & (z.real < 1)))
                ok, why = gains_suit_period(k0, k1, T)
                assert ok == expected, (k0, k1, T, z, why)
                checked += 1
    assert checked > 800


def test_largest_period_and_the_double_root_bound():
    # a double root s = 2: the largest period is (2 - sqrt 2) / s
    s = 2.0
    T_star = (2 - math.sqrt(2)) / s
    assert gains_suit_period(s * s, 2 * s, T_star * 0.999)[0]
    assert not gains_suit_period(s * s, 2 * s, T_star * 1.001)[0]
    z = sampled_barrier_eigenvalues(s * s, 2 * s, T_star)
    assert np.min(np.abs(z)) < 1e-9               # an eigenvalue reaches 0 there
    ok, why = gains_suit_period(1.0, 2.0, 0.05)
    assert ok and "0.05" in why and "0.5858" in why and "(0, 1)" in why
    ok, why = gains_suit_period(4.0, 1.0, 0.05)
    assert not ok and "complex" in why


# ------------------------------------------------------------------ closed-loop ablation

def run_closed_loop(x, goal_velocity, radius, params, use_filter, period=0.05, substeps=10,
                    duration=8.0, gain=2.0):
    """Agents driven by u = gain (v_goal - v), held for each period, integrated exactly over
    substeps of the period; returns the smallest centre distance minus the sum of radii
    over all substeps, and the outcomes."""
    x = np.array(x, dtype=float)
    v = np.zeros_like(x)
    n = len(x)
    pairs = np.array([(i, j) for i in range(n) for j in range(i + 1, n)])
    dt = period / substeps
    gaps, outcomes = [], []
    reach = radius * 2
    for _ in range(round(duration / period)):
        u = gain * (goal_velocity - v)
        if use_filter:
            out = filter_inputs(u, x, v, radius, pairs, params=params)
            u = out.u
            outcomes.append(out)
        for _ in range(substeps):
            x = x + v * dt + 0.5 * u * dt * dt
            v = v + u * dt
            d = np.linalg.norm(x[pairs[:, 0]] - x[pairs[:, 1]], axis=1)
            gaps.append(d.min() - reach)
    return min(gaps), outcomes


@pytest.mark.parametrize("n", [2, 4])
def test_closed_loop_the_filter_keeps_agents_apart(n):
    angles = np.pi * np.arange(n) * 2 / n
    start = 3.0 * np.column_stack([np.cos(angles), np.sin(angles)])
    start[:, 1] += 0.02 * np.arange(n)            # a little asymmetry
    goal_velocity = -start / np.linalg.norm(start, axis=1, keepdims=True)  # through the centre
    params = BarrierParams(k0=1.0, k1=2.0, margin=0.05, accel_limit=4.0)
    unfiltered, _ = run_closed_loop(start, goal_velocity, 0.5, params, use_filter=False)
    assert unfiltered < -0.5                      # without the filter they pass through
    filtered, outcomes = run_closed_loop(start, goal_velocity, 0.5, params, use_filter=True)
    assert filtered >= 0.0                        # h >= 0 at every step
    assert min(o.smallest_barrier for o in outcomes) >= 0.0
    assert any(o.intervened for o in outcomes)


# ----------------------------------------------------------------------------- benchmark

def compare_solvers(sizes=(10, 100, 1000), seeds=15):
    """Per N and solver: the median time of the filter, the worst barrier violation (rows
    divided by their norm), the worst excess over the true limit |u_i| <= a_max, and the
    largest distance from Clarabel's answer (all in m/s^2; violations positive)."""
    variants = [("clarabel", None), ("osqp", 1e-6), ("osqp", 1e-3)]
    rows = []
    for n in sizes:
        cases = [crowd(n, seed) for seed in range(seeds)]
        reference = None
        for solver, tolerance in variants:
            params = BarrierParams(k0=1.0, k1=2.0, margin=0.05, accel_limit=3.0, solver=solver)
            saved = safety.OSQP_TOLERANCE
            safety.OSQP_TOLERANCE = tolerance or saved
            times, barrier, limit, answers, statuses = [], [], [], [], []
            try:
                for case in cases:
                    start = time.perf_counter()
                    out = filter_inputs(*case, params)
                    times.append(time.perf_counter() - start)
                    statuses.append(out.status)
                    answers.append(out.u)
                    A, b, _ = barrier_constraints(*case[1:], params)
                    norms = np.sqrt(np.asarray(A.multiply(A).sum(axis=1)).ravel())
                    barrier.append(np.max((b - A @ out.u.ravel()) / norms))
                    limit.append(np.max(np.linalg.norm(out.u, axis=1) - 3.0))
            finally:
                safety.OSQP_TOLERANCE = saved
            reference = answers if reference is None else reference
            gap = max(np.abs(a - r).max() for a, r in zip(answers, reference, strict=True))
            name = solver if tolerance is None else f"{solver} {tolerance:g}"
            rows.append((n, name, 1e3 * statistics.median(times), max(barrier), max(limit), gap,
                         statuses.count("solved"), len(cases[0][4])))
    return rows


@pytest.mark.skipif(not os.environ.get("PMFORM_SAFETY_BENCHMARK"),
                    reason="set PMFORM_SAFETY_BENCHMARK=1 to time the solvers")
def test_benchmark_solvers():
    pytest.importorskip("osqp")
    print(f"\n{'N':>5} {'solver':>12} {'median ms':>10} {'barrier':>9} {'limit':>9} "
          f"{'from clarabel':>13} {'solved':>6} {'pairs':>6}")
    for n, solver, ms, barrier, limit, gap, solved, pairs in compare_solvers():
        print(f"{n:5d} {solver:>12} {ms:10.3g} {barrier:9.1e} {limit:9.1e} {gap:13.1e} "
              f"{solved:6d} {pairs:6d}")


# ------------------------------------------------------------- the decentralised filter


def _brute_planar(u0, coef, rhs, limit, grid=801):
    """The nearest feasible point by search on a polar grid of the disc and the lines'
    points, refined by SciPy's SLSQP from the best one (an independent solver)."""
    from scipy.optimize import minimize

    rows = list(zip(coef, rhs, strict=True))
    cons = [{"type": "ineq", "fun": (lambda u, g=g, c=c: g @ u - c)} for g, c in rows]
    if np.isfinite(limit):
        cons.append({"type": "ineq", "fun": lambda u: limit**2 - u @ u})
    best = None
    for start in (u0, np.zeros(2), *(c * g / max(g @ g, 1e-12) for g, c in rows)):
        res = minimize(lambda u: (u - u0) @ (u - u0), start, constraints=cons, method="SLSQP",
                       options={"ftol": 1e-14, "maxiter": 500})
        ok = all(f["fun"](res.x) >= -1e-7 for f in cons)
        if ok and (best is None or res.fun < best.fun):
            best = res
    return None if best is None else best.x


@pytest.mark.parametrize("seed", range(80))
def test_the_planar_qp_is_the_optimum_an_independent_solver_finds(seed):
    from pmform.sim import kernels

    rng = np.random.default_rng(seed)
    m = int(rng.integers(1, 6)) if seed < 40 else int(rng.integers(6, 15))   # crowds too
    coef = rng.normal(size=(m, 2))
    rhs = rng.normal(size=m) * 2.0
    u0 = rng.normal(size=2) * 3.0
    limit = float(rng.choice([np.inf, 1.5, 4.0]))
    got, feasible = kernels.planar_qp(u0[None], np.array([0, m]), coef, rhs, limit)
    want = _brute_planar(u0, coef, rhs, limit)
    if want is None:
        assert not feasible[0]
        return
    assert feasible[0]
    assert np.all(coef @ got[0] >= rhs - 1e-7) and got[0] @ got[0] <= limit**2 * (1 + 1e-8)
    distance, reference = (got[0] - u0) @ (got[0] - u0), (want - u0) @ (want - u0)
    assert distance <= reference * (1 + 1e-6) + 1e-9
    np.testing.assert_allclose(got[0], want, atol=1e-4)


def test_the_local_filter_meets_every_pairs_whole_condition():
    rng = np.random.default_rng(3)
    n = 40
    x = (np.column_stack([np.arange(n) % 8, np.arange(n) // 8]) * 1.6
         + rng.uniform(-0.1, 0.1, (n, 2)))
    v = rng.normal(0, 0.5, (n, 2)) * (rng.random((n, 1)) < 0.3)  # most at rest: u = 0 is
    u_nom = (np.array([5.0, 3.0]) - x) * 2.0                    # then feasible for all
    d = np.hypot(*(x[:, None] - x[None]).transpose(2, 0, 1))
    i, j = np.nonzero(np.triu(d < 3.0, 1))
    pairs = np.column_stack([i, j])
    params = BarrierParams(k0=4.0, k1=4.0, margin=0.1, accel_limit=50.0, solver="local")
    out = filter_inputs(u_nom, x, v, 0.5, pairs, params=params)
    assert not out.infeasible and out.intervened > 0
    A, b, _ = barrier_constraints(x, v, 0.5, pairs, params=params)
    assert np.all(A @ out.u.ravel() >= b - 1e-7 * (1 + np.abs(b)))     # halves add up
    assert np.all(np.hypot(*out.u.T) <= 50.0 * (1 + 1e-9))
    # an agent without constraints keeps its input (clipped)
    alone = filter_inputs(u_nom[:1], x[:1], v[:1], 0.5, None, params=params)
    np.testing.assert_array_equal(alone.u, u_nom[:1] * min(1.0, 50.0 / np.hypot(*u_nom[0])))


@pytest.mark.parametrize("seed", range(4))
def test_compiled_rows_and_split_are_the_numpy_statements(seed):
    """kernels.barrier_rows and kernels.agent_rows, which the local filter runs, against
    barrier_rows and local_rows of pmform.sim.safety (the NumPy statements)."""
    from pmform.sim import kernels

    u_nom, x, v, radius, pairs, capsules = crowd(40, seed, obstacles=True, walls=True)
    radius = np.full(len(x), radius)
    params = BarrierParams(k0=1.3, k1=2.7, margin=0.05, accel_limit=3.0)
    first, second, grad, b, h = safety.barrier_rows(x, v, radius, pairs, capsules, params)
    cp = safety._pairs(pairs, capsules, len(x))[1]
    got = kernels.barrier_rows(x, v, radius, pairs[:, 0], pairs[:, 1], cp.agent, cp.starts,
                               cp.ends, cp.velocities, cp.radii, 1.3, 2.7, 0.05)
    for compiled, plain in zip(got, (grad, b, h), strict=True):
        np.testing.assert_allclose(compiled, plain, rtol=1e-13, atol=1e-12)
    assert len(pairs) and len(cp.agent)
    for limit in (3.0, math.inf):
        want = safety.local_rows(len(x), first, second, grad, b, limit)
        split = kernels.agent_rows(len(x), pairs[:, 0], cp.agent, pairs[:, 1], grad, b, limit)
        np.testing.assert_array_equal(split[0], want[0])
        np.testing.assert_array_equal(split[1], want[1])
        np.testing.assert_array_equal(split[2], want[2])
        dropped = len(b) + len(pairs) - len(want[2])
        assert dropped > 0 if limit == 3.0 else dropped == 0     # rows that cannot bind


@pytest.mark.parametrize("seed", range(3))
def test_local_inputs_on_indexed_capsules_are_filter_inputs(seed):
    """The controller's call (capsule pairs as indices into the capsule arrays, no checks)
    gives what filter_inputs gives on the gathered pairs, bit for bit, braking included."""
    u_nom, x, v, radius, pairs, capsules = crowd(40, seed, obstacles=True, walls=True)
    params = BarrierParams(k0=1.3, k1=2.7, margin=0.05, accel_limit=3.0, solver="local")
    want = filter_inputs(u_nom, x, v, radius, pairs, capsules, params)
    assert want.infeasible and want.intervened > 2
    cp = safety._pairs(pairs, capsules, len(x))[1]
    perm = np.random.default_rng(seed).permutation(len(cp.agent))
    u, feasible, smallest = safety.local_inputs(
        u_nom, x, v, np.full(len(x), radius), pairs[:, 0], pairs[:, 1], cp.agent,
        np.argsort(perm), cp.starts[perm], cp.ends[perm], cp.velocities[perm],
        cp.radii[perm], params)
    np.testing.assert_array_equal(u, want.u)
    h = safety.barrier_rows(x, v, np.full(len(x), radius), pairs, capsules, params)[4]
    assert smallest == want.smallest_barrier
    assert smallest == pytest.approx(h.min(), rel=1e-12)
    assert (~feasible).any() and feasible.any()


def test_a_squeezed_agent_takes_the_least_shifted_halves_by_hand():
    """Agent 0 at rest between agents 1 and 2, both 1.3 m away closing on it at 3 m/s
    (discs 0.5 m, margin 0.1 m, k0 = k1 = 4): each pair's row is ``2.6 (u_0 - u_j)_x`` on
    either side against ``b = -(2·9 - 4·7.8 + 4·0.48) = 11.28``, so its halves ask
    ``u_0x <= -5.64/2.6`` and ``u_0x >= 5.64/2.6``: no input meets both. Shifted by
    ``t = 5.64/2.6`` m/s² both meet at ``u_0x = 0``, and the nearest point to
    ``u_nom = (1, 1)`` there is ``(0, 1)``. Agents 1 and 2 then take up what agent 0 misses,
    the whole row: ``2.6 u_1x >= 11.28`` (4.34 m/s², inside the 5 m/s² limit), so both
    pairs' conditions hold in full."""
    x = np.array([[0.0, 0.0], [1.3, 0.0], [-1.3, 0.0]])
    v = np.array([[0.0, 0.0], [-3.0, 0.0], [3.0, 0.0]])
    u_nom = np.array([[1.0, 1.0], [0.0, 0.0], [0.0, 0.0]])
    params = BarrierParams(k0=4.0, k1=4.0, margin=0.1, accel_limit=5.0, solver="local")
    out = filter_inputs(u_nom, x, v, 0.5, [[0, 1], [0, 2]], params=params)
    assert out.infeasible and out.status == "infeasible"
    np.testing.assert_allclose(out.u[0], [0.0, 1.0], atol=1e-9)
    np.testing.assert_allclose(out.u[1], [11.28 / 2.6, 0.0], rtol=1e-9)  # the whole row
    np.testing.assert_allclose(out.u[2], [-11.28 / 2.6, 0.0], rtol=1e-9)
    A, b, _ = barrier_constraints(x, v, 0.5, [[0, 1], [0, 2]], params=params)
    assert np.all(A @ out.u.ravel() >= b - 1e-9 * (1 + np.abs(b)))


@pytest.mark.parametrize("seed", range(6))
def test_relaxed_halves_are_the_optimum_an_independent_solver_finds(seed):
    """An agent whose rows have no common point: the smallest shift ``t`` of its halves
    (its obstacle and wall rows kept whole) that leaves one, and the point nearest its
    nominal input there, against SLSQP on the same rows."""
    from pmform.sim import kernels

    u_nom, x, v, radius, pairs, capsules = crowd(40, seed, obstacles=True, walls=True,
                                                 speed=1.5)
    params = BarrierParams(k0=1.3, k1=2.7, margin=0.05, accel_limit=3.0, solver="local")
    cp = safety._pairs(pairs, capsules, len(x))[1]
    r = np.full(len(x), radius)
    grad, b, _ = kernels.barrier_rows(x, v, r, pairs[:, 0], pairs[:, 1], cp.agent, cp.starts,
                                      cp.ends, cp.velocities, cp.radii, 1.3, 2.7, 0.05)
    start, coef, rhs, partner = kernels.agent_rows(len(x), pairs[:, 0], cp.agent, pairs[:, 1],
                                                   grad, b, 3.0)
    half = partner >= 0
    out = filter_inputs(u_nom, x, v, radius, pairs, capsules, params)
    _, feasible = kernels.planar_qp(u_nom, start, coef, rhs, 3.0)
    checked = 0
    for i in np.flatnonzero(~feasible):
        rows = slice(start[i], start[i + 1])
        g, c, soft = coef[rows], rhs[rows], half[rows]
        norm = np.hypot(*g.T)
        whole = ~soft

        def rows_met(z, g=g, c=c, norm=norm, soft=soft):
            return g @ z[:2] - c + np.where(soft, z[2] * norm, 0.0)

        constraints = [{"type": "ineq", "fun": rows_met},
                       {"type": "ineq", "fun": lambda z: 9.0 - z[:2] @ z[:2]}]
        least = minimize(lambda z: z[2], [0.0, 0.0, 50.0], constraints=constraints,
                         method="SLSQP", options={"ftol": 1e-12, "maxiter": 500})
        if not least.success:
            continue
        got = out.u[i]
        assert np.all(g[whole] @ got >= c[whole] - 1e-7 * (1 + np.abs(c[whole])))
        shift = np.max((c[soft] - g[soft] @ got) / norm[soft])
        assert shift == pytest.approx(least.x[2], rel=1e-5, abs=1e-6)
        checked += 1
    assert checked > 0


def test_the_local_filter_brakes_when_an_obstacle_alone_leaves_no_input():
    """An agent 1 m from the centre of a 0.5 m disc (discs touch at 1.1 m with the margin),
    closing at 2 m/s with |u| <= 0.1: its obstacle row ``-2 u_x >= -(8 - 4·4 - 4·0.21) =
    8.84`` asks ``u_x <= -4.42``, which no input within the limit meets, and no shift of
    halves helps (it has none): it brakes, ``-10 v`` scaled to 0.1 (braking_inputs), while
    an agent far away keeps its input."""
    params = BarrierParams(k0=4.0, k1=4.0, margin=0.1, accel_limit=0.1, solver="local")
    x = np.array([[0.0, 0.0], [30.0, 0.0]])
    v = np.array([[2.0, 0.0], [0.0, 0.5]])
    u_nom = np.array([[0.05, 0.0], [0.0, 0.05]])
    disc = CapsulePairs.discs([0], [[1.0, 0.0]], [[0.0, 0.0]], [0.5])
    out = filter_inputs(u_nom, x, v, 0.5, None, disc, params)
    assert out.infeasible and out.status == "infeasible"
    np.testing.assert_array_equal(out.u[0], braking_inputs(v[:1], params)[0])
    np.testing.assert_allclose(out.u[0], [-0.1, 0.0])
    np.testing.assert_array_equal(out.u[1], u_nom[1])
