"""The extension points (docs/extending.md): a potential kind, a control law and an obstacle
shape, each one file in docs/examples/, registered, checked against its own statement and
run."""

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
from pmform.scenario import schema, shapes

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "docs" / "examples"
MODULES = ("exponential_potential", "brake_law", "exponential_paper", "box_shape", "box_paper")


@pytest.fixture
def examples(monkeypatch):
    """The example modules imported (registering their kind and law); the registries and
    the schema are left as they were afterwards."""
    monkeypatch.syspath_prepend(str(EXAMPLES))
    before = schema.describe_keys()
    for name in MODULES:
        sys.modules.pop(name, None)
    kind = importlib.import_module("exponential_potential")
    law = importlib.import_module("brake_law")
    shape = importlib.import_module("box_shape")
    yield kind, law, shape
    kinds.KINDS.unregister("exponential")
    LAWS.unregister("brake")
    shapes.SHAPES.unregister("boxes")
    for name in MODULES:
        sys.modules.pop(name, None)
    assert schema.describe_keys() == before


def test_the_page_shows_the_example_files_as_they_are():
    page = (ROOT / "docs" / "extending.md").read_text()
    shown = re.findall(r"<!-- file: (\S+) -->\n```python\n(.*?)```", page, flags=re.S)
    assert {name for name, _ in shown} == {"docs/examples/exponential_potential.py",
                                            "docs/examples/exponential_paper.py",
                                            "docs/examples/brake_law.py",
                                            "docs/examples/box_shape.py",
                                            "docs/examples/box_paper.py"}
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

    kind, _, _ = examples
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


# ----------------------------------------------------------------------------- the shape

BOX = {"x": 1.0, "y": 2.0, "width": 4.0, "height": 2.0, "rotation": 90.0, "radius": 0.5}


def _with_boxes(boxes, walls=()):
    paper = pmform.load_scenario(pmform.PAPER_SCENARIO)
    return pmform.Scenario.from_dict({**paper.data, "obstacles": [], "walls": list(walls),
                                      "boxes": boxes})


def test_a_registered_shape_is_a_list_section_with_its_keys(examples):
    keys = schema.describe_keys()
    assert "[[boxes]]   (a list of tables: rectangles outlined by four walls)" in keys
    sc = _with_boxes([BOX])
    assert sc.with_overrides({"boxes.0.width": 6.0}).wall_radii.shape == (4,)
    for override, field in (({"boxes.0.width": 0.0}, "boxes.0.width"),
                            ({"boxes.0.depth": 1.0}, "boxes.0.depth")):
        with pytest.raises(pmform.ScenarioError, match=field):
            sc.with_overrides(override)
    with pytest.raises(pmform.ScenarioError, match="boxes.0.x"):
        _with_boxes([{k: v for k, v in BOX.items() if k != "x"}])


def test_an_unregistered_shape_is_refused_as_an_unknown_section():
    paper = pmform.load_scenario(pmform.PAPER_SCENARIO)
    with pytest.raises(pmform.ScenarioError,
                       match="boxes.*one of the sections.*obstacle shape not registered"):
        pmform.Scenario.from_dict({**paper.data, "boxes": [BOX]})


def test_the_box_is_the_four_walls_of_its_corners_computed_by_hand(examples):
    wall = {"a": [-30.0, 0.0], "b": [-30.0, 5.0], "radius": 0.25}
    sc = _with_boxes([BOX], walls=[wall])
    # centre (1, 2), 4 x 2, turned 90 degrees: the corners (-2,-1), (2,-1), (2,1), (-2,1)
    # about the centre become (2, 0), (2, 4), (0, 4), (0, 0)
    corners = np.array([[2.0, 0.0], [2.0, 4.0], [0.0, 4.0], [0.0, 0.0]])
    np.testing.assert_allclose(sc.wall_starts, [wall["a"], *corners], atol=1e-12)
    np.testing.assert_allclose(sc.wall_ends, [wall["b"], *np.roll(corners, -1, axis=0)],
                               atol=1e-12)
    np.testing.assert_array_equal(sc.wall_radii, [0.25, 0.5, 0.5, 0.5, 0.5])


def _gap_to_segments(points, starts, ends, radii):
    """Brute force: each point's distance to the nearest of the segments, less its radius."""
    gaps = []
    for a, b, r in zip(starts, ends, radii, strict=True):
        t = np.clip(((points - a) @ (b - a)) / ((b - a) @ (b - a)), 0.0, 1.0)
        nearest = a + t[..., None] * (b - a)
        gaps.append(np.linalg.norm(points - nearest, axis=-1) - r)
    return np.min(gaps, axis=0)


def test_the_paper_scenario_avoids_the_box_and_the_ablation_hits_it(examples):
    sc = pmform.load_scenario(EXAMPLES / "box_paper.py").with_overrides(
        {"simulation.clearance_horizon": 20.0})       # record the wall clearance unclipped
    assert len(sc.obstacle_radii) == 0 and len(sc.wall_radii) == 4
    result = pmform.simulate(sc)
    assert result.metrics["status"] == "goal_reached"
    assert result.contact_count() == 0
    surface = _gap_to_segments(result.positions, sc.wall_starts, sc.wall_ends, sc.wall_radii)
    brute = (surface - sc.radius).min(axis=1)
    close = brute < 20.0                        # beyond it the record is capped at 20 m
    assert close.sum() > 1000
    np.testing.assert_allclose(result.clearance_walls[close], brute[close], atol=1e-9)
    assert result.clearance_walls.min() > 0
    off = pmform.simulate(sc.with_overrides({"control.detection_radius": 0.0}))
    assert off.contact_count("agent-wall") > 0
