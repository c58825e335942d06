"""Sweeps: the planned runs, equality with ``pmform run``, resume after SIGKILL, failure
isolation, the Dask executor, bad specs, and the example sweep files."""

import csv
import doctest
import importlib
import itertools
import json
import os
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

import pmform
from pmform.cli import main
from pmform.sim.script import Script
from pmform.sweeps import SweepSpec, load_sweep

sweep_module = importlib.import_module("pmform.sweeps.runner")
SWEEPS = Path(__file__).resolve().parents[1] / "sweeps"
VOLATILE = {"wall_time"}


def short_base(tmp_path, duration=10.0, name="base.toml"):
    """The paper scenario, shortened, with the obstacle moved onto the team's early path so
    that switching avoidance off (detection radius 0) gives agent-obstacle contacts."""
    base = pmform.load_scenario(pmform.PAPER_SCENARIO).with_overrides(
        {"simulation.duration": duration, "obstacles.0.x": 18.0, "obstacles.0.y": 24.0})
    path = tmp_path / name
    path.write_text(base.to_toml())
    return path


def leaderless_base(tmp_path):
    """Four agents on a complete graph without a leader (diverges with a huge alpha, no
    damping and a slow controller)."""
    base = pmform.Scenario.from_dict({
        "simulation": {"duration": 10.0},
        "agents": {"count": 4, "leader": "none",
                   "positions": [[0, 0], [4, 0], [0, 4], [4, 4]]},
        "graph": {"kind": "complete"}})
    path = tmp_path / "leaderless.toml"
    path.write_text(base.to_toml())
    return path


def read_rows(out):
    with open(out / "results.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def run_files(folder):
    """Bytes and modification time of every file of a run folder."""
    return {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in folder.iterdir()}


def without_volatile(metrics):
    return {k: v for k, v in metrics.items() if k not in VOLATILE}


def test_plan_of_a_2x2_grid_with_2_seeds():
    base = pmform.load_scenario(pmform.PAPER_SCENARIO)
    spec = SweepSpec(grid={"control.alpha": [0.5, 1.0], "control.beta": [1.0, 2.0]}, seeds=2)
    runs = spec.plan(base)
    expected = [{"control.alpha": a, "control.beta": b, "simulation.seed": s}
                for a, b, s in itertools.product([0.5, 1.0], [1.0, 2.0], [0, 1])]
    assert [run.params for run in runs] == expected
    assert [run.run_id for run in runs] == [base.with_overrides(p).digest() for p in expected]
    assert len({run.run_id for run in runs}) == 8


@pytest.mark.parametrize("name", ["pmform.sweeps", "pmform.sweeps.runner", "pmform.sweeps.spec"])
def test_docstring_examples(name):
    module = importlib.import_module(name)
    assert doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE).failed == 0


def test_zip_and_seeded_random_points():
    base = pmform.load_scenario(pmform.PAPER_SCENARIO)
    spec = SweepSpec(zipped={"control.alpha": [0.25, 1.0, 4.0], "control.beta": [1, 2, 4]},
                     ranges={"potential.sigma": [2.0, 6.0], "potential.headings": [4, 12]},
                     samples=5, sample_seed=3)
    points = spec.points()
    assert len(points) == 15
    assert [(p["control.alpha"], p["control.beta"]) for p in points[::5]] == [
        (0.25, 1), (1.0, 2), (4.0, 4)]
    sigma = [p["potential.sigma"] for p in points]
    headings = [p["potential.headings"] for p in points]
    assert all(2.0 <= s <= 6.0 for s in sigma) and len(set(sigma)) == 5
    assert all(isinstance(h, int) and 4 <= h <= 12 for h in headings)
    assert spec.points() == points                                   # seeded: the same again
    assert SweepSpec(ranges=spec.ranges, samples=5, sample_seed=4).points() != points[:5]
    assert len(spec.plan(base)) == 15


