"""The extension points (docs/extending.md): a potential kind and a control law, each one
file in docs/examples/, registered, checked against its own statement and run."""

from __future__ import annotations

import importlib
import re
import sys
from pathlib import Path

import numpy as np
import pytest

import pmform
from pmform.core import kinds, potentials
from pmform.core.laws import LAWS
from pmform.scenario import schema

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "docs" / "examples"


@pytest.fixture
def examples(monkeypatch):
    """The example modules imported (registering their kind and law); the registries and
    the schema are left as they were afterwards."""
    monkeypatch.syspath_prepend(str(EXAMPLES))
    before = schema.describe_keys()
    for name in ("exponential_potential", "brake_law", "exponential_paper"):
        sys.modules.pop(name, None)
    kind = importlib.import_module("exponential_potential")
    law = importlib.import_module("brake_law")
    yield kind, law
    kinds.KINDS.unregister("exponential")
    LAWS.unregister("brake")
    for name in ("exponential_potential", "brake_law", "exponential_paper"):
        sys.modules.pop(name, None)
    assert schema.describe_keys() == before


def test_the_page_shows_the_example_files_as_they_are():
    page = (ROOT / "docs" / "extending.md").read_text()
    shown = re.findall(r"<!-- file: (\S+) -->\n```python\n(.*?)```", page, flags=re.S)
    assert {name for name, _ in shown} == {"docs/examples/exponential_potential.py",
                                            "docs/examples/exponential_paper.py",
                                            "docs/examples/brake_law.py"}
    for name, text in shown:
        assert text == (ROOT / name).read_text(), name


def test_a_registered_kind_and_its_keys_are_scenario_keys(examples):
    keys = schema.describe_keys()
    assert "'exponential'" in keys and "exp_weight" in keys and "exp_length" in keys
    paper = pmform.load_scenario(pmform.PAPER_SCENARIO)
    sc = paper.with_overrides({"potential.kind": "exponential", "potential.exp_length": 3.0})
    assert sc.potential.kind == "exponential"
    assert sc.potential.arguments() == (300.0, 3.0, 0.0)
    with pytest.raises(pmform.ScenarioError, match="potential.exp_length"):
        paper.with_overrides({"potential.kind": "exponential", "potential.exp_length": 0.0})


def test_an_unknown_kind_or_mode_is_refused_not_replaced(examples):
    paper = pmform.load_scenario(pmform.PAPER_SCENARIO)
    with pytest.raises(pmform.ScenarioError, match="potential.kind.*'exponential'"):
        paper.with_overrides({"potential.kind": "exponentail"})
    with pytest.raises(pmform.ScenarioError, match="control.mode.*'brake'"):
        paper.with_overrides({"control.mode": "brak"})


def test_the_kind_against_its_formula_and_finite_differences(examples):
    from pmform.sim import kernels

    kind, _ = examples
    A, B = 300.0, 4.0
    d = np.linspace(0.2, 30.0, 40)
    R, r = 0.5, 2.0
    # the formula by hand: A exp(-(d - R - r)/B)
    np.testing.assert_allclose(kind.value(d * d, R, r, A, B, 0.0),
                               A * np.exp(-(d - R - r) / B), rtol=1e-14)
    h = 1e-6
    numeric = (kind.value((d + h) ** 2, R, r, A, B, 0.0)
               - kind.value((d - h) ** 2, R, r, A, B, 0.0)) / (2 * h) / (2 * d)
    np.testing.assert_allclose(kind.slope(d * d, R, r, A, B, 0.0), numeric, rtol=1e-6)
    value, slope = kernels.kind_callbacks("exponential")
    np.testing.assert_allclose([value(x * x, R, r, A, B, 0.0) for x in d],
                               kind.value(d * d, R, r, A, B, 0.0), rtol=1e-14)
    np.testing.assert_allclose([slope(x * x, R, r, A, B, 0.0) for x in d],
                               kind.slope(d * d, R, r, A, B, 0.0), rtol=1e-14)
    # through the NumPy API: the gradient is the finite difference of the potential
    params = potentials.PotentialParams(kind="exponential", options={"exp_weight": A,
                                                                     "exp_length": B})
    p = np.array([[3.0, 1.0], [-2.0, 4.0]])
    centers, radii = np.array([[0.0, 0.0], [5.0, 5.0]]), np.array([1.0, 2.0])
    grad = potentials.obstacle_gradient(p, centers, radii, 0.5, params)
    for axis in range(2):
        step = np.zeros(2)
        step[axis] = 1e-6
        numeric = (potentials.obstacle_potential(p + step, centers, radii, 0.5, params)
                   - potentials.obstacle_potential(p - step, centers, radii, 0.5, params)) / 2e-6
        np.testing.assert_allclose(grad[:, axis], numeric, rtol=1e-6)


def test_the_paper_scenario_with_the_new_kind_avoids_and_the_ablation_does_not(examples):
    sc = pmform.load_scenario(EXAMPLES / "exponential_paper.py")
    assert sc.potential.kind == "exponential"
    result = pmform.simulate(sc)
    assert result.metrics["status"] == "goal_reached"
    assert result.contact_count() == 0 and result.metrics["min_clearance"] > 0
    off = pmform.simulate(sc.with_overrides({"control.detection_radius": 0.0}))
    assert off.contact_count("agent-obstacle") > 0


def test_the_blended_law_runs_the_new_kind_through_the_compiled_gradient(examples):
    from pmform.sim.control import FormationController

    sc = pmform.load_scenario(EXAMPLES / "exponential_paper.py").with_overrides(
        {"control.mode": "blended"})
    controller = FormationController.from_scenario(sc)
    x = sc.positions + np.array([20.0, 20.0])          # near the obstacle
    v = np.zeros_like(x)
    u, _ = controller(x, v, 0.0)
    follower = controller.is_follower
    grad = potentials.obstacle_gradient(x, sc.obstacle_centers, sc.obstacle_radii, sc.radius,
                                        sc.potential)
    gain = sc.data["control"]["obstacle_gain"]
    want = controller.consensus(x, v)[follower] - gain * grad[follower]
    np.testing.assert_allclose(u[follower], want, rtol=1e-9, atol=1e-12)


def test_the_brake_law_brakes_the_agents_near_an_obstacle_and_stalls(examples):
    from pmform.sim.control import FormationController

    paper = pmform.load_scenario(pmform.PAPER_SCENARIO)
    sc = paper.with_overrides({"control.mode": "brake", "control.brake_gain": 3.0})
    controller = FormationController.from_scenario(sc)
    x = sc.positions.astype(float)
    x[0] = sc.obstacle_centers[0] + [sc.obstacle_radii[0] + 1.0, 0.0]   # 1 m off the surface
    v = np.arange(2 * len(x), dtype=float).reshape(-1, 2)
    u, modes = controller(x, v, 0.0)
    near, _ = controller._near_obstacle(x)
    assert near[0] and not near.all()
    np.testing.assert_array_equal(u[near], -3.0 * v[near])             # by hand
    np.testing.assert_array_equal(u[~near], controller.consensus(x, v)[~near])
    result = pmform.simulate(sc.with_overrides({"simulation.duration": 60.0}))
    assert not result.metrics["reached_goal"]
