"""Tests of pmform.potentials against the report's equations (eq. 9, 19, 20, 21).

The oracles are independent of the module: central finite differences for gradients,
values worked out by hand (with ``math``) for potentials and for the planner.
"""

import doctest
import math

import numpy as np
import pmform.potentials as pot
import pytest

from pmform.core.potentials import (
    PotentialParams,
    attraction,
    attraction_gradient,
    candidate_potentials,
    classical_repulsion,
    classical_repulsion_gradient,
    gaussian_obstacle,
    gaussian_obstacle_gradient,
    heading_directions,
    obstacle_gradient,
    obstacle_potential,
    plan_headings,
    surface_distance,
    total_potential,
)

NO_CENTERS = np.empty((0, 2))
NO_RADII = np.empty(0)
SQRT_HALF = math.sqrt(0.5)


def finite_difference(f, p, h=1e-5):
    """Central difference of a scalar field ``f`` (shape (...)) at points ``p`` (..., 2)."""
    grad = np.empty_like(p)
    for j in range(2):
        e = np.zeros(2)
        e[j] = h
        grad[..., j] = (f(p + e) - f(p - e)) / (2 * h)
    return grad


@pytest.fixture
def scene():
    """Five agents with their own radii, four obstacles of different radii."""
    rng = np.random.default_rng(7)
    centers = np.array([[2.0, 1.0], [-3.0, 2.5], [0.5, -4.0], [4.0, -2.0]])
    radii = np.array([1.0, 0.5, 1.5, 0.8])
    agent_radius = rng.uniform(0.2, 0.6, size=5)
    p = rng.uniform(-6.0, 6.0, size=(5, 2))
    goal = rng.uniform(-10.0, 10.0, size=(5, 2))
    return p, goal, centers, radii, agent_radius


# --------------------------------------------------------------------------------------
# Gradients against finite differences
# --------------------------------------------------------------------------------------


