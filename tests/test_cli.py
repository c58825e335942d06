"""The command line: the no-argument run from an empty directory, and bad input -> exit 2."""

import json
import subprocess
import sys

import numpy as np
import pytest
from matplotlib.image import imread

from pmform import kernels
from pmform.cli import main


def pmform_cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "pmform", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=300)


def test_run_without_arguments_in_an_empty_directory(tmp_path):
    done = pmform_cli("run", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "goal_reached" in done.stdout and "agent-obstacle 0" in done.stdout
    out = tmp_path / "runs" / "paper"
    names = {p.name for p in out.iterdir()}
    assert {"scenario.toml", "result.npz", "contacts.csv", "metrics.json",
            "trajectory.png"} <= names
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "goal_reached" and metrics["contacts_agent_obstacle"] == 0
    image = imread(out / "trajectory.png")
    assert image.shape[0] > 300 and image.shape[1] > 300
    assert np.ptp(image[..., :3]) > 0.5          # a real picture, not a blank canvas


@pytest.mark.parametrize("text, field", [
    ("[agents]\nradius = -2.0\n", "agents.radius"),
    ("[goal]\nx = 1\nwhere = 2\n", "goal.where"),
])
def test_bad_scenario_exits_2_with_one_line_and_writes_nothing(tmp_path, text, field):
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    done = pmform_cli("run", str(bad), "--out", "out", cwd=tmp_path)
    assert done.returncode == 2
    assert done.stdout == ""
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and str(bad) in lines[0] and field in lines[0]
    assert not (tmp_path / "out").exists() and not (tmp_path / "runs").exists()


def test_bad_override_exits_2(tmp_path, capsys):
    code = main(["run", "--set", "control.gain=3", "--out", str(tmp_path / "o"), "--quiet"])
    assert code == 2
    assert "control.gain" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("cached, quiet, announced", [(False, False, True), (True, False, False),
                                                     (False, True, False)])
def test_first_run_says_it_compiles(tmp_path, capsys, monkeypatch, cached, quiet, announced):
    monkeypatch.setattr(kernels, "cached", lambda: cached)
    code = main(["run", "--set", "simulation.duration=0.5", "--out", str(tmp_path / "o")]
                + ["--quiet"] * quiet)
    assert code == 0
    assert ("compiling the simulation kernels" in capsys.readouterr().err) == announced


def test_set_changes_the_run(tmp_path, capsys):
    code = main(["run", "--set", "simulation.duration=5", "--out", str(tmp_path / "o")])
    assert code == 0
    assert "finished" in capsys.readouterr().out
    metrics = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert metrics["sim_time"] == pytest.approx(5.0)


def test_max_contacts_gates_the_exit_code_and_the_summary_shows_every_kind(tmp_path, capsys):
    from pmform.scenario.load import LIBRARY

    wedge = str(LIBRARY / "wedge8.toml")
    off = ["--set", "control.team_avoidance=false", "--set", "simulation.duration=40"]
    code = main(["run", wedge, *off, "--out", str(tmp_path / "a"), "--max-contacts", "0"])
    out = capsys.readouterr()
    metrics = json.loads((tmp_path / "a" / "metrics.json").read_text())
    total = (metrics["contacts_agent_agent"] + metrics["contacts_agent_obstacle"]
             + metrics["contacts_agent_wall"])
    assert total > 0 and code == 1                     # written, then gated
    assert f"{total} contact episodes, more than --max-contacts 0" in out.err
    assert f"agent-wall {metrics['contacts_agent_wall']}" in out.out
    code = main(["run", wedge, *off, "--out", str(tmp_path / "b"),
                 "--max-contacts", str(total)])
    assert code == 0                                   # exactly at the limit passes
    corridor = str(LIBRARY / "corridor.py")
    main(["run", corridor, "--out", str(tmp_path / "c"), "--frames-every", "2000"])
    out = capsys.readouterr().out
    assert "walls " in out and f"frames            {tmp_path / 'c' / 'frames'}" in out
