"""``pmform compare`` and the random fields (pmform.scenario.fields): the fields are what
they claim (brute force), a method is its overrides, and the table counts what
pmform.simulate counts."""

from __future__ import annotations

import csv
import itertools
import json

import numpy as np
import pytest

import pmform
from pmform.cli import main
from pmform.scenario.fields import FieldSpec, obstacles, random_field
from pmform.sweeps.compare import method_overrides

SPECS = [FieldSpec(team=t, starts=s)
         for t, s in itertools.product(["hexagon", "wedge"], ["formation", "random"])]


def test_fields_are_seeded():
    for spec in SPECS:
        a, b = random_field(17, spec), random_field(17, spec)
        assert np.array_equal(a.obstacle_centers, b.obstacle_centers)
        assert np.array_equal(a.positions, b.positions)
        assert not np.array_equal(a.obstacle_centers, random_field(18, spec).obstacle_centers)


@pytest.mark.parametrize("spec", SPECS, ids=lambda s: f"{s.team}-{s.starts}")
def test_no_obstacle_comes_near_another_the_starts_the_slots_or_the_goal(spec):
    gx, gy = np.meshgrid(np.linspace(spec.start_box[0], spec.start_box[2], 41),
                         np.linspace(spec.start_box[1], spec.start_box[3], 41))
    box = np.column_stack([gx.ravel(), gy.ravel()])
    for seed in range(25):
        sc = random_field(seed, spec)
        c, r = sc.obstacle_centers, sc.obstacle_radii
        assert spec.count[0] <= len(r) <= spec.count[1]
        assert np.all((r >= spec.radius[0]) & (r <= spec.radius[1]))
        low, high = np.array(spec.region[:2]), np.array(spec.region[2:])
        assert np.all(c - r[:, None] >= low - 1e-9) and np.all(c + r[:, None] <= high + 1e-9)
        for i, j in itertools.combinations(range(len(r)), 2):            # pairwise
            assert np.hypot(*(c[i] - c[j])) - r[i] - r[j] >= spec.gap - 1e-9
        for k in range(len(r)):
            assert np.hypot(*(box - c[k]).T).min() - r[k] >= spec.clearance - 1e-6
            assert np.hypot(*(sc.positions - c[k]).T).min() - r[k] - 1.0 > 0      # starts
            slots = np.array(spec.goal) + sc.offsets - sc.offsets[0]
            assert np.hypot(*(slots - c[k]).T).min() - r[k] - 1.0 >= spec.clearance - 1e-9
            assert np.hypot(*(np.array(spec.goal) - c[k])) > r[k]
        if spec.starts == "formation":
            np.testing.assert_allclose(sc.positions.mean(axis=0), [10.0, 10.0])
            np.testing.assert_allclose(sc.positions - sc.positions[0], sc.offsets - sc.offsets[0],
                                       atol=1e-12)


def test_an_impossible_field_is_refused():
    with pytest.raises(ValueError, match="placed"):
        obstacles(0, FieldSpec(count=(400, 400)), tries=2000)


def test_a_method_is_a_mode_and_options():
    assert method_overrides("paper") == {"control.mode": "paper",
                                         "control.team_avoidance": False,
                                         "control.escape": "none"}
    assert method_overrides("blended+team+cbf+escape") == {
        "control.mode": "blended", "control.team_avoidance": True, "control.safety": "cbf",
        "control.escape": "boundary"}
    for bad in ("papr", "paper+cbf+cbf", "paper+fast", ""):
        with pytest.raises(ValueError, match="method"):
            method_overrides(bad)


def test_pmform_compare_counts_what_simulate_counts_and_resumes(tmp_path, capsys):
    out = tmp_path / "cmp"
    args = ["compare", "--fields", "2", "--seed", "5", "--methods", "paper,paper+team+cbf",
            "--duration", "100", "--out", str(out), "--workers", "2", "--quiet"]
    assert main(args) == 0
    rows = list(csv.DictReader((out / "comparison.csv").open()))
    assert len(rows) == 4 and {r["method"] for r in rows} == {"paper", "paper+team+cbf"}
    for row in rows:                                                     # by hand, directly
        sc = random_field(int(row["case"].split("-")[1]), duration=100.0).with_overrides(
            method_overrides(row["method"]))
        m = pmform.simulate(sc).metrics
        assert int(row["contacts_agent_agent"]) == m["contacts_agent_agent"]
        assert int(row["contacts_agent_obstacle"]) == m["contacts_agent_obstacle"]
        assert row["status"] == m["status"]
    table = (out / "comparison.md").read_text()
    for method in ("paper", "paper+team+cbf"):
        mine = [r for r in rows if r["method"] == method]
        success = sum(1 for r in mine if r["reached_goal"] == "True"
                      and int(r["contacts_agent_agent"]) + int(r["contacts_agent_obstacle"])
                      + int(r["contacts_agent_wall"]) == 0)
        assert f"| `{method}` | {success}/2 |" in table
    assert (out / "comparison.png").stat().st_size > 10_000
    marker = json.loads((out / ".pmform.json").read_text())
    assert marker["kind"] == "sweep"
    before = {p.name for p in (out / "runs").iterdir()}
    assert main(args[:-1]) == 0                                          # resumes: no runs
    assert "0 runs done, 4 already there" in capsys.readouterr().out
    assert {p.name for p in (out / "runs").iterdir()} == before


def test_a_bad_method_is_one_line_and_exit_2(tmp_path, capsys):
    assert main(["compare", "--methods", "paper,warp", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--methods" in err[0] and "warp" in err[0]
    assert not (tmp_path / "x").exists()


def test_a_run_that_failed_is_counted_named_and_not_summed(tmp_path, capsys):
    """A comparison holding a run that ended in an error (its metrics.json says so, as the
    sweep writes it): the table counts it among the runs and names it, the other columns
    are the other run's, one line on stderr names the run, and the exit code is 1."""
    out = tmp_path / "cmp"
    args = ["compare", "--fields", "2", "--methods", "blended", "--duration", "20",
            "--out", str(out), "--workers", "1", "--quiet"]
    assert main(args) == 0
    rows = list(csv.DictReader((out / "comparison.csv").open()))
    failed, kept = rows
    (out / "runs" / failed["run"] / "metrics.json").write_text(
        json.dumps({"status": "error", "error": "RuntimeError: planted"}))
    capsys.readouterr()
    assert main(args) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "RuntimeError: planted" in err[0] and failed["run"] in err[0]
    table = (out / "comparison.md").read_text()
    assert "| `blended` (1 failed with an error) |" in table
    assert f"| {int(kept['contacts_agent_agent'])} |" in table
    rows = list(csv.DictReader((out / "comparison.csv").open()))
    assert [r["status"] for r in rows] == ["error", kept["status"]]
