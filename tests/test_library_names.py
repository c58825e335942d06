"""The library by name from any folder: ``pmform run crossing``, ``load_scenario("ring")``."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import pmform
from pmform.cli import main
from pmform.scenario.load import LIBRARY, library_file


def test_a_library_name_is_its_file_and_a_local_file_comes_first(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert library_file("crossing") == LIBRARY / "crossing.py"
    assert library_file("ring.toml") == LIBRARY / "ring.toml"
    by_name, by_path = pmform.load_scenario("ring"), pmform.load_scenario(LIBRARY / "ring.toml")
    assert by_name.digest() == by_path.digest()
    (tmp_path / "ring.toml").write_text((LIBRARY / "paper.toml").read_text())
    assert library_file("ring.toml") == Path("ring.toml")                # the local file
    assert library_file("sub/ring.toml").as_posix() == "sub/ring.toml"   # a path stays one


def test_pmform_run_takes_a_library_name_from_any_folder(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["run", "ring", "--set", "simulation.duration=3", "--quiet"]) == 0
    metrics = json.loads((tmp_path / "runs" / "ring" / "metrics.json").read_text())
    assert metrics["sim_time"] == pytest.approx(3.0)


def test_an_unknown_name_is_one_line_with_the_nearest_name(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["run", "crosing", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "did you mean 'crossing'?" in err[0] and "wedge8" in err[0]
    assert not (tmp_path / "runs").exists()
