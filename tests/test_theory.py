"""The linear theory (pmform.theory), the check report (pmform.check) and ``pmform check``.

The oracles are independent of the code under test: hand-computed spectra, the roots of the
characteristic polynomial (``np.roots``), ``scipy.signal.cont2discrete``, the closed form of
the Euler stability limit and full Kronecker matrices.
"""

import doctest
import re
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import cont2discrete

import pmform
from pmform import graph, stability, theory
from pmform.cli import main

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
A = np.array([[0.0, 1.0], [0.0, 0.0]])
B = np.array([[0.0], [1.0]])


def team(count=5, leader="none", graph_spec=None, **sections):
    """A small leaderless scenario on a directed ring, agents far apart, no obstacles."""
    angle = 2 * np.pi * np.arange(count) / count
    positions = (12.0 * np.column_stack([np.cos(angle), np.sin(angle)])).tolist()
    raw = {"agents": {"count": count, "leader": leader, "radius": 0.1, "positions": positions},
           "graph": graph_spec or {"kind": "cycle", "directed": True},
           "formation": {"shape": "polygon", "size": 4.0},
           "goal": {"x": 1e5, "y": 1e5}, "simulation": {"runaway_distance": 1e6}}
    for name, table in sections.items():
        raw[name] = {**raw.get(name, {}), **table}
    return pmform.Scenario.from_dict(raw)


def random_digraph(n, seed):
    """A weighted digraph with a spanning tree: a directed ring plus random extra edges."""
    rng = np.random.default_rng(seed)
    adjacency = graph.cycle(n) + (rng.random((n, n)) < 0.3) * rng.uniform(0.2, 2.0, (n, n))
    np.fill_diagonal(adjacency, 0.0)
    return adjacency


# --------------------------------------------------------------------------- the report's graph

def test_report_graph_has_eigenvalues_0_1_4_4_and_the_leader_is_the_only_root():
    # L = [[3,-1,-1,-1], [-1,3,-1,-1], [-1,-1,3,-1], [0,0,0,0]]: the leader row gives 0, and
    # the followers' block 4 I - J (J all ones, 3 x 3) has eigenvalues 4 - 3 = 1, 4, 4.
    report = pmform.check(pmform.load_scenario(SCENARIOS / "paper.toml"))
    np.testing.assert_allclose(np.sort(report.eigenvalues.real), [0.0, 1.0, 4.0, 4.0],
                               atol=1e-12)
    np.testing.assert_allclose(report.eigenvalues.imag, 0.0, atol=1e-12)
    assert report.leader == 3 and report.roots == [3] and report.source_groups == [[3]]
    np.testing.assert_allclose(np.sort(report.formation_eigenvalues.real), [1.0, 4.0, 4.0])
    assert report.ok and report.critical_beta == 0.0


# ------------------------------------------------------------------------ continuous time

def test_yu_chen_cao_condition_is_the_hurwitz_test_of_the_characteristic_polynomial():
    rng = np.random.default_rng(1)
    checked = 0
    for _ in range(400):
        mu = complex(rng.uniform(0.05, 3.0), rng.uniform(-3.0, 3.0))
        alpha, beta = rng.uniform(0.1, 4.0), rng.uniform(0.0, 3.0)
        roots = np.roots([1.0, beta * mu, alpha * mu])
        if np.abs(roots.real).min() < 1e-6:
            continue                                               # too close to call
        assert theory.second_order_consensus([mu], alpha, beta) == (roots.real < 0).all()
        np.testing.assert_allclose(np.sort_complex(theory.closed_loop_poles([mu], alpha,
                                                                            beta)[0]),
                                   np.sort_complex(roots), atol=1e-9)
        checked += 1
    assert checked > 350


def test_critical_beta_is_where_the_slowest_pole_crosses_the_imaginary_axis():
    mu = theory.formation_eigenvalues(graph.laplacian_eigenvalues(graph.laplacian(
        random_digraph(7, seed=3))))
    assert np.abs(mu.imag).max() > 0.1
    alpha = 2.5
    beta = theory.critical_beta(mu, alpha)
    above = theory.closed_loop_poles(mu, alpha, beta * (1 + 1e-6)).real.max()
    below = theory.closed_loop_poles(mu, alpha, beta * (1 - 1e-6)).real.max()
    assert below > 0 > above


def test_no_beta_works_without_alpha_or_without_a_spanning_tree():
    assert not theory.second_order_consensus([1.0], alpha=0.0, beta=5.0)
    assert not theory.second_order_consensus([1.0], alpha=1.0, beta=0.0)     # marginal
    assert theory.critical_beta([0.0, 1.0], alpha=1.0) == np.inf
    assert theory.critical_beta([], alpha=1.0) == 0.0


