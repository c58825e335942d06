"""The wheel: built from this source tree, installed into a fresh virtual environment and run
from a folder outside the checkout, so that what ships works without the source tree (the
scenario library, ``py.typed``, the ``pmform`` command).

How it is built. ``pip wheel --no-deps --no-build-isolation`` asks no package index at all,
but needs a setuptools that meets ``[build-system] requires`` (>= 68) and can build wheels by
itself (its own ``bdist_wheel`` from 70.1, or the ``wheel`` package beside it). Where this
environment has one, it is used. Otherwise (Python 3.11's bundled setuptools 65.5 without
``wheel``, as ``pip install -e ".[dev]"`` leaves it: ``invalid command 'bdist_wheel'``) pip
builds with build isolation, installing setuptools into a throw-away build environment from
the configured indexes (a local file index on the project's machines, so no network is
needed there); the test is skipped only when no index can provide it. The build runs in a
copy of the tree, so it writes no ``build/`` or ``*.egg-info`` into the checkout.

Why the installed copy is the one that runs. The venv is made with
``--system-site-packages``, so the heavy dependencies (NumPy, SciPy, Numba, pymunk,
Matplotlib) come from this machine; that also makes this checkout's editable install visible.
It cannot shadow the wheel: the venv's own site-packages comes before the system's on
``sys.path``, and setuptools' editable finder is appended to ``sys.meta_path`` after the
path-based finder, so it is only asked about names nothing on ``sys.path`` provides. Each
command runs from a temporary working folder, without ``PYTHONPATH`` or the user site, and
the test checks that ``pmform.__file__`` lies inside the venv.

Numba compiles the kernels afresh in the new install (its cache sits beside the package),
about 8 s of the roughly 25 s this module takes here.
"""

from __future__ import annotations

import importlib.metadata
import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LIBRARY = ROOT / "pmform" / "library"
TIMEOUT = 300
_NOT_SOURCE = shutil.ignore_patterns(".*", "__pycache__", "*.pyc", "*.egg-info", "build",
                                     "dist", "runs")


def library_names() -> list[str]:
    return sorted(p.name for p in LIBRARY.iterdir() if p.suffix in (".toml", ".py"))


def can_build_without_isolation() -> bool:
    """Whether this environment's setuptools meets the build requirement (>= 68) and builds
    wheels (its own ``bdist_wheel`` from 70.1, else the ``wheel`` package)."""
    try:
        found = importlib.metadata.version("setuptools")
    except importlib.metadata.PackageNotFoundError:
        return False
    version = tuple(int(n) for n in re.findall(r"\d+", found)[:2])
    return version >= (68, 0) and (version >= (70, 1)
                                   or importlib.util.find_spec("wheel") is not None)


