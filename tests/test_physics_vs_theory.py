"""The pymunk-driven agents against the linear theory of the consensus law (eq. 6 / 14).

Every oracle here is computed in the test itself (Kronecker matrices built with ``np.kron``,
``scipy.linalg.expm``, the closed-form hold of the substep scheme) and compared with positions
from :func:`pmform.simulate`; :mod:`pmform.core.theory` is checked against the same oracles. No
obstacles, small agents far apart, a far goal and a large runaway distance keep the runs
inside the linear theory, and every run asserts that no contact happened.
"""

import numpy as np
import pytest
from scipy.linalg import expm

import pmform
from pmform import graph, theory

FOUR_POSITIONS = [[0.0, 0.0], [9.0, 1.0], [2.0, 11.0], [-7.0, 5.0]]
FOUR_VELOCITIES = [[1.0, 0.0], [0.0, -1.0], [0.5, 0.5], [-1.0, 0.3]]
WEIGHTED_EDGES = [[1, 0, 1.0], [2, 1, 2.0], [3, 2, 0.5], [0, 3, 1.0], [2, 0, 1.5]]


def linear_scenario(graph_spec, positions, *, alpha, beta, dt, period=None, duration,
                    velocities=None, formation=None):
    """A leaderless scenario that stays inside the linear theory."""
    agents = {"count": len(positions), "leader": "none", "radius": 0.1,
              "positions": positions}
    if velocities is not None:
        agents["velocities"] = velocities
    return pmform.Scenario.from_dict({
        "agents": agents, "graph": graph_spec,
        "formation": formation or {"shape": "polygon", "size": 3.0},
        "control": {"alpha": alpha, "beta": beta, "team_avoidance": False},  # the linear law
        "simulation": {"dt": dt, "control_period": period or dt, "duration": duration,
                       "runaway_distance": 1e9},
        "goal": {"x": 1e6, "y": 1e6}})


def run(scenario):
    result = pmform.simulate(scenario)
    assert result.contact_count() == 0, "the test is about the dynamics, not contacts"
    return result


def kron_closed_loop(L, alpha, beta):
    """``[[0, I], [-alpha L, -beta L]]``, written out for the state ``[x - h; v]``."""
    n = len(L)
    return np.kron([[0.0, 1.0], [0.0, 0.0]], np.eye(n)) - np.kron([[0.0, 0.0], [alpha, beta]], L)


def laplacian_of(scenario):
    A = np.asarray(scenario.adjacency, dtype=float)
    return np.diag(A.sum(axis=1)) - A


def growth_rate(t, error, start):
    """Slope of ``log(error)`` against time for ``t >= start`` (least squares)."""
    window = t >= start
    return np.polyfit(t[window], np.log(error[window]), 1)[0]


# ------------------------------------------------------------------------ the closed form

def exact_positions(scenario, times):
    """Positions of the continuous closed loop, ``e^{M t}`` applied to ``[x0 - h; v0]``."""
    ctl = scenario.data["control"]
    M = kron_closed_loop(laplacian_of(scenario), ctl["alpha"], ctl["beta"])
    n, h = scenario.n_agents, scenario.offsets
    xi0 = np.vstack([scenario.positions - h, scenario.velocities])
    return np.array([(expm(M * t) @ xi0)[:n] + h for t in times])


def test_positions_follow_the_exact_closed_loop_with_first_order_error_in_dt():
    times = [1.0, 2.0, 4.0]
    errors = []
    for dt in (0.01, 0.005):
        sc = linear_scenario({"kind": "edges", "edges": WEIGHTED_EDGES}, FOUR_POSITIONS,
                             velocities=FOUR_VELOCITIES, alpha=1.0, beta=2.0, dt=dt,
                             duration=4.0)
        res = run(sc)
        rows = [round(t / dt) for t in times]
        np.testing.assert_allclose(res.t[rows], times)
        errors.append(np.abs(res.positions[rows] - exact_positions(sc, times)).max())
    spread = np.ptp(np.asarray(FOUR_POSITIONS), axis=0).max()
    assert errors[0] < 2e-3 * spread                       # agrees with the exact solution
    assert errors[0] / errors[1] == pytest.approx(2.0, rel=0.1)     # error ∝ dt


def test_theory_closed_loop_is_the_kronecker_matrix_and_decouples_per_eigenvalue():
    sc = linear_scenario({"kind": "edges", "edges": WEIGHTED_EDGES}, FOUR_POSITIONS,
                         alpha=1.3, beta=0.7, dt=0.01, duration=1.0)
    L = laplacian_of(sc)
    M = kron_closed_loop(L, 1.3, 0.7)
    np.testing.assert_array_equal(theory.closed_loop_matrix(L, 1.3, 0.7), M)
    poles = theory.closed_loop_poles(np.linalg.eigvals(L), 1.3, 0.7).ravel()
    full = np.linalg.eigvals(M)
    assert np.abs(full[:, None] - poles[None]).min(axis=1).max() < 1e-6
    assert np.abs(poles[:, None] - full[None]).min(axis=1).max() < 1e-6