def test_closed_loop_spectrum_is_the_union_of_the_per_eigenvalue_blocks():
    L = graph.laplacian(random_digraph(6, seed=5))
    full = np.linalg.eigvals(theory.closed_loop_matrix(L, 1.5, 0.9))
    blocks = theory.closed_loop_poles(np.linalg.eigvals(L), 1.5, 0.9).ravel()
    assert np.abs(full[:, None] - blocks[None]).min(axis=1).max() < 1e-6
    assert np.abs(blocks[:, None] - full[None]).min(axis=1).max() < 1e-6


# ------------------------------------------------------------------------------ sampling

@pytest.mark.parametrize("period", [0.01, 0.3, 2.0])
def test_zoh_and_euler_match_scipy_cont2discrete(period):
    for method in ("zoh", "euler"):
        Ad, Bd, *_ = cont2discrete((A, B, np.eye(2), np.zeros((2, 1))), period, method=method)
        got_Ad, got_Bd = theory.discretize(period, method)
        np.testing.assert_allclose(got_Ad, Ad, atol=1e-14)
        np.testing.assert_allclose(got_Bd, Bd, atol=1e-14)


@pytest.mark.parametrize("substeps", [1, 2, 7, 40])
def test_pymunk_hold_has_the_closed_form_and_tends_to_the_exact_hold(substeps):
    T, m = 0.4, substeps
    Ad, Bd = theory.discretize(T, "pymunk", substeps=m)
    np.testing.assert_allclose(Ad, [[1.0, T], [0.0, 1.0]], atol=1e-15)
    np.testing.assert_allclose(Bd.ravel(), [T**2 * (m - 1) / (2 * m), T], atol=1e-15)
    exact = theory.discretize(T, "zoh")[1]
    assert abs(Bd[0, 0] - exact[0, 0]) == pytest.approx(T**2 / (2 * m))   # O(1/m) gap
    if m == 1:
        np.testing.assert_allclose(Bd, theory.discretize(T, "euler")[1])


def test_sampled_blocks_give_the_spectral_radius_of_the_full_kronecker_loop():
    L = graph.laplacian(random_digraph(6, seed=8))
    mu = theory.formation_eigenvalues(np.linalg.eigvals(L))
    for method in theory.DISCRETIZATIONS:
        Ad, Bd = theory.discretize(0.2, method, substeps=4)
        full = np.linalg.eigvals(theory.sampled_closed_loop_matrix(L, 1.0, 1.5, Ad, Bd))
        # the common motion (mu = 0) contributes the double eigenvalue 1 of Ad
        full = full[np.argsort(np.abs(full - 1.0))[2:]]
        assert theory.sampled_spectral_radius(mu, 1.0, 1.5, 0.2, method, 4) == pytest.approx(
            np.abs(full).max(), rel=1e-6)


def test_largest_stable_period_for_euler_has_the_closed_form():
    # Euler maps a pole s to 1 + T s, inside the unit circle while T < -2 Re(s) / |s|^2.
    mu = theory.formation_eigenvalues(np.linalg.eigvals(graph.laplacian(random_digraph(6, 2))))
    poles = theory.closed_loop_poles(mu, 1.0, 2.0).ravel()
    expected = np.min(-2 * poles.real / np.abs(poles) ** 2)
    assert theory.largest_stable_period(mu, 1.0, 2.0, "euler") == pytest.approx(expected,
                                                                                rel=1e-9)


def test_largest_stable_period_is_the_stability_boundary():
    mu = theory.formation_eigenvalues(np.linalg.eigvals(graph.laplacian(graph.cycle(5))))
    alpha, beta, dt = 4.0, 2.3, 0.002
    T = theory.largest_stable_period(mu, alpha, beta, "zoh")
    assert theory.sampled_spectral_radius(mu, alpha, beta, T * (1 - 1e-6), "zoh") < 1
    assert theory.sampled_spectral_radius(mu, alpha, beta, T * (1 + 1e-6), "zoh") > 1
    T = theory.largest_stable_period(mu, alpha, beta, "pymunk", dt=dt)
    m = round(T / dt)
    assert m * dt == pytest.approx(T)
    assert theory.sampled_spectral_radius(mu, alpha, beta, m * dt, "pymunk", m) < 1
    assert theory.sampled_spectral_radius(mu, alpha, beta, (m + 1) * dt, "pymunk", m + 1) > 1
    assert theory.largest_stable_period([], alpha, beta) == np.inf
    assert theory.largest_stable_period(mu, alpha, 0.5 * beta, "zoh") == 0.0   # unstable