def clean_env() -> dict[str, str]:
    """The environment of the commands: nothing that could put the checkout on the path or
    move Numba's cache out of the installed package."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "PYTHONHOME", "PYTHONSTARTUP", "PYTHONSAFEPATH",
                        "VIRTUAL_ENV", "NUMBA_CACHE_DIR", "NUMBA_DISABLE_JIT")}
    return {**env, "PYTHONNOUSERSITE": "1", "MPLBACKEND": "Agg"}


def run(args, cwd, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run([str(a) for a in args], cwd=cwd, env=clean_env(), text=True,
                          capture_output=True, timeout=TIMEOUT, stdin=subprocess.DEVNULL,
                          **kwargs)


def ok(done: subprocess.CompletedProcess) -> subprocess.CompletedProcess:
    assert done.returncode == 0, (f"{' '.join(done.args)} exited {done.returncode}\n"
                                  f"{done.stdout[-3000:]}\n{done.stderr[-3000:]}")
    return done


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """The wheel of this source tree, built from a copy of it."""
    tmp = tmp_path_factory.mktemp("wheel")
    source, dist = tmp / "src", tmp / "dist"
    shutil.copytree(ROOT, source, symlinks=True, ignore=_NOT_SOURCE)
    flags = ["--no-build-isolation"] if can_build_without_isolation() else []
    done = run([sys.executable, "-m", "pip", "wheel", source, "--no-deps", *flags,
                "-w", dist], cwd=tmp)
    if done.returncode and "No matching distribution found for setuptools" in (
            done.stdout + done.stderr):
        pytest.skip("no setuptools >= 68 here and no index to install one from for an "
                    "isolated build (install setuptools >= 70.1 to build without isolation)")
    ok(done)
    built = sorted(dist.glob("pmform-*.whl"))
    assert len(built) == 1, built
    return built[0]


@pytest.fixture(scope="module")
def venv(wheel, tmp_path_factory) -> Path:
    """A fresh venv (system site-packages visible) with the wheel installed."""
    where = tmp_path_factory.mktemp("venv") / "env"
    ok(run([sys.executable, "-m", "venv", "--system-site-packages", where], cwd=where.parent))
    ok(run([where / "bin" / "pip", "install", "--no-deps", "--force-reinstall",
            "--no-index", wheel], cwd=where.parent))
    return where


@pytest.fixture
def elsewhere(tmp_path) -> Path:
    """A working folder outside the checkout."""
    folder = tmp_path / "work"
    folder.mkdir()
    assert ROOT not in folder.resolve().parents
    return folder


def test_the_wheel_holds_the_library_py_typed_and_the_command(wheel):
    with zipfile.ZipFile(wheel) as archive:
        names = archive.namelist()
        entry_points = next(archive.read(n).decode() for n in names
                            if n.endswith(".dist-info/entry_points.txt"))
    assert sorted(n.rsplit("/", 1)[1] for n in names
                  if n.startswith("pmform/library/")) == library_names()
    assert "pmform/py.typed" in names
    assert not [n for n in names if "__pycache__" in n or n.endswith((".pyc", ".nbi", ".nbc"))]
    assert re.search(r"^pmform = pmform\.cli:main$", entry_points, re.M)


def test_the_venv_imports_its_own_copy_not_the_checkout(venv, elsewhere):
    probe = ("import json, pathlib, pmform, pmform.scenario as s; "
             "p = pathlib.Path(pmform.__file__).parent; "
             "print(json.dumps({'file': pmform.__file__, 'paper': str(s.PAPER_SCENARIO), "
             "'library': sorted(f.name for f in (p / 'library').iterdir() "
             "if f.suffix in ('.toml', '.py')), 'typed': (p / 'py.typed').is_file()}))")
    found = json.loads(ok(run([venv / "bin" / "python", "-c", probe], cwd=elsewhere)).stdout)
    package = Path(found["file"]).resolve().parent
    assert venv.resolve() in package.parents, f"pmform imported from {package}, not the venv"
    assert ROOT not in package.parents and package != ROOT / "pmform"
    assert Path(found["paper"]).resolve().parent == package / "library"
    assert found["library"] == library_names() and found["typed"]


def test_pmform_scenarios_lists_the_library(venv, elsewhere):
    done = ok(run([venv / "bin" / "pmform", "scenarios"], cwd=elsewhere))
    listed = [line.split()[0] for line in done.stdout.splitlines() if line.strip()]
    assert listed == library_names() and "paper.toml" in listed and len(listed) > 1


def test_pmform_run_writes_runs_paper(venv, elsewhere):
    ok(run([venv / "bin" / "pmform", "run", "--set", "simulation.duration=2", "--quiet"],
           cwd=elsewhere))
    out = elsewhere / "runs" / "paper"
    assert (out / "result.npz").is_file()
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["sim_time"] == pytest.approx(2.0)
    compiled = list((venv / "lib").glob("python*/site-packages/pmform/sim/__pycache__/*.nbi"))
    assert compiled, "Numba's cache is not beside the installed package"
