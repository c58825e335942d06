"""Every file in scenarios/ loads and runs to the outcome its description states.

Each check below is the "Should show" paragraph of the file's docstring or leading comment,
as assertions; a file without a check here fails ``test_every_library_file_has_a_check``.
"""

import numpy as np
import pytest

import pmform
from pmform.cli import main
from pmform.core.modes import AVOIDING
from pmform.scenario import LIBRARY, describe_file, library
from pmform.testing import (
    assert_formation_holds,
    assert_min_clearance,
    assert_no_contacts,
    assert_reaches_goal,
    assert_within_limits,
)


def run(name, overrides=None, script=True):
    sc = pmform.load_scenario(LIBRARY / name)
    if not script:
        sc = sc.with_script(None)
    return pmform.simulate(sc.with_overrides(overrides) if overrides else sc)


def arrives(res, within, clearance=0.0):
    """Goal reached in formation by ``within`` seconds, no contact, clearance kept."""
    assert_reaches_goal(res, within=within)
    assert_formation_holds(res, after=res.t[-1])
    assert_no_contacts(res)
    assert_min_clearance(res, at_least=clearance)


def check_paper():
    res = run("paper.toml")
    arrives(res, within=80.0, clearance=1.0)
    assert (res.modes == AVOIDING).any()                        # it split round the obstacle


def heading_errors(res):
    """Each robot's final heading minus the direction from the start of the formation's
    reference to the target, wrapped into (-pi, pi]."""
    sc = res.scenario
    start = res.positions[0, sc.leader] - sc.offsets[sc.leader]
    travel = np.arctan2(*(sc.goal - start)[::-1])
    return np.angle(np.exp(1j * (res.headings[-1] - travel)))


def check_paper_unicycle():
    res = run("paper_unicycle.toml")
    arrives(res, within=80.0, clearance=1.0)
    assert_within_limits(res)
    assert np.abs(res.wheel_speeds).max() > 3.9             # the limit was reached
    assert (res.modes == AVOIDING).any()
    assert np.all(np.abs(heading_errors(res)) < np.radians(30.0))
    assert res.scenario.data["agents"]["headings"] is None   # drawn from the seed


def check_corridor_unicycle():
    res = run("corridor_unicycle.py")
    arrives(res, within=75.0)
    assert_min_clearance(res, at_least=2.0, kind="agent-wall")
    assert_within_limits(res)
    assert np.all(np.abs(np.angle(np.exp(1j * res.headings[0]))) > 2.8)  # started facing away
    assert np.all(np.abs(heading_errors(res)) < np.radians(30.0))


def check_cluttered():
    res = run("cluttered.toml")
    arrives(res, within=110.0)
    assert_min_clearance(res, at_least=1.5, kind="agent-obstacle")
    assert_min_clearance(res, at_least=0.5, kind="agent-agent")
    assert len(res.scenario.obstacle_radii) == 9 and res.scenario.n_agents >= 6


def check_corridor():
    res = run("corridor.py")
    arrives(res, within=75.0)
    assert_min_clearance(res, at_least=2.0, kind="agent-wall")
    assert res.scenario.walls is not None
    # the rectangle (10 m across, plus the agents' radii) is wider than the corridor (8 m)
    assert np.ptp(res.scenario.offsets[:, 1]) + 2.0 > 8.0
    # without the formation change and the escape the followers never get through
    stuck = run("corridor.py", {"control.escape": "none"}, script=False)
    assert not stuck.metrics["reached_goal"]
    assert np.count_nonzero(stuck.positions[-1, :, 0] < 50.0) == 2    # behind the barrier
    # with the escape (the default) they follow the barrier round, later and off-slot
    round_it = run("corridor.py", script=False)
    assert round_it.metrics["reached_goal"] and round_it.metrics["escape_episodes"] >= 1
    assert round_it.metrics["time_to_goal"] > res.metrics["time_to_goal"] + 10.0


