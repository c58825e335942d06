"""Run identity: ``Scenario.digest`` covers the data, pmform's version and a Python scenario's
code (its file and the modules it imports from its own folder), so that a sweep never resumes
the stale results of a changed script."""

import re
import sys
import textwrap

import pmform
import pmform.version
from pmform.cli import main
from pmform.scenario.model import local_modules

PAPER = pmform.load_scenario(pmform.PAPER_SCENARIO)

SCRIPTED = '''\
"""A short paper run whose gains change at a time given by a constant."""

import pmform
{imports}
from pmform.sim.events import Event, SetGains
from pmform.sim.script import Script

{constant}


def scenario():
    data = pmform.load_scenario(pmform.PAPER_SCENARIO).data
    data["simulation"]["duration"] = 1.0
    return pmform.Scenario.from_dict(
        data, script=Script(events=[Event(at=SWITCH_AT, do=SetGains(alpha=2.0))]))
'''


def write(path, text):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(textwrap.dedent(text))
    return path


def from_file(path):
    """The paper data with ``path`` as its source (the file is not run)."""
    return pmform.Scenario.from_dict(PAPER.data, source=str(path))


def test_the_digest_includes_the_version_of_pmform(monkeypatch):
    before = PAPER.digest()
    monkeypatch.setattr(pmform.version, "__version__", "999.0.0")
    assert PAPER.digest() != before
    monkeypatch.undo()
    assert PAPER.digest() == before


def code_folder(tmp_path):
    """A scenario file importing a module and a package beside it (the package importing a
    submodule relatively), a file it does not import, and code that must never run."""
    folder = tmp_path / "scen"
    files = {
        "main.py": """
            import math
            import helper
            from pkg import tools

            import pmform

            GAIN = 1.0

            def scenario():
                from late import LATE   # imported inside a function: counts too
                return {}
            """,
        "helper.py": "raise SystemExit('a digest must not run helper.py')\nSPEED = 2.0\n",
        "pkg/__init__.py": "from . import inner\n",
        "pkg/inner.py": "import helper\nimport main\nWIDTH = 3.0\n",   # a cycle back
        "pkg/tools.py": "STEP = 0.5\n",
        "late.py": "LATE = 1\n",
        "unused.py": "NOT_IMPORTED = 1\n",
        "other/helper.py": "ELSEWHERE = 1\n",
    }
    for name, text in files.items():
        write(folder / name, text)
    return folder


def test_local_modules_follow_the_imports_beside_the_file(tmp_path):
    folder = code_folder(tmp_path)
    names = [p.relative_to(folder).as_posix() for p in local_modules(folder / "main.py")]
    assert names == ["main.py", "helper.py", "late.py", "pkg/__init__.py", "pkg/inner.py",
                     "pkg/tools.py"]


def test_the_digest_of_a_python_scenario_follows_its_code_and_its_helpers(tmp_path,
                                                                          monkeypatch):
    folder = code_folder(tmp_path)
    main_py = folder / "main.py"
    digest = from_file(main_py).digest()
    assert digest != pmform.Scenario.from_dict(PAPER.data).digest()

    monkeypatch.chdir(folder)
    (folder / "sub").mkdir()
    for spelled in ("main.py", "./sub/../main.py", str(main_py)):
        assert from_file(spelled).digest() == digest

    changes = {"main.py": ("GAIN = 1.0", "GAIN = 1.5"), "helper.py": ("2.0", "2.5"),
               "pkg/inner.py": ("3.0", "3.5"), "pkg/tools.py": ("0.5", "0.25"),
               "late.py": ("= 1", "= 2")}
    for name, (old, new) in changes.items():
        path = folder / name
        original = path.read_text()
        path.write_text(original.replace(old, new))
        assert from_file(main_py).digest() != digest, name
        path.write_text(original)
        assert from_file(main_py).digest() == digest, name

    for name in ("unused.py", "other/helper.py"):  # not imported, or not beside the file
        (folder / name).write_text("CHANGED = 2\n")
    assert from_file(main_py).digest() == digest


def test_a_loaded_scenario_whose_helper_changed_has_a_new_digest(tmp_path, monkeypatch):
    """The same data and script summary; only a constant in the helper module differs."""
    scenario = write(tmp_path / "switching.py", SCRIPTED.format(
        imports="from rid_switch_time import SWITCH_AT", constant=""))
    helper = write(tmp_path / "rid_switch_time.py", "SWITCH_AT = 0.5\n")
    monkeypatch.syspath_prepend(str(tmp_path))

    def load():
        sys.modules.pop("rid_switch_time", None)  # import the helper afresh
        return pmform.load_scenario(scenario)

    first = load()
    assert first.script.events[0].at == 0.5
    digest = first.digest()                    # of the code on disk now
    helper.write_text("SWITCH_AT = 0.75\n")
    second = load()
    sys.modules.pop("rid_switch_time", None)
    assert second.script.events[0].at == 0.75
    assert second.data == first.data and second.to_toml() == first.to_toml()
    assert second.digest() != digest


def sweep_counts(args, capsys):
    """Run ``pmform sweep`` with ``args``; (runs run now, runs already complete)."""
    assert main(["sweep", *args]) == 0
    out = capsys.readouterr().out
    found = re.search(r"(\d+) run now, (\d+) already complete, 0 lost", out)
    assert found, out
    return int(found[1]), int(found[2])


def test_a_sweep_of_a_changed_script_runs_again(tmp_path, capsys):
    scenario = write(tmp_path / "switching.py", SCRIPTED.format(imports="",
                                                                constant="SWITCH_AT = 0.5"))
    out = tmp_path / "sweep"
    args = [str(scenario), "--grid", "control.beta=2,3", "--workers", "1", "--out", str(out)]
    assert sweep_counts(args, capsys) == (2, 0)
    assert sweep_counts(args, capsys) == (0, 2)          # unchanged: resumed, nothing to run

    scenario.write_text(scenario.read_text().replace("SWITCH_AT = 0.5", "SWITCH_AT = 0.75"))
    assert sweep_counts(args, capsys) == (2, 0)          # changed: no stale result reused
    assert len([p for p in (out / "runs").iterdir() if not p.name.startswith(".")]) == 4
    assert len((out / "results.csv").read_text().splitlines()) == 1 + 2


def test_a_python_scenario_imports_the_modules_beside_it(tmp_path, monkeypatch):
    """Loading puts the file's folder on sys.path, as ``python file.py`` would."""
    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "my_team_helpers.py").write_text("BETA = 2.75\n")
    (folder / "team.py").write_text(
        "import my_team_helpers\n\n\ndef scenario():\n"
        "    return {'control': {'beta': my_team_helpers.BETA}}\n")
    monkeypatch.setattr(sys, "path", list(sys.path))      # undone after the test
    monkeypatch.chdir(tmp_path)
    assert pmform.load_scenario(folder / "team.py").data["control"]["beta"] == 2.75