def test_sweep_runs_equal_pmform_run_and_the_table_matches_the_folders(tmp_path, capsys):
    base = short_base(tmp_path)
    out = tmp_path / "sweep"
    code = main(["sweep", str(base), "--grid", "control.alpha=0.5,1",
                 "--grid", "control.detection_radius=0,10", "--seeds", "2",
                 "--workers", "2", "--out", str(out)])
    assert code == 0, capsys.readouterr().err
    assert "8 run now, 0 already complete" in capsys.readouterr().out

    rows = read_rows(out)
    assert [(float(r["control.alpha"]), float(r["control.detection_radius"]),
             int(r["simulation.seed"])) for r in rows] == list(
        itertools.product([0.5, 1.0], [0.0, 10.0], [0, 1]))
    folders = sorted(p.name for p in (out / "runs").iterdir() if p.is_dir())
    assert folders == sorted(r["run"] for r in rows)
    for row in rows:                       # the id is the digest of the saved scenario
        saved = pmform.load_scenario(out / "runs" / row["run"] / "scenario.toml")
        assert saved.digest() == row["run"]
        assert not (out / "runs" / row["run"] / "result.npz").exists()
    contacts = {float(r["control.detection_radius"]): int(r["contacts_agent_obstacle"])
                for r in rows}
    assert contacts[0.0] > 0 and contacts[10.0] == 0

    chosen = next(r for r in rows if r["control.alpha"] == "0.5"
                  and r["control.detection_radius"] == "0.0" and r["simulation.seed"] == "1")
    single = tmp_path / "single"
    assert main(["run", str(base), "--set", "control.alpha=0.5",
                 "--set", "control.detection_radius=0", "--set", "simulation.seed=1",
                 "--out", str(single), "--quiet"]) == 0
    swept = json.loads((out / "runs" / chosen["run"] / "metrics.json").read_text())
    alone = json.loads((single / "metrics.json").read_text())
    assert without_volatile(swept) == without_volatile(alone)
    assert swept["contacts_agent_obstacle"] > 0
    assert (single / "scenario.toml").read_text() == (
        out / "runs" / chosen["run"] / "scenario.toml").read_text()

    image = imread(out / "summary.png")
    assert image.shape[1] > 1000 and np.ptp(image[..., :3]) > 0.5
    assert pmform.load_scenario(out / "base.toml").digest() == pmform.load_scenario(
        base).digest()
    assert main(["sweep", str(out / "sweep.toml"), "--quiet"]) == 0        # the record reruns