def test_attraction_gradient_matches_finite_difference(scene):
    p, goal, *_ = scene
    fd = finite_difference(lambda q: attraction(q, goal, 1.7), p)
    np.testing.assert_allclose(attraction_gradient(p, goal, 1.7), fd, rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize("sigma", [1.0, 2.5])
def test_gaussian_gradient_matches_finite_difference(scene, sigma):
    p, _, centers, radii, agent_radius = scene
    # Points near the obstacles, so that every term contributes.
    rng = np.random.default_rng(3)
    p = centers[[0, 1, 2, 3, 0]] + rng.uniform(-2.5, 2.5, size=(5, 2))

    def f(q):
        return gaussian_obstacle(q, centers, radii, agent_radius, 2.0, sigma)

    grad = gaussian_obstacle_gradient(p, centers, radii, agent_radius, 2.0, sigma)
    fd = finite_difference(f, p)
    assert np.abs(grad).max() > 1e-3
    np.testing.assert_allclose(grad, fd, rtol=1e-6, atol=1e-9 * np.abs(fd).max())


def test_classical_gradient_matches_finite_difference_inside_rho0(scene):
    _, _, centers, radii, _ = scene
    rho0 = 3.0
    rng = np.random.default_rng(11)
    q = rng.uniform(-7.0, 7.0, size=(4000, 2))
    R = rng.uniform(0.2, 0.6, size=4000)
    rho = np.hypot(*(q[:, None, :] - centers).transpose(2, 0, 1)) - R[:, None] - radii
    keep = (rho.min(axis=1) > 0.3) & (rho.min(axis=1) < rho0 - 0.1)
    p, R = q[keep][:20], R[keep][:20]
    assert len(p) == 20

    def f(x):
        return classical_repulsion(x, centers, radii, R, 1.3, rho0)

    grad = classical_repulsion_gradient(p, centers, radii, R, 1.3, rho0)
    fd = finite_difference(f, p, h=1e-6)
    assert np.all(np.linalg.norm(grad, axis=-1) > 0)
    np.testing.assert_allclose(grad, fd, rtol=1e-6, atol=1e-9 * np.abs(fd).max())


def test_gradients_match_finite_difference_on_candidate_grid(scene):
    # (N, K, 2) points with a radius per agent broadcast over K. The classical gradient is
    # checked where it is smooth: outside the contact floor (ρ > 0.3 for every obstacle).
    p, _, centers, radii, agent_radius = scene
    q = p[:, None, :] + 1.5 * heading_directions(6)
    clear = surface_distance(q, centers, radii, agent_radius).min(axis=-1) > 0.3
    assert 10 < clear.sum() < clear.size
    for params in (PotentialParams(sigma=2.0, w2=3.0), PotentialParams(kind="classical")):
        grad = obstacle_gradient(q, centers, radii, agent_radius, params)
        fd = finite_difference(
            lambda x, params=params: obstacle_potential(x, centers, radii, agent_radius, params),
            q, h=1e-6,
        )
        ok = clear if params.kind == "classical" else np.ones_like(clear)
        np.testing.assert_allclose(grad[ok], fd[ok], rtol=1e-6,
                                   atol=1e-8 * max(np.abs(fd[ok]).max(), 1))


# --------------------------------------------------------------------------------------
# Values by hand
# --------------------------------------------------------------------------------------


def test_attraction_hand_value():
    # w_a·|P_g - P|² = 2·(3² + 4²) = 50 (eq. 20); per-agent goals.
    p = np.array([[0.0, 0.0], [1.0, 1.0]])
    goal = np.array([[3.0, 4.0], [1.0, 2.0]])
    np.testing.assert_allclose(attraction(p, goal, 2.0), [50.0, 2.0])
    np.testing.assert_allclose(attraction_gradient(p, goal, 2.0), [[-12.0, -16.0], [0.0, -4.0]])


def test_gaussian_hand_value():
    # sigma = 2, R = 1. Obstacle A at (3, 0), r = 2: d² - R² - r² = 9 - 1 - 4 = 4 = σ²
    # -> exponent -1. Obstacle B at (2, 3), r = 2: 13 - 1 - 4 = 8 = 2σ² -> exponent -2.
    centers = np.array([[3.0, 0.0], [2.0, 3.0]])
    radii = np.array([2.0, 2.0])
    u = gaussian_obstacle([0.0, 0.0], centers, radii, 1.0, 3.0, 2.0)
    assert u == pytest.approx(3.0 * (math.exp(-1) + math.exp(-2)), rel=1e-14)
    # Gradient: Σ -(2/σ²)·U_m·(P - c_m) = -(1/2)·3·[e^-1·(-3, 0) + e^-2·(-2, -3)]
    expected = [1.5 * (3 * math.exp(-1) + 2 * math.exp(-2)), 1.5 * 3 * math.exp(-2)]
    g = gaussian_obstacle_gradient([0.0, 0.0], centers, radii, 1.0, 3.0, 2.0)
    np.testing.assert_allclose(g, expected, rtol=1e-14)


def test_gaussian_stays_finite_on_deep_penetration():
    # Exponent (R² + r² - d²)/σ² = (1 + 100 - 0)/1e-4 ≈ 1e6 would overflow exp.
    u = gaussian_obstacle([0.0, 0.0], [[0.0, 0.0]], [10.0], 1.0, 1.0, 0.01)
    g = gaussian_obstacle_gradient([[1e-3, 0.0]], [[0.0, 0.0]], [10.0], 1.0, 1.0, 0.01)
    assert np.isfinite(u) and u > 1e250
    assert np.all(np.isfinite(g)) and g[0, 0] < 0  # -∇U pushes away from the centre (+x)


def test_gaussian_far_obstacle_is_negligible():
    u = gaussian_obstacle([0.0, 0.0], [[1000.0, 0.0]], [1.0], 1.0, 1.0, 1.0)
    assert 0.0 <= u < 1e-300


def test_classical_hand_values():
    # R = r = 0.5, ρ₀ = 4, η = 3.
    # Centre at distance 3: ρ = 2 -> ½·3·(1/2 - 1/4)² = 3/32; dU/dρ = -3·(1/4)/4 = -3/16
    # along (P - c)/d = (-1, 0) -> gradient (3/16, 0).
    kw = {"radii": [0.5], "agent_radius": 0.5, "eta": 3.0, "rho0": 4.0}
    assert classical_repulsion([0.0, 0.0], [[3.0, 0.0]], **kw) == pytest.approx(3 / 32)
    np.testing.assert_allclose(
        classical_repulsion_gradient([0.0, 0.0], [[3.0, 0.0]], **kw), [3 / 16, 0.0])
    # ρ = ρ₀ = 4 exactly and beyond: exactly zero, zero gradient.
    for x in (5.0, 5.5, 40.0):
        assert classical_repulsion([0.0, 0.0], [[x, 0.0]], **kw) == 0.0
        assert np.all(classical_repulsion_gradient([0.0, 0.0], [[x, 0.0]], **kw) == 0.0)


def test_classical_is_finite_on_penetration():
    # ρ = 0.2 - 0.5 - 0.5 < 0 -> held at the floor: ½·(1/1e-3 - 1/5)².
    u = classical_repulsion([0.2, 0.0], [[0.0, 0.0]], [0.5], 0.5, 1.0, 5.0)
    assert u == pytest.approx(0.5 * (1e3 - 0.2) ** 2)
    g = classical_repulsion_gradient([0.2, 0.0], [[0.0, 0.0]], [0.5], 0.5, 1.0, 5.0)
    assert np.all(np.isfinite(g)) and g[0] < 0  # -∇U points away from the centre (+x)
    # At the very centre the direction is undefined: zero, not NaN.
    g0 = classical_repulsion_gradient([0.0, 0.0], [[0.0, 0.0]], [0.5], 0.5, 1.0, 5.0)
    assert np.all(g0 == 0.0)


def test_surface_distance_hand_value():
    rho = surface_distance([[0.0, 0.0], [0.0, 4.0]], [[3.0, 4.0]], [1.0], [0.5, 1.0])
    np.testing.assert_allclose(rho, [[3.5], [1.0]])


def test_dispatch_and_total(scene):
    p, goal, centers, radii, agent_radius = scene
    g = PotentialParams(w_a=0.3, w2=2.0, sigma=1.5)
    c = PotentialParams(kind="classical", w_a=0.3, eta=2.0, rho0=3.0)
    np.testing.assert_array_equal(obstacle_potential(p, centers, radii, agent_radius, g),
                                  gaussian_obstacle(p, centers, radii, agent_radius, 2.0, 1.5))
    np.testing.assert_array_equal(obstacle_potential(p, centers, radii, agent_radius, c),
                                  classical_repulsion(p, centers, radii, agent_radius, 2.0, 3.0))
    for params in (g, c):
        np.testing.assert_allclose(
            total_potential(p, goal, centers, radii, agent_radius, params),
            attraction(p, goal, 0.3) + obstacle_potential(p, centers, radii, agent_radius,
                                                          params))


# --------------------------------------------------------------------------------------
# The planner (§III.C, eq. 19)
# --------------------------------------------------------------------------------------


def test_heading_directions():
    u = heading_directions(9)
    assert u.shape == (9, 2)
    np.testing.assert_allclose(np.linalg.norm(u, axis=1), 1.0, rtol=1e-15)
    np.testing.assert_array_equal(u[0], [1.0, 0.0])
    angles = np.degrees(np.unwrap(np.arctan2(u[:, 1], u[:, 0])))
    np.testing.assert_allclose(np.diff(angles), 40.0)
    # Heading K - k is the exact mirror of heading k.
    for k in (8, 9):
        v = heading_directions(k)
        np.testing.assert_array_equal(v[1:][::-1], v[1:] * [1.0, -1.0])


def test_planner_no_obstacle_heads_for_goal():
    # Agent (0, 0), goal (10, 0), K = 4, λ = 1: candidate attractions are
    # (1,0): 81, (0,1): 101, (-1,0): 121, (0,-1): 101 -> heading (1, 0).
    params = PotentialParams(headings=4)
    h = plan_headings([[0.0, 0.0]], [10.0, 0.0], NO_CENTERS, NO_RADII, 0.5, params)
    assert h.shape == (1, 2)
    np.testing.assert_allclose(h, [[1.0, 0.0]], atol=1e-15)


def _hand_totals(obstacle, w2=50.0):
    """The 8 candidate totals, by hand: agent (0,0), goal (10,0), R = r = 0.5, σ = λ = 1.

    U_k = (10 - x_k)² + y_k² + w2·exp(-(d_k² - 0.25 - 0.25)), d_k = |(x_k, y_k) - obstacle|.
    """
    s = SQRT_HALF
    cand = [(1, 0), (s, s), (0, 1), (-s, s), (-1, 0), (-s, -s), (0, -1), (s, -s)]
    totals = []
    for x, y in cand:
        d2 = (x - obstacle[0]) ** 2 + (y - obstacle[1]) ** 2
        totals.append((10 - x) ** 2 + y**2 + w2 * math.exp(-(d2 - 0.5)))
    return cand, totals


PLANNER = {
    "goal": [10.0, 0.0], "radii": [0.5], "agent_radius": 0.5,
    "params": PotentialParams(w_a=1.0, w2=50.0, sigma=1.0, headings=8, step=1.0),
}


def test_planner_obstacle_straight_ahead_hand_case():
    # Obstacle at (2, 0), r = 0.5. By hand (U_a + U_ob):
    #   k=0 (1,0):        81      + 50·e^-0.5    = 81 + 30.327 = 111.327
    #   k=1 (.707,.707):  86.858  + 50·e^-1.6716 = 86.858 + 9.398 = 96.255   <- min
    #   k=2 (0,1):        101     + 50·e^-4.5    = 101.555
    #   k=3 (-.707,.707): 115.142 + 50·e^-7.328  = 115.175
    #   k=4 (-1,0):       121     + 50·e^-8.5    = 121.010
    #   k=5..7 mirror k=3..1. k=1 and k=7 tie exactly; the lowest k wins: (√½, √½).
    _, totals = _hand_totals((2.0, 0.0))
    assert totals[1] == totals[7] and min(totals) == totals[1]
    assert totals[1] == pytest.approx(96.2554, abs=1e-4)
    h = plan_headings([[0.0, 0.0]], centers=[[2.0, 0.0]], **PLANNER)
    np.testing.assert_allclose(h, [[SQRT_HALF, SQRT_HALF]], rtol=1e-15)
    u = candidate_potentials([[0.0, 0.0]], centers=[[2.0, 0.0]], **PLANNER)
    np.testing.assert_allclose(u[0], totals, rtol=1e-12)


def test_planner_obstacle_slightly_left_hand_case():
    # Obstacle nudged to (2, 0.25): the lower diagonal is now clearly best.
    #   k=0: 81     + 50·e^-0.5625 = 109.489
    #   k=1: 86.858 + 50·e^-1.3805 =  99.430
    #   k=6: 101    + 50·e^-5.0625 = 101.317
    #   k=7: 86.858 + 50·e^-2.0876 =  93.057   <- min: heading (√½, -√½)
    _, totals = _hand_totals((2.0, 0.25))
    assert int(np.argmin(totals)) == 7
    assert totals[7] == pytest.approx(93.0569, abs=1e-4)
    h = plan_headings([[0.0, 0.0]], centers=[[2.0, 0.25]], **PLANNER)
    np.testing.assert_allclose(h, [[SQRT_HALF, -SQRT_HALF]], rtol=1e-15)


def test_planner_classical_hand_case():
    # Classical repulsion, obstacle (2, 0), r = R = 0.5, ρ₀ = 2, η = 1, K = 8:
    #   k=0 lands on ρ = 1 - 1 = 0 -> floor 1e-3: 81 + ½(1000 - 0.5)² ≈ 5e5
    #   k=1: d = √2.1716 = 1.4736, ρ = 0.4736: 86.858 + ½(2.1114 - 0.5)² = 88.156  <- min
    #   k=2: d = √5, ρ = 1.236: 101 + ½(0.809 - 0.5)² = 101.048
    params = PotentialParams(kind="classical", eta=1.0, rho0=2.0, headings=8)
    d1 = math.sqrt((2 - SQRT_HALF) ** 2 + 0.5)
    t1 = (10 - SQRT_HALF) ** 2 + 0.5 + 0.5 * (1 / (d1 - 1) - 0.5) ** 2
    assert t1 == pytest.approx(88.156, abs=1e-3)
    u = candidate_potentials([[0.0, 0.0]], [10.0, 0.0], [[2.0, 0.0]], [0.5], 0.5, params)
    assert u[0, 1] == pytest.approx(t1, rel=1e-12)
    assert u[0, 0] == pytest.approx(81 + 0.5 * (1e3 - 0.5) ** 2, rel=1e-12)
    h = plan_headings([[0.0, 0.0]], [10.0, 0.0], [[2.0, 0.0]], [0.5], 0.5, params)
    np.testing.assert_allclose(h, [[SQRT_HALF, SQRT_HALF]], rtol=1e-15)


def test_planner_per_agent_goals_vectorized():
    # Four agents, each with a goal in a different axis direction, no obstacle.
    p = np.array([[0.0, 0.0], [5.0, 5.0], [-3.0, 1.0], [2.0, -2.0]])
    goal = p + np.array([[10.0, 0.0], [0.0, 10.0], [-10.0, 0.0], [0.0, -10.0]])
    h = plan_headings(p, goal, NO_CENTERS, NO_RADII, 0.3, PotentialParams(headings=4))
    np.testing.assert_allclose(h, [[1, 0], [0, 1], [-1, 0], [0, -1]], atol=1e-15)


@pytest.mark.parametrize("kind", ["gaussian", "classical"])
def test_candidate_potentials_match_direct_evaluation(scene, kind):
    # The planner expands |P + λu - c|²; the direct evaluation at the candidates must agree.
    p, goal, centers, radii, agent_radius = scene
    params = PotentialParams(kind=kind, w_a=0.1, w2=5.0, sigma=1.5, rho0=3.0, headings=9,
                             step=0.7)
    cand = p[:, None, :] + 0.7 * heading_directions(9)
    direct = total_potential(cand, goal, centers, radii, agent_radius, params)
    u = candidate_potentials(p, goal, centers, radii, agent_radius, params)
    assert u.shape == (5, 9)
    np.testing.assert_allclose(u, direct, rtol=1e-10)
    h = plan_headings(p, goal, centers, radii, agent_radius, params)
    np.testing.assert_array_equal(h, heading_directions(9)[np.argmin(direct, axis=1)])


# --------------------------------------------------------------------------------------
# Shapes: no obstacles, (N, K, 2) points, single points
# --------------------------------------------------------------------------------------


def test_no_obstacles_shapes(scene):
    p, goal, _, _, agent_radius = scene
    assert surface_distance(p, NO_CENTERS, NO_RADII, agent_radius).shape == (5, 0)
    for params in (PotentialParams(), PotentialParams(kind="classical")):
        u = obstacle_potential(p, NO_CENTERS, NO_RADII, agent_radius, params)
        g = obstacle_gradient(p, NO_CENTERS, NO_RADII, agent_radius, params)
        assert u.shape == (5,) and np.all(u == 0.0)
        assert g.shape == (5, 2) and np.all(g == 0.0)
        np.testing.assert_array_equal(
            total_potential(p, goal, [], [], agent_radius, params), attraction(p, goal, 1.0))
        assert candidate_potentials(p, goal, [], [], agent_radius, params).shape == (5, 9)
        assert plan_headings(p, goal, [], [], agent_radius, params).shape == (5, 2)


def test_candidate_grid_broadcasting(scene):
    # (N, K, 2) points: agent radius (N,) and goal (N, 2) broadcast over K.
    p, goal, centers, radii, agent_radius = scene
    u = heading_directions(7)
    q = p[:, None, :] + u
    params = PotentialParams(sigma=2.0)
    assert surface_distance(q, centers, radii, agent_radius).shape == (5, 7, 4)
    assert attraction(q, goal, 1.0).shape == (5, 7)
    assert attraction_gradient(q, goal, 1.0).shape == (5, 7, 2)
    for params in (PotentialParams(sigma=2.0), PotentialParams(kind="classical")):
        U = total_potential(q, goal, centers, radii, agent_radius, params)
        G = obstacle_gradient(q, centers, radii, agent_radius, params)
        assert U.shape == (5, 7) and G.shape == (5, 7, 2)
        for k in range(7):
            np.testing.assert_allclose(
                U[:, k], total_potential(q[:, k], goal, centers, radii, agent_radius, params))
            np.testing.assert_allclose(
                G[:, k], obstacle_gradient(q[:, k], centers, radii, agent_radius, params))


def test_single_point_and_scalar_obstacle_radius():
    u = gaussian_obstacle([0.0, 0.0], [[3.0, 0.0], [0.0, 3.0]], 2.0, 2.0, 1.0, 1.0)
    assert np.ndim(u) == 0 and u == pytest.approx(2 * math.exp(-1))
    h = plan_headings([0.0, 0.0], [0.0, 5.0], NO_CENTERS, NO_RADII, 0.5,
                      PotentialParams(headings=4))
    np.testing.assert_allclose(h, [0.0, 1.0], atol=1e-15)


def test_bad_shapes_raise():
    with pytest.raises(ValueError, match=r"centers must have shape \(M, 2\)"):
        gaussian_obstacle([0.0, 0.0], [[1.0, 2.0, 3.0]], [1.0], 0.5, 1.0, 1.0)
    with pytest.raises(ValueError, match=r"radii must have shape \(2,\)"):
        gaussian_obstacle([0.0, 0.0], [[1.0, 2.0], [3.0, 4.0]], [1.0, 2.0, 3.0], 0.5, 1.0, 1.0)
    with pytest.raises(ValueError, match=r"points must have shape"):
        attraction([1.0, 2.0, 3.0], [0.0, 0.0], 1.0)
    with pytest.raises(ValueError, match="agent_radius"):
        gaussian_obstacle([0.0, 0.0], [[1.0, 2.0]], [1.0], [0.5, 0.5], 1.0, 1.0)


# --------------------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("kind", "quadratic", r"potential\.kind = 'quadratic': expected one of 'gaussian'"),
        ("sigma", -1.0, r"potential\.sigma = -1\.0: expected a positive number"),
        ("sigma", 0.0, r"potential\.sigma = 0\.0: expected a positive number"),
        ("step", float("nan"), r"potential\.step = nan: expected a positive number"),
        ("rho0", 0, r"potential\.rho0 = 0: expected a positive number"),
        ("rho_floor", -1e-3, r"potential\.rho_floor = -0\.001: expected a positive number"),
        ("w_a", -0.5, r"potential\.w_a = -0\.5: expected a non-negative number"),
        ("w2", "1", r"potential\.w2 = '1': expected a non-negative number"),
        ("eta", -2.0, r"potential\.eta = -2\.0: expected a non-negative number"),
        ("headings", 1, r"potential\.headings = 1: expected an integer >= 2"),
        ("headings", 9.0, r"potential\.headings = 9\.0: expected an integer >= 2"),
        ("headings", True, r"potential\.headings = True: expected an integer >= 2"),
    ],
)
def test_params_validation(field, value, message):
    with pytest.raises(ValueError, match=message):
        PotentialParams(**{field: value})


def test_params_defaults_and_zero_weights():
    p = PotentialParams(w_a=0, w2=0, eta=0, headings=np.int64(12))
    assert (p.kind, p.sigma, p.rho0, p.step) == ("gaussian", 1.0, 5.0, 1.0)
    assert isinstance(p.w_a, float) and p.headings == 12 and isinstance(p.headings, int)
    with pytest.raises(AttributeError):
        p.sigma = 2.0


# --------------------------------------------------------------------------------------
# Docstring examples
# --------------------------------------------------------------------------------------


def test_docstring_examples():
    result = doctest.testmod(pot, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 10 and result.failed == 0