def test_settling_time_and_rates():
    assert theory.settling_time(0.5, 10.0, 0.5) == pytest.approx(np.log(20.0) / 0.5)
    assert theory.settling_time(0.5, 0.1, 0.5) == 0.0
    assert theory.settling_time(-0.1, 10.0, 0.5) == np.inf
    assert theory.sampled_convergence_rate(np.exp(-0.3), 0.1) == pytest.approx(3.0)
    assert theory.convergence_rate([]) == np.inf


# ---------------------------------------------------------------------------- the report

def test_a_single_agent_has_nothing_to_check():
    report = pmform.check(team(count=1, graph_spec={"kind": "complete"}))
    assert report.ok and report.formation_eigenvalues.size == 0
    assert "none: nothing to converge" in str(report)


def test_without_a_spanning_tree_the_report_names_the_groups():
    sc = team(count=4, graph_spec={"kind": "edges", "edges": [[1, 0], [3, 2]]})
    report = pmform.check(sc)
    assert report.roots == [] and report.source_groups == [[0], [2]]
    assert [c.name for c in report.failures][:2] == [
        "graph has a directed spanning tree", "continuous-time consensus (Yu-Chen-Cao)"]
    assert "{0} and {2}" in str(report)


def test_failing_gains_name_the_smallest_beta():
    sc = team(control={"alpha": 1.0, "beta": 0.5})
    report = pmform.check(sc)
    assert not report.ok
    assert report.critical_beta == pytest.approx(np.sqrt(0.9472135954999579))
    assert "needs beta > 0.9732" in str(report)


def test_velocity_tracking_is_checked_when_a_leader_tracks_a_velocity():
    sc = pmform.load_scenario(pmform.PAPER_SCENARIO).with_overrides(
        {"control.track_gain": 50.0})                            # 50 * 0.05 = 2.5 > 2
    failed = pmform.check(sc).failures
    assert [c.name for c in failed] == ["sampled velocity tracking (leader, avoiding agents)"]
    names = [c.name for c in pmform.check(team()).conditions]
    assert "sampled velocity tracking (leader, avoiding agents)" not in names


def test_too_large_a_team_is_reported_not_evaluated(monkeypatch):
    monkeypatch.setattr(graph, "MAX_EIGEN_NODES", 3)
    report = pmform.check(team(count=5))
    assert report.ok and report.eigenvalues is None
    assert [c.holds for c in report.conditions] == [True, None, None]
    assert "not evaluated" in str(report)


@pytest.mark.parametrize("module", [theory, stability])
def test_docstring_examples_run(module):
    assert doctest.testmod(module).failed == 0


# ----------------------------------------------------------------------------- the CLI

def write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


RING = """
[agents]
count = 5
leader = "none"
radius = 0.1
positions = [[12, 0], [4, 11], [-10, 7], [-10, -7], [4, -11]]
[graph]
kind = "cycle"
directed = true
[formation]
shape = "polygon"
size = 4.0
[control]
alpha = 1.0
beta = {beta}
[simulation]
duration = 1.0
"""


def test_check_exit_codes(tmp_path, capsys):
    stable = write(tmp_path, "stable.toml", RING.format(beta=1.5))
    unstable = write(tmp_path, "unstable.toml", RING.format(beta=0.5))
    malformed = write(tmp_path, "bad.toml", RING.format(beta=-1.0))

    assert main(["check", stable]) == 0
    assert "result: all conditions hold" in capsys.readouterr().out
    assert main(["check", unstable]) == 1
    out = capsys.readouterr().out
    assert "FAIL  continuous-time consensus" in out and "needs beta > 0.9732" in out
    assert main(["check", malformed]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and len(captured.err.strip().splitlines()) == 1
    assert "control.beta" in captured.err
    assert main(["check", unstable, "--set", "control.beta=1.2"]) == 0


def test_run_refuses_an_unstable_scenario_unless_allowed(tmp_path, capsys):
    unstable = write(tmp_path, "unstable.toml", RING.format(beta=0.5))
    out = tmp_path / "out"
    assert main(["run", unstable, "--out", str(out), "--quiet"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "continuous-time consensus" in err[0]
    assert "--allow-unstable" in err[0] and not out.exists()

    assert main(["run", unstable, "--out", str(out), "--quiet", "--allow-unstable"]) == 0
    assert (out / "metrics.json").exists()


def test_theory_page_examples_print_what_their_comments_say(capsys):
    text = (Path(__file__).resolve().parents[1] / "docs" / "theory.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert len(blocks) >= 3
    for block in blocks:
        exec(compile(block, "docs/theory.md", "exec"), {})
        expected = [c.strip() for c in re.findall(r"#(.*)$", block, re.M)]
        assert capsys.readouterr().out.splitlines() == expected
