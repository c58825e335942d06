"""Scenario validation: every class of bad input names the file, the field and the expectation."""

import textwrap

import numpy as np
import pytest

import pmform
from pmform.scenario import SCHEMA, ScenarioError, parse_override


def write(tmp_path, text, name="bad.toml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def test_paper_scenario_resolves_to_the_report_case():
    sc = pmform.load_scenario(pmform.PAPER_SCENARIO)
    assert sc.n_agents == 4 and sc.leader == 3
    assert sc.adjacency.tolist() == [[0, 1, 1, 1], [1, 0, 1, 1], [1, 1, 0, 1], [0, 0, 0, 0]]
    assert sc.obstacle_centers.tolist() == [[50.0, 50.0]]
    assert sc.goal.tolist() == [100.0, 100.0]
    assert sc.data["control"]["detection_radius"] == 10.0
    assert np.allclose(sc.offsets[sc.leader], 0.0)
    assert sc.substeps == 5


def test_defaults_fill_every_key_of_the_schema():
    sc = pmform.Scenario.from_dict({})
    for section, keys in SCHEMA.items():
        assert set(sc.data[section]) == set(keys)


@pytest.mark.parametrize("text, path, expected", [
    ("[agents]\ncolour = 3\n", "agents.colour", "one of the keys"),
    ("[agent]\ncount = 3\n", "agent", "one of the sections"),
    ("[agents]\ncount = \"four\"\n", "agents.count", "an integer in [1, 1000000]"),
    ("[agents]\nradius = -1.0\n", "agents.radius", "positive"),
    ("[agents]\nleader = 7\n", "agents.leader", "an agent index 0..3"),
    ("[formation]\nshape = \"offsets\"\noffsets = [[0, 0], [1, 0]]\n", "formation.offsets",
     "4 [x, y] pairs"),
    ("[agents]\npositions = [[50, 50], [0, 0], [5, 0], [0, 5]]\n[[obstacles]]\nx = 51\n"
     "y = 50\nradius = 3\n", "agents.positions.0", "outside obstacle 0"),
    ("[[obstacles]]\nx = 1\ny = 2\n", "obstacles.0.radius", "a positive distance"),
    ("[[obstacles]]\nx = 1\ny = 2\nradius = -3\n", "obstacles.0.radius", "a positive distance"),
    ("[simulation]\ndt = 0.01\ncontrol_period = 0.015\n", "simulation.control_period",
     "whole multiple"),
    ("[graph]\nkind = \"tree\"\n", "graph.kind", "one of complete"),
    ("[graph]\nedges = [[0, 9]]\n", "graph.edges", "node 9"),
    ("[agents]\npositions = [[0, 0], [0.5, 0], [5, 0], [0, 5]]\n", "agents.positions.",
     "does not overlap"),
    ("this is = not toml [", "(file)", "valid TOML"),
])
def test_bad_files_raise_scenario_error_naming_the_field(tmp_path, text, path, expected):
    file = write(tmp_path, text)
    with pytest.raises(ScenarioError) as info:
        pmform.load_scenario(file)
    message = str(info.value)
    assert message.startswith(str(file))
    assert path in message
    assert expected in message


def test_overrides_and_set_share_one_path():
    sc = pmform.load_scenario(pmform.PAPER_SCENARIO)
    key, value = parse_override("control.beta=2.5")
    assert (key, value) == ("control.beta", 2.5)
    assert sc.with_overrides({key: value}).data["control"]["beta"] == 2.5
    assert parse_override('control.mode="blended"')[1] == "blended"
    assert parse_override("control.mode=blended")[1] == "blended"
    moved = sc.with_overrides(dict([parse_override("obstacles.0.radius=3")]))
    assert moved.obstacle_radii.tolist() == [3.0]
    with pytest.raises(ScenarioError, match="control.betta"):
        sc.with_overrides({"control.betta": 1.0})
    with pytest.raises(ScenarioError, match="obstacles.4.x"):
        sc.with_overrides({"obstacles.4.x": 1.0})
    with pytest.raises(ScenarioError, match=r"control.beta = -1.*a number in \[0, 1e6\]"):
        sc.with_overrides({"control.beta": -1})


def test_random_positions_are_seeded_and_clear_of_obstacles():
    raw = {"agents": {"count": 30, "leader": "none", "box": [0, 0, 20, 20]},
           "graph": {"kind": "complete"}, "formation": {"shape": "grid"},
           "obstacles": [{"x": 10, "y": 10, "radius": 4}]}
    a = pmform.Scenario.from_dict(raw)
    b = pmform.Scenario.from_dict(raw)
    c = pmform.Scenario.from_dict({**raw, "simulation": {"seed": 1}})
    assert np.array_equal(a.positions, b.positions)
    assert not np.array_equal(a.positions, c.positions)
    assert (np.linalg.norm(a.positions - 10, axis=1) > 5).all()
    assert ((a.positions >= 0) & (a.positions <= 20)).all()


def test_python_scenario_file_loads(tmp_path):
    file = write(tmp_path, """
        def scenario():
            return {"agents": {"count": 3, "leader": 0}, "graph": {"kind": "star"},
                    "formation": {"shape": "wedge"}}
        """, name="mine.py")
    sc = pmform.load_scenario(file)
    assert sc.n_agents == 3 and sc.leader == 0
    bad = write(tmp_path, "def scenario():\n    return {'agents': {'count': 0}}\n", "bad.py")
    with pytest.raises(ScenarioError, match=r"bad.py: agents.count = 0"):
        pmform.load_scenario(bad)


def test_resolved_scenario_round_trips_through_toml(tmp_path):
    sc = pmform.load_scenario(pmform.PAPER_SCENARIO).with_overrides({"control.beta": 3.0})
    file = tmp_path / "scenario.toml"
    file.write_text(sc.to_toml())
    again = pmform.load_scenario(file)
    assert again.data == sc.data
    assert again.digest() == sc.digest()


def test_docs_list_every_key_as_pmform_keys_does():
    from pathlib import Path

    from pmform.scenario import describe_keys

    text = (Path(__file__).parents[1] / "docs" / "scenarios.md").read_text()
    listed = text.split("## Every key", 1)[1].split("```")[1].strip("\n")
    assert listed == describe_keys()


def test_digest_of_a_scripted_scenario_ignores_how_its_path_is_spelled(monkeypatch):
    from pathlib import Path

    root = Path(__file__).parents[1]
    monkeypatch.chdir(root)
    plain = pmform.load_scenario("scenarios/corridor.py")
    roundabout = pmform.load_scenario("./pmform/../scenarios/./corridor.py")
    assert plain.script is not None
    assert plain.digest() == roundabout.digest()
    assert plain.digest() != pmform.Scenario.from_dict(plain.data).digest()   # script counts


def test_agents_start_on_their_slots_with_the_leader_at_the_box_centre():
    sc = pmform.Scenario.from_dict({
        "agents": {"count": 5, "leader": 2, "start": "formation", "box": [10, 20, 30, 60]},
        "formation": {"shape": "line", "spacing": 3.0}, "graph": {"kind": "complete"}})
    np.testing.assert_allclose(sc.positions[2], [20.0, 40.0])          # the box's centre
    np.testing.assert_allclose(sc.positions - sc.positions[2], sc.offsets - sc.offsets[2])
    free = pmform.Scenario.from_dict({
        "agents": {"count": 4, "leader": "none", "start": "formation", "box": [0, 0, 10, 10]},
        "formation": {"shape": "polygon", "size": 3.0}, "graph": {"kind": "complete"}})
    np.testing.assert_allclose(free.positions.mean(axis=0), [5.0, 5.0])
    with pytest.raises(pmform.ScenarioError, match="agents.start"):
        pmform.Scenario.from_dict({"agents": {"count": 2, "leader": 0, "start": "formation",
                                           "positions": [[0, 0], [5, 5]]}})
