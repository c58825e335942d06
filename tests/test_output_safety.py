"""Output folders: pmform never deletes or changes what it did not write (pmform.folders).

Every case runs inside its own temporary working folder. The oracle is the file system
itself: a snapshot (paths, sizes, SHA-256 of contents) of the user's files before and after.
"""

import doctest
import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import pmform
from pmform import folders
from pmform.errors import OutputError

SHORT = ["--set", "simulation.duration=0.5"]


def snapshot(root: Path) -> dict:
    """Every file under ``root`` with its size and hash, and every folder."""
    found = {}
    for here, dirs, files in os.walk(root):
        for name in dirs:
            found[os.path.relpath(os.path.join(here, name), root) + "/"] = None
        for name in files:
            path = Path(here, name)
            found[os.path.relpath(path, root)] = hashlib.sha256(path.read_bytes()).hexdigest()
    return found


def pmform_cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "pmform", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=120)


def user_folder(path: Path) -> Path:
    path.mkdir(parents=True)
    (path / "thesis.tex").write_text("months of work")
    (path / "data").mkdir()
    (path / "data" / "measurements.csv").write_text("1,2,3\n")
    return path


@pytest.fixture(scope="module")
def short_result():
    return pmform.simulate(pmform.load_scenario(pmform.PAPER_SCENARIO).with_overrides(
        {"simulation.duration": 0.5}))


def test_doctests_of_the_folders_module():
    assert doctest.testmod(folders).failed == 0


@pytest.mark.parametrize("target", [".", "..", "./", "sub/..", "sub/../..", "{cwd}",
                                    "{cwd}/", "{parent}", "/", "~", "{home}"])
def test_the_working_folder_its_ancestors_home_and_root_are_never_targets(tmp_path, monkeypatch,
                                                                          short_result, target):
    (tmp_path / "sub").mkdir()
    monkeypatch.chdir(tmp_path)
    spelled = target.format(cwd=tmp_path, parent=tmp_path.parent,
                            home=os.path.expanduser("~"))
    spelled = os.path.expanduser(spelled)
    before = snapshot(tmp_path)
    with pytest.raises(OutputError, match="never writes there"):
        short_result.save(spelled)
    assert snapshot(tmp_path) == before


def test_a_symlink_to_the_working_folder_or_a_user_folder_is_refused(tmp_path, monkeypatch,
                                                                     short_result):
    monkeypatch.chdir(tmp_path)
    user_folder(tmp_path / "mine")
    os.symlink(tmp_path, tmp_path / "here")
    os.symlink(tmp_path / "mine", tmp_path / "link")
    before = snapshot(tmp_path)
    with pytest.raises(OutputError, match="never writes there"):
        short_result.save("here")
    for spelled in ("link", "link/"):
        with pytest.raises(OutputError, match="symbolic link"):
            short_result.save(spelled)
    assert snapshot(tmp_path) == before


def test_run_out_a_user_folder_is_refused_before_simulating(tmp_path):
    user_folder(tmp_path / "mine")
    before = snapshot(tmp_path)
    done = pmform_cli("run", "--out", "mine", *SHORT, cwd=tmp_path)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "did not write" in lines[0] and "--out" in lines[0]
    assert done.stdout == ""                                # no summary: nothing simulated
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("target, why", [("afile", "is a file"),
                                         ("afile/out", "is a file, so nothing"),
                                         ("afile/deeper/out", "is a file, so nothing")])
def test_run_out_a_file_or_under_a_file_is_refused(tmp_path, target, why):
    (tmp_path / "afile").write_text("notes")
    before = snapshot(tmp_path)
    done = pmform_cli("run", "--out", target, *SHORT, cwd=tmp_path)
    assert done.returncode == 2 and why in done.stderr and len(done.stderr.splitlines()) == 1
    assert snapshot(tmp_path) == before


def test_an_own_run_folder_is_replaced_whole_and_nothing_else_is_left(tmp_path, monkeypatch,
                                                                      short_result):
    monkeypatch.chdir(tmp_path)
    short_result.save("out", frames_every=20)
    assert (tmp_path / "out" / "frames" / "frame_00000.png").is_file()
    short_result.save("out")                                   # no frames this time
    assert sorted(os.listdir(tmp_path)) == ["out"]             # no temporary or old sibling
    assert not (tmp_path / "out" / "frames").exists()
    assert pmform.Result.load("out").positions.shape == short_result.positions.shape