def check_crossing():
    res = run("crossing.py")
    arrives(res, within=80.0, clearance=2.0)
    track = res.obstacle_positions[:, 0]
    assert np.ptp(track[:, 0]) > 50 and np.ptp(track[:, 1]) > 50    # it really moved across
    assert (res.modes == AVOIDING).any()
    blind = run("crossing.py", {"control.detection_radius": 0.0})
    assert blind.contact_count("agent-obstacle") >= 10


def check_goal_near_obstacle():
    gaussian = run("goal_near_obstacle.py")
    arrives(gaussian, within=80.0)
    classical = run("goal_near_obstacle.py", {"potential.kind": "classical"})
    assert classical.metrics["status"] == "stalled"
    assert 1.5 < classical.metrics["final_goal_distance"] < 3.0      # about 2 m short
    assert_no_contacts(classical)
    with pytest.raises(AssertionError, match='goal not reached: the run ended "stalled"'):
        assert_reaches_goal(classical)


def check_grid100():
    res = run("grid100.py")
    assert res.scenario.n_agents == 100
    arrives(res, within=160.0, clearance=0.0)
    assert_min_clearance(res, at_least=2.0, kind="agent-obstacle")
    assert 25.0 < res.metrics["max_formation_error"] < 50.0        # stretched, then re-formed


def check_ring():
    res = run("ring.toml")
    arrives(res, within=60.0)
    assert res.scenario.leader is None
    start = res.positions[0].mean(axis=0)
    np.testing.assert_allclose(res.positions[-1].mean(axis=0), start, atol=1e-9)
    unstable = run("ring.toml", {"control.beta": 1.5})
    assert not unstable.metrics["reached_goal"]
    assert unstable.metrics["max_formation_error"] > 2 * unstable.formation_error[0]


def check_wedge8():
    res = run("wedge8.toml")
    arrives(res, within=110.0)
    off = run("wedge8.toml", {"control.team_avoidance": False})
    assert off.contact_count("agent-agent") > 20          # the report's law: teammates collide
    filtered = run("wedge8.toml", {"control.team_avoidance": False, "control.safety": "cbf"})
    assert filtered.contact_count() == 0 and filtered.metrics["reached_goal"]


def escapes(name, within):
    """Reached with boundary following (as the file sets it), stalled without."""
    res = run(name)
    arrives(res, within=within)
    assert res.metrics["escape_episodes"] >= 1
    assert run(name, {"control.escape": "none"}).metrics["status"] == "stalled"


def check_u_trap():
    escapes("u_trap.toml", within=190.0)
    for alpha in (0.9, 1.1):                  # its gain 10 % off: the team still gets out
        arrives(run("u_trap.toml", {"control.alpha": alpha}), within=290.0)


def check_narrow_gap():
    escapes("narrow_gap.toml", within=80.0)


CHECKS = {"paper.toml": check_paper, "cluttered.toml": check_cluttered,
          "corridor.py": check_corridor, "paper_unicycle.toml": check_paper_unicycle,
          "corridor_unicycle.py": check_corridor_unicycle, "crossing.py": check_crossing,
          "goal_near_obstacle.py": check_goal_near_obstacle, "grid100.py": check_grid100,
          "ring.toml": check_ring, "wedge8.toml": check_wedge8,
          "u_trap.toml": check_u_trap, "narrow_gap.toml": check_narrow_gap}


def test_every_library_file_has_a_check_and_a_description():
    files = library()
    assert {path.name for path, _ in files} == set(CHECKS)
    for path, description in files:
        assert len(description) > 20 and "\n" not in description, path.name
        text = path.read_text()
        assert "Should show" in text and "Demonstrates" in text or path.name == "paper.toml"


@pytest.mark.parametrize("name", sorted(CHECKS))
def test_library_scenario_runs_to_its_stated_outcome(name):
    CHECKS[name]()


def test_pmform_scenarios_lists_the_library(capsys):
    assert main(["scenarios"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == sorted(CHECKS)
    assert lines[1].endswith(describe_file(LIBRARY / "corridor.py"))
    assert main(["scenarios", "/no/such/folder"]) == 2