def test_resume_after_sigkill_loses_nothing_and_recomputes_nothing(tmp_path):
    base = short_base(tmp_path, duration=40.0)
    out = tmp_path / "sweep"
    command = [sys.executable, "-m", "pmform", "sweep", str(base), "--grid",
               "control.alpha=0.5,0.75,1,1.5,2,3", "--seeds", "2", "--workers", "2",
               "--out", str(out), "--quiet"]
    runs = out / "runs"
    process = subprocess.Popen(command, start_new_session=True, stdout=subprocess.DEVNULL,
                               stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and process.poll() is None:
        if runs.is_dir() and len([p for p in runs.iterdir() if not p.name.startswith(".")]) >= 2:
            break
        time.sleep(0.01)
    os.killpg(process.pid, signal.SIGKILL)       # the sweep and its workers
    process.wait(timeout=30)
    assert process.returncode == -signal.SIGKILL, process.stderr.read()

    finished = {p.name: run_files(p) for p in runs.iterdir() if not p.name.startswith(".")}
    assert 2 <= len(finished) < 12, "the kill came too late to test a resume"
    for files in finished.values():          # every run folder that exists is complete
        assert {"scenario.toml", "metrics.json", "contacts.csv"} <= set(files)
        json.loads(files["metrics.json"][0])

    done = subprocess.run(command[:-1], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert f"{12 - len(finished)} run now, {len(finished)} already complete" in done.stdout
    names = [p.name for p in runs.iterdir() if p.name != ".pmform.json"]
    assert len(names) == 12 and not [n for n in names if n.startswith(".")]
    rows = read_rows(out)
    assert sorted(r["run"] for r in rows) == sorted(names)
    for name, files in finished.items():      # not recomputed: bytes and times unchanged
        assert run_files(runs / name) == files


def test_diverged_and_raising_runs_are_recorded_while_the_others_complete(tmp_path, capsys,
                                                                          monkeypatch):
    out = tmp_path / "sweep"
    code = main(["sweep", str(leaderless_base(tmp_path)), "--zip", "control.alpha=1,400,2",
                 "--zip", "control.beta=2,0,2", "--zip", "simulation.control_period=0.05,0.5,0.1",
                 "--workers", "2", "--out", str(out)])
    assert code == 1
    assert "diverged 1" in capsys.readouterr().out
    statuses = [(r["control.alpha"], r["status"]) for r in read_rows(out)]
    assert statuses == [("1.0", "finished"), ("400.0", "diverged"), ("2.0", "finished")]

    real_simulate = sweep_module.simulate

    def simulate_or_raise(scenario, **kwargs):
        if scenario.data["control"]["beta"] == 3.0:
            raise RuntimeError("planner exploded")
        return real_simulate(scenario, **kwargs)

    monkeypatch.setattr(sweep_module, "simulate", simulate_or_raise)
    with ThreadPoolExecutor(2) as pool:            # any concurrent.futures executor works
        rows = pmform.sweep(short_base(tmp_path, duration=2.0),
                            grid={"control.beta": [1.0, 3.0, 2.0]},
                            out=tmp_path / "raising", executor=pool)
    assert [(r["control.beta"], r["status"]) for r in rows] == [
        (1.0, "finished"), (3.0, "error"), (2.0, "finished")]
    assert rows[1]["error"] == "RuntimeError: planner exploded"
    failed = tmp_path / "raising" / "runs" / rows[1]["run"]
    assert "planner exploded" in (failed / "error.txt").read_text()
    assert read_rows(tmp_path / "raising")[1]["error"] == "RuntimeError: planner exploded"


def stop_after_one_second(view):
    """A script hook (module level, so that it pickles)."""
    if view.t >= 1.0:
        view.stop("one second is enough")


def test_a_scripted_base_runs_with_its_script(tmp_path):
    base = pmform.load_scenario(short_base(tmp_path)).with_script(
        Script(hooks=[stop_after_one_second]))
    with ThreadPoolExecutor(2) as pool:
        rows = pmform.sweep(base, grid={"control.beta": [1.0, 2.0]}, out=tmp_path / "s",
                            executor=pool)
    assert [(r["status"], r["sim_time"]) for r in rows] == [("stopped", 1.0)] * 2
    record = (tmp_path / "s" / "sweep.toml").read_text()
    assert str(tmp_path / "base.toml") in record    # the source, not the data-only copy

    unpicklable = base.with_script(Script(hooks=[lambda view: None]))
    with pytest.raises(pmform.SweepError, match=r"\(attached code\) = .*pickle") as info:
        pmform.sweep(unpicklable, grid={"control.beta": [1.0, 2.0]}, out=tmp_path / "no",
                     workers=2)
    assert not isinstance(info.value, pmform.ScenarioError)  # the scenario itself is fine
    assert info.value.exit_code == 2
    assert not (tmp_path / "no").exists()


def test_dask_local_cluster_gives_the_rows_of_local_processes(tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    base = short_base(tmp_path, duration=5.0)
    spec = SweepSpec(grid={"control.detection_radius": [0.0, 10.0]}, seeds=2,
                     overrides={"control.alpha": 1.5})
    local = pmform.sweep(base, spec, out=tmp_path / "local", workers=2)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        on_dask = pmform.sweep(base, spec, out=tmp_path / "dask",
                               executor=client.get_executor())
    assert len(local) == 4
    assert [without_volatile(r) for r in on_dask] == [without_volatile(r) for r in local]

    cli = tmp_path / "cli"                      # the command line's own local Dask cluster
    assert main(["sweep", str(base), "--grid", "control.detection_radius=0,10", "--seeds", "2",
                 "--set", "control.alpha=1.5", "--dask", "local", "--workers", "2",
                 "--out", str(cli), "--quiet"]) == 0
    assert [without_volatile(r) for r in read_rows(cli)] == [
        without_volatile(r) for r in read_rows(tmp_path / "local")]


@pytest.mark.parametrize("args, shown", [
    (["--grid", "control.gain=1,2"], "control.gain"),
    (["--grid", "control.alpha="], "[grid] control.alpha = []"),
    (["--random", "control.alpha=2,1", "--samples", "3"], "[random] control.alpha = [2, 1]"),
    (["--random", "control.alpha=1,x", "--samples", "3"], "[random] control.alpha"),
    (["--random", "control.alpha=1,2"], "samples"),
    (["--zip", "control.alpha=1,2", "--zip", "control.beta=1"], "[zip]"),
    (["--grid", "control.alpha=1,-1"], "control.alpha = -1"),
    (["--grid", "simulation.seed=1,2", "--seeds", "2"], "simulation.seed"),
])
def test_bad_specs_exit_2_with_one_line(tmp_path, capsys, args, shown):
    out = tmp_path / "out"
    assert main(["sweep", *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("pmform: error: ") and shown in err[0]
    assert not out.exists()


@pytest.mark.parametrize("text, shown", [
    ('scenario = "base.toml"\n[grid]\n"control.alpha" = []\n', "[grid] control.alpha"),
    ('scenario = "base.toml"\n[grid.control]\nbeta = [1]\nwhat = [1, 2]\n', "control.what"),
    ('scenario = "base.toml"\n[random]\nsamples = 4\n"control.beta" = [1]\n', "control.beta"),
    ('scenario = "missing.toml"\n', "missing.toml"),
    ('scenario = "base.toml"\ngird = 3\n', "gird"),
])
def test_bad_sweep_files_exit_2_naming_the_file(tmp_path, capsys, text, shown):
    short_base(tmp_path)
    spec = tmp_path / "bad.toml"
    spec.write_text(text)
    assert main(["sweep", str(spec), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and shown in err[0]
    assert "bad.toml" in err[0] or "missing.toml" in err[0]
    assert not (tmp_path / "out").exists()


def test_dry_run_lists_the_runs_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["sweep", "--grid", "control.beta=1,2,3", "--out", str(out), "--dry-run"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 4 and "control.beta=3" in lines[2]
    assert lines[-1].endswith("0 complete, 3 to run") and not out.exists()


@pytest.mark.parametrize("path", sorted(SWEEPS.glob("*.toml")), ids=lambda p: p.name)
def test_example_sweep_files_plan(path):
    spec, base, _ = load_sweep(path)
    runs = spec.plan(pmform.load_scenario(base))
    assert len(runs) >= 4 and len({run.run_id for run in runs}) == len(runs)