def test_an_own_run_folder_with_a_user_file_added_is_refused(tmp_path, monkeypatch,
                                                             short_result):
    monkeypatch.chdir(tmp_path)
    short_result.save("out", frames_every=20)
    (tmp_path / "out" / "my_notes.md").write_text("observations")
    (tmp_path / "out" / "frames" / "annotated.png").write_bytes(b"mine")
    before = snapshot(tmp_path)
    with pytest.raises(OutputError, match="frames/annotated.png"):
        short_result.save("out")
    (tmp_path / "out" / "frames" / "annotated.png").unlink()
    with pytest.raises(OutputError, match="my_notes.md"):
        short_result.save("out")
    before.pop("out/frames/annotated.png")
    assert snapshot(tmp_path) == before


def test_an_empty_folder_is_used(tmp_path, monkeypatch, short_result):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "empty").mkdir()
    short_result.save("empty")
    assert (tmp_path / "empty" / "result.npz").is_file()


def test_a_failed_save_leaves_the_earlier_run_and_no_temporary_folder(tmp_path, monkeypatch,
                                                                      short_result):
    monkeypatch.chdir(tmp_path)
    short_result.save("out")
    before = snapshot(tmp_path)

    def broken(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr("pmform.output.render.plot_metrics", broken)
    with pytest.raises(RuntimeError, match="disk full"):
        short_result.save("out")
    assert snapshot(tmp_path) == before


def test_default_folder_same_run_replaces_a_different_run_goes_beside(tmp_path):
    user_folder(tmp_path / "runs" / "paper-3")                  # the user's, in the way
    first = pmform_cli("run", *SHORT, cwd=tmp_path)
    assert first.returncode == 0 and "output            runs/paper" in first.stdout
    digest = folders.read_marker(tmp_path / "runs" / "paper")["scenario"]
    again = pmform_cli("run", *SHORT, cwd=tmp_path)
    assert again.returncode == 0 and "runs/paper\n" in again.stdout
    assert sorted(os.listdir(tmp_path / "runs")) == ["paper", "paper-3"]
    other = pmform_cli("run", "--set", "simulation.duration=0.6", cwd=tmp_path)
    assert other.returncode == 0
    assert "runs/paper holds another run; writing runs/paper-2" in other.stderr
    third = pmform_cli("run", "--set", "simulation.duration=0.7", cwd=tmp_path)
    assert "writing runs/paper-4" in third.stderr              # paper-3 is the user's
    assert folders.read_marker(tmp_path / "runs" / "paper")["scenario"] == digest
    assert (tmp_path / "runs" / "paper-3" / "thesis.tex").read_text() == "months of work"
    durations = {name: pmform.Result.load(tmp_path / "runs" / name).scenario.data[
        "simulation"]["duration"] for name in ("paper", "paper-2", "paper-4")}
    assert durations == {"paper": 0.5, "paper-2": 0.6, "paper-4": 0.7}


@pytest.mark.parametrize("name", ["..toml", "...toml", ".hidden.toml", "a b;c.toml"])
def test_scenario_file_names_make_safe_default_folders(tmp_path, name):
    (tmp_path / name).write_bytes(Path(pmform.PAPER_SCENARIO).read_bytes())
    user_folder(tmp_path / "runs" / "earlier")
    before = snapshot(tmp_path)
    done = pmform_cli("run", name, *SHORT, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    after = snapshot(tmp_path)
    assert {k: v for k, v in after.items() if k in before} == before
    made = {k.split("/")[1] for k in after if k not in before}
    assert len(made) == 1 and not made.pop().startswith(".")


def test_sweep_out_refuses_a_file_and_a_user_folder_and_resumes_its_own(tmp_path):
    (tmp_path / "afile").write_text("notes")
    user_folder(tmp_path / "mine")
    before = snapshot(tmp_path)
    for target in ("afile", "mine", "."):
        done = pmform_cli("sweep", "--grid", "control.beta=2,3", "--set",
                          "simulation.duration=0.5", "--out", target, "--quiet", cwd=tmp_path)
        assert done.returncode == 2 and len(done.stderr.splitlines()) == 1, done.stderr
    assert snapshot(tmp_path) == before
    args = ("sweep", "--grid", "control.beta=2,3", "--set", "simulation.duration=0.5",
            "--out", "sw", "--workers", "1")
    assert pmform_cli(*args, "--quiet", cwd=tmp_path).returncode == 0
    again = pmform_cli(*args, cwd=tmp_path)
    assert again.returncode == 0 and "2 already complete" in again.stdout


def test_sweep_default_folder_steps_past_a_run_folder_of_the_same_name(tmp_path):
    assert pmform_cli("run", *SHORT, "--quiet", cwd=tmp_path).returncode == 0
    run_before = snapshot(tmp_path / "runs" / "paper")
    done = pmform_cli("sweep", "--grid", "control.beta=2,3", "--set",
                      "simulation.duration=0.5", "--workers", "1", "--quiet", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert snapshot(tmp_path / "runs" / "paper") == run_before
    assert folders.read_marker(tmp_path / "runs" / "paper-2")["kind"] == "sweep"


def test_render_refuses_a_user_frames_folder_and_a_user_video(tmp_path, monkeypatch,
                                                              short_result):
    monkeypatch.chdir(tmp_path)
    short_result.save("run")
    user_folder(tmp_path / "run" / "frames")
    before = snapshot(tmp_path)
    done = pmform_cli("render", "run", "--every", "25", "--workers", "1", cwd=tmp_path)
    assert done.returncode == 2 and "frames" in done.stderr and "did not write" in done.stderr
    assert snapshot(tmp_path) == before


def test_render_video_replaces_only_its_own_video(tmp_path, monkeypatch, short_result):
    pytest.importorskip("imageio")
    monkeypatch.chdir(tmp_path)
    short_result.save("run")
    args = ("render", "run", "--every", "25", "--workers", "1", "--video", "movie.gif")
    (tmp_path / "movie.gif").write_bytes(b"the user's own gif")
    refused = pmform_cli(*args, cwd=tmp_path)
    assert refused.returncode == 2 and "pmform did not write it" in refused.stderr
    assert (tmp_path / "movie.gif").read_bytes() == b"the user's own gif"
    assert not (tmp_path / "run" / "frames").exists()
    (tmp_path / "movie.gif").unlink()
    assert pmform_cli(*args, cwd=tmp_path).returncode == 0
    first = (tmp_path / "movie.gif").read_bytes()
    assert pmform_cli(*args, cwd=tmp_path).returncode == 0     # its own: replaced
    assert (tmp_path / "movie.gif").read_bytes() == first
    recorded = json.loads((tmp_path / "run" / folders.MARKER).read_text())["outputs"]
    assert list(recorded) == [str(tmp_path / "movie.gif")]


def test_reproduce_paper_refuses_a_user_folder(tmp_path):
    user_folder(tmp_path / "figures")
    before = snapshot(tmp_path)
    script = Path(__file__).resolve().parents[1] / "scripts" / "reproduce_paper.py"
    done = subprocess.run([sys.executable, str(script), "figures"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and "did not write" in done.stderr
    assert len(done.stderr.splitlines()) == 1
    assert snapshot(tmp_path) == before


def test_refusing_bad_input_loads_neither_the_physics_nor_the_kernels():
    """The CLI, the scenario and the output rules import no pymunk, Numba or Matplotlib, so
    a refused input answers at once (and pure maths stays pure)."""
    code = ("import sys, pmform, pmform.cli, pmform.scenario, pmform.potentials, pmform.result; "
            "print(sorted(m for m in ('pymunk', 'numba', 'matplotlib') if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60)
    assert done.stdout.strip() == "[]", done.stderr
    assert sorted(pmform.__all__) == sorted([*pmform._HOME, "testing"])
    assert all(getattr(pmform, name) is not None for name in pmform.__all__)
    assert callable(pmform.simulate) and callable(pmform.sweep)