def test_simulation_with_substeps_is_the_per_period_map_of_the_pymunk_scheme():
    """With ``m`` physics steps per control period, pymunk's order (``x += dt v``, then
    ``v += dt u``) makes one period ``Ad = [[1, T], [0, 1]]``, ``Bd = [T^2 (m-1)/(2m), T]``."""
    m, dt, alpha, beta = 5, 0.01, 1.0, 2.0
    T = m * dt
    sc = linear_scenario({"kind": "edges", "edges": WEIGHTED_EDGES}, FOUR_POSITIONS,
                         velocities=FOUR_VELOCITIES, alpha=alpha, beta=beta, dt=dt, period=T,
                         duration=3.0)
    Ad = np.array([[1.0, T], [0.0, 1.0]])
    Bd = np.array([[T**2 * (m - 1) / (2 * m)], [T]])
    got_Ad, got_Bd = theory.discretize(T, "pymunk", substeps=m)
    np.testing.assert_allclose(got_Ad, Ad, rtol=1e-12)
    np.testing.assert_allclose(got_Bd, Bd, rtol=1e-12)

    L = laplacian_of(sc)
    period_map = np.kron(Ad, np.eye(4)) - np.kron(Bd @ [[alpha, beta]], L)
    np.testing.assert_allclose(
        theory.sampled_closed_loop_matrix(L, alpha, beta, Ad, Bd), period_map, atol=1e-15)
    res = run(sc)
    xi = np.vstack([sc.positions - sc.offsets, sc.velocities])
    for row in range(m, len(res.t), m):
        xi = period_map @ xi
        np.testing.assert_allclose(res.positions[row] - sc.offsets, xi[:4], rtol=0,
                                   atol=1e-9)
        np.testing.assert_allclose(res.velocities[row], xi[4:], rtol=0, atol=1e-9)


# ------------------------------------------------------- the stability boundary on a digraph

RING_POSITIONS = (20.0 * np.column_stack([np.cos(2 * np.pi * np.arange(5) / 5),
                                          np.sin(2 * np.pi * np.arange(5) / 5)])
                  + [[3, 0], [0, -2], [1, 4], [-3, 1], [2, 2]]).tolist()


@pytest.mark.parametrize("factor", [1.2, 0.8])
def test_directed_ring_converges_above_the_critical_beta_and_diverges_below(factor):
    alpha, dt = 4.0, 0.001
    L = graph.laplacian(graph.cycle(5))
    mu = np.linalg.eigvals(L)
    mu = mu[np.abs(mu) > 1e-9]
    assert np.abs(mu.imag).max() > 0.5                               # complex eigenvalues
    beta_critical = np.sqrt(alpha * np.max(mu.imag**2 / (mu.real * np.abs(mu) ** 2)))
    assert theory.critical_beta(theory.formation_eigenvalues(np.linalg.eigvals(L)), alpha) == (
        pytest.approx(beta_critical, rel=1e-9))
    beta = factor * beta_critical

    sc = linear_scenario({"kind": "cycle", "directed": True}, RING_POSITIONS, alpha=alpha,
                         beta=beta, dt=dt, duration=24.0,
                         formation={"shape": "polygon", "size": 4.0})
    assert pmform.check(sc).ok is (factor > 1)
    res = run(sc)
    assert res.metrics["status"] == "finished"
    measured = growth_rate(res.t, res.formation_error, start=8.0)
    poles = np.linalg.eigvals(kron_closed_loop(L, alpha, beta))
    # leave out the double pole 0 of the common motion (mu = 0), which the error does not see
    predicted = poles[np.argsort(np.abs(poles))[2:]].real.max()
    if factor > 1:
        assert predicted < 0 and res.formation_error[-1] < 1e-2 * res.formation_error[0]
    else:
        assert predicted > 0 and res.formation_error[-1] > 100 * res.formation_error[0]
    assert measured == pytest.approx(predicted, rel=0.10)
    # the sampled model of the loop as simulated (one step per control period here) is exact
    mu_formation = theory.formation_eigenvalues(np.linalg.eigvals(L))
    radius = theory.sampled_spectral_radius(mu_formation, alpha, beta, dt, "pymunk")
    assert measured == pytest.approx(np.log(radius) / dt, rel=0.01)


# ------------------------------------------------------------------------------ sampling

def sampled_team(period, duration):
    return linear_scenario({"kind": "complete"}, FOUR_POSITIONS, alpha=1.0, beta=2.0, dt=0.01,
                           period=period, duration=duration,
                           formation={"shape": "rectangle", "size": [6.0, 4.0]})


def test_largest_stable_period_separates_converging_from_diverging_runs():
    """Below the predicted largest stable period the run converges; clearly above it the
    formation error grows by the predicted spectral radius per control period."""
    report = pmform.check(sampled_team(0.01, 1.0))
    largest = report.sampled["pymunk"].largest_stable_period
    assert largest == pytest.approx(0.25)

    below = run(sampled_team(largest - 0.01, 12.0))
    assert below.metrics["status"] == "finished"
    assert below.formation_error[-1] < 1e-2 * below.formation_error[0]

    above_sc = sampled_team(round(1.2 * largest, 2), 12.0)
    assert not pmform.check(above_sc).ok
    above = run(above_sc)
    assert above.formation_error[-1] > 1e3 * above.formation_error[0]
    per_period = np.exp(growth_rate(above.t, above.formation_error, start=6.0) * 0.3)
    radius = pmform.check(above_sc).sampled["pymunk"].spectral_radius
    assert per_period == pytest.approx(radius, rel=0.02)


def test_the_reports_euler_map_misjudges_a_period_the_simulation_cannot_hold():
    """T = 0.26 s lies between the largest stable period of the loop as simulated (0.25 s)
    and that of the report's Euler map Ad = I + T A (0.268 s): Euler calls it stable, the
    simulation diverges as the substep model predicts."""
    sc = sampled_team(0.26, 30.0)
    report = pmform.check(sc)
    assert report.sampled["euler"].spectral_radius < 1 < report.sampled["pymunk"].spectral_radius
    res = run(sc)
    assert growth_rate(res.t, res.formation_error, start=20.0) > 0
    assert res.formation_error[-1] > 10 * res.formation_error[0]
