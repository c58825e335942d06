"""Bad input through the real command line: the exit code, one line on stderr, nothing written.

The contract every case below checks, running ``pmform`` in a subprocess:

1. the exit code is 2 for bad input (a wrong file, field, value, option or output target) and
   3 for an error raised by the user's own code in a Python scenario file (an exception at
   import or in ``scenario()``, a syntax error, ``sys.exit`` at import); a Python scenario that
   runs but returns the wrong thing is bad input, 2;
2. stderr is exactly one non-empty line, starting with ``pmform: `` and holding no traceback;
3. the line names what is wrong: the dotted path of the field (``agents.count``), the option
   (``--out``) or the file (``bad.toml``); the wording itself is free;
4. nothing on disk is created or changed: each case runs in a fresh folder of its own that
   it populates first, and the whole folder (relative paths, sizes and sha256 of the files,
   the directories, the targets of symbolic links) is compared before and after.

How the suite runs: a subprocess costs about a second, so one module-scoped fixture runs every
case up front, three at a time, and each parametrized test asserts on its stored outcome.
Each case's folder is ``<case>/cwd`` (the working folder) inside ``<case>/``, and the snapshot
covers ``<case>/``, so that ``--out ..`` is caught too. Every subprocess has a 60 s timeout
and a 4 GiB address-space limit, so that an unguarded huge allocation (``agents.count =
1000000000``) fails as a MemoryError instead of exhausting the machine. The command is
``python -c "...; from pmform.cli import main; sys.exit(main())"`` rather than ``python -m
pmform``, so that it can set that limit first.

``--out /`` and ``--out ~`` (the real home folder) could delete far more than a test folder
if ``pmform run`` replaced an existing folder, so they run only after the cases that give it
an existing folder of user files have shown that it refuses them; otherwise they fail
unrun. They run one after the other, and the listing of ``/`` or of the home folder must be
unchanged.

Scenario files named ``..toml`` and ``...toml`` have their own test: run without ``--out``
they may be refused (exit 2, as above) or run into a new, safely named folder under
``runs/``, leaving everything that was there before untouched.
"""

from __future__ import annotations

import hashlib
import os
import random
import shutil
import subprocess
import sys
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

import pmform

MEMORY_LIMIT = 4 << 30
PMFORM = [sys.executable, "-c",
          "import resource, sys; "
          f"resource.setrlimit(resource.RLIMIT_AS, ({MEMORY_LIMIT}, {MEMORY_LIMIT})); "
          "from pmform.cli import main; sys.exit(main())"]
TIMEOUT = 60
WORKERS = 3
HOME = os.path.expanduser("~")
IS_ROOT = os.geteuid() == 0
USER_FILE = "notes.txt"          # a file of the user's in the working folder of many cases
RUN = ("run", "--quiet", "--out", "out")          # + the scenario file
SHORT = ("--set", "simulation.duration=1")
SWEEP = ("sweep", "--quiet", "--workers", "1", *SHORT)


# ----------------------------------------------------------------------------- the cases

@dataclass(frozen=True)
class Case:
    """One bad input.

    ``args`` follow ``pmform`` (``{cwd}`` stands for the absolute working folder); ``files``
    are written into the working folder first (relative path: text or bytes), then ``setup``
    runs with the working folder and the folder of a real run (``run/`` of a short paper
    run). ``names``: strings the error line must contain; ``"a|b"`` accepts either.
    ``outside``: folders outside the case whose listing must not change. ``gated``: runs
    only once pmform has refused existing folders of user files (see the module docstring).
    """

    id: str
    args: tuple[str, ...]
    files: dict = field(default_factory=dict)
    code: int = 2
    names: tuple[str, ...] = ()
    setup: Callable[[Path, Path], None] | None = None
    outside: tuple[str, ...] = ()
    gated: bool = False
    skip: str | None = None


PAPER = {
    "simulation": {"dt": "0.01", "control_period": "0.05", "duration": "150.0", "seed": "0"},
    "agents": {"count": "4", "radius": "1.0", "mass": "1.0",
               "positions": "[[0.0, 8.0], [8.0, 0.0], [14.0, 4.0], [4.0, 14.0]]",
               "leader": "3"},
    "graph": {"kind": '"paper"'},
    "formation": {"shape": '"rectangle"', "size": "[12.0, 8.0]", "rotation": "-45.0"},
    "control": {"mode": '"paper"', "alpha": "1.0", "beta": "2.0", "detection_radius": "10.0",
                "cruise_speed": "2.0"},
    "potential": {"kind": '"gaussian"', "w_a": "0.05", "w2": "100.0", "sigma": "4.0",
                  "headings": "9", "step": "1.0"},
    "goal": {"x": "100.0", "y": "100.0", "tolerance": "1.0", "formation_tolerance": "0.5"},
}
OBSTACLE = {"x": "50.0", "y": "50.0", "radius": "5.0"}
WALL = {"a": "[-20.0, -20.0]", "b": "[-20.0, -10.0]"}        # out of everyone's way


def paper(changes: dict[str, str | None] | None = None, *, obstacles=(OBSTACLE,), walls=(),
          head: str = "", tail: str = "") -> str:
    """The paper scenario as TOML text with ``changes``: ``"section.key"`` (or
    ``"obstacles.0.key"``) to a raw TOML value, or to None to leave it out; ``"section"`` to
    None leaves the section out. ``head`` goes before the first table, ``tail`` at the end."""
    sections = {name: dict(keys) for name, keys in PAPER.items()}
    lists = {"obstacles": [dict(o) for o in obstacles], "walls": [dict(w) for w in walls]}
    for path, value in (changes or {}).items():
        section, _, key = path.partition(".")
        if section in lists:
            index, _, key = key.partition(".")
            table = lists[section][int(index)]
        elif not key:
            sections.pop(section)
            continue
        else:
            table = sections.setdefault(section, {})
        if value is None:
            table.pop(key)
        else:
            table[key] = value
    lines = [head] if head else []
    for name, keys in sections.items():
        lines += [f"[{name}]", *(f"{k} = {v}" for k, v in keys.items()), ""]
    for name, items in lists.items():
        for item in items:
            lines += [f"[[{name}]]", *(f"{k} = {v}" for k, v in item.items()), ""]
    return "\n".join([*lines, tail])


def toml(case_id: str, names: tuple[str, ...], text: str | bytes | None = None, *,
         command: str = "run", code: int = 2, **paper_args) -> Case:
    """A scenario file ``bad.toml`` (``text``, or :func:`paper` with ``paper_args``) given
    to ``pmform run`` (or ``check``); the line must name the file and ``names``."""
    args = (*RUN, "bad.toml") if command == "run" else (command, "bad.toml")
    content = paper(**paper_args) if text is None else text
    return Case(case_id, args, {"bad.toml": content}, code, ("bad.toml", *names))


def py(case_id: str, source: str, code: int, *names: str, command: str = "run") -> Case:
    """A Python scenario file ``bad.py``; the line must name the file and ``names``."""
    args = {"run": (*RUN, "bad.py"), "check": ("check", "bad.py"),
            "sweep": (*SWEEP, "--out", "sw", "bad.py")}[command]
    return Case(case_id, args, {"bad.py": source}, code, ("bad.py", *names))


def out(case_id: str, target: str, files: dict | None = None, setup=None, **kw) -> Case:
    """``pmform run --out TARGET`` (a short paper run) from a folder holding a user file."""
    return Case(case_id, ("run", "--quiet", *SHORT, "--out", target),
                {USER_FILE: "mine, not pmform's\n", **(files or {})}, 2, ("--out",),
                setup, **kw)


def render(case_id: str, names: tuple[str, ...], *options: str, setup=None,
           files: dict | None = None, folder: str = "run") -> Case:
    """``pmform render FOLDER --quiet`` on a copy of a real run that ``setup`` spoils."""
    return Case(case_id, ("render", folder, "--quiet", *options), files or {}, 2, names,
                setup)


def sweep(case_id: str, names: tuple[str, ...], *options: str, files: dict | None = None,
          args: tuple[str, ...] = SWEEP) -> Case:
    """``pmform sweep`` (one worker, short runs) with ``options``."""
    return Case(case_id, (*args, *options), files or {}, 2, names)


def nested(depth: int, open_: str = "[", close: str = "]") -> str:
    return open_ * depth + close * depth


def inline_tables(depth: int) -> str:
    return "{ a = " * depth + "1" + " }" * depth


# setups: (cwd, template run folder) -> None

def link(name: str, target: str | None = None):
    """A symbolic link ``name`` to ``target`` (default: the working folder itself)."""
    def make(cwd: Path, _run: Path) -> None:
        (cwd / name).symlink_to(target if target is not None else cwd)
    return make


def locked(cwd: Path, _run: Path) -> None:
    (cwd / "locked").mkdir()
    (cwd / "locked").chmod(0o500)


def copied_run(spoil: Callable[[Path], None] | None = None):
    """A copy of the real run as ``run/``, then ``spoil(run)``."""
    def make(cwd: Path, run: Path) -> None:
        shutil.copytree(run, cwd / "run", symlinks=True)
        if spoil is not None:
            spoil(cwd / "run")
    return make


def write(name: str, data: str | bytes):
    def spoil(run: Path) -> None:
        (run / name).write_bytes(data if isinstance(data, bytes) else data.encode())
    return spoil


def remove(name: str):
    return lambda run: (run / name).unlink()


def truncate(name: str):
    def spoil(run: Path) -> None:
        data = (run / name).read_bytes()
        (run / name).write_bytes(data[:len(data) // 2])
    return spoil


def arrays(drop: str | None = None, **replace):
    """Rewrite ``result.npz`` without the array ``drop`` and with arrays replaced."""
    def spoil(run: Path) -> None:
        with np.load(run / "result.npz") as npz:
            content = {k: npz[k] for k in npz.files if k != drop}
        content.update(replace)
        with open(run / "result.npz", "wb") as fh:    # np.savez would append .npz to a str
            np.savez(fh, **content)
    return spoil


def garbage(size: int, seed: int = 0) -> bytes:
    return random.Random(seed).randbytes(size)


PY_OK = 'def scenario():\n    return {"simulation": {"duration": 1.0}}\n'
SWEEP_FILE = 'scenario = "base.toml"\n'
BASE = {"base.toml": paper({"simulation.duration": "1.0"})}


def scenario_file_cases() -> list[Case]:
    cases = [
        Case("file-missing", (*RUN, "missing.toml"), {}, 2, ("missing.toml",)),
        Case("file-yaml-suffix", (*RUN, "bad.yaml"), {"bad.yaml": paper()}, 2, ("bad.yaml",)),
        Case("file-txt-suffix", (*RUN, "bad.txt"), {"bad.txt": paper()}, 2, ("bad.txt",)),
        Case("file-no-suffix", (*RUN, "badscenario"), {"badscenario": paper()}, 2,
             ("badscenario",)),
        Case("file-is-a-folder", (*RUN, "folder.toml"), {"folder.toml/keep.txt": "x"}, 2,
             ("folder.toml",)),
        toml("file-invalid-toml", (), "[agents\ncount = 4\n"),
        toml("file-duplicate-key", (), "[control]\nbeta = 1.0\nbeta = 2.0\n"),
        toml("file-binary-garbage", (), garbage(2048)),
        toml("file-not-utf8", (), b"[control]\nbeta = 2.0  # caf\xe9 \xff\xfe\n"),
        toml("file-deeply-nested-arrays", (), "[goal]\nx = " + nested(2000) + "\n"),
        toml("file-deeply-nested-inline-tables", (),
             "[control]\nbeta = " + inline_tables(2000) + "\n"),
        toml("file-nested-headers-300", (), "[" + ".".join(["a"] * 300) + "]\nx = 1\n"),
        toml("file-nested-headers-3000", (), "[" + ".".join(["a"] * 3000) + "]\nx = 1\n"),
        toml("file-unknown-section", ("sensors",), tail="[sensors]\nrange = 3.0\n"),
        toml("file-unknown-key", ("goal.z",), changes={"goal.z": "3.0"}),
        toml("file-top-level-scalar", ("speed",), head="speed = 3.0\n"),
        toml("file-misspelled-key", ("control.detection_raduis", "detection_radius"),
             changes={"control.detection_radius": None, "control.detection_raduis": "5.0"}),
    ]
    return cases


WRONG_TYPES = {"string": '"3"', "bool": "true", "list": "[3.0]", "table": "{ value = 3 }"}
TYPED_KEYS = ("simulation.duration", "agents.count", "graph.k", "formation.rotation",
              "control.alpha", "potential.sigma", "goal.x", "obstacles.0.radius",
              "walls.0.radius")


def wrong_type_cases() -> list[Case]:
    kinds = {key: ("string", "bool") for key in TYPED_KEYS}
    kinds.update({"control.alpha": tuple(WRONG_TYPES), "goal.x": tuple(WRONG_TYPES)})
    cases = [toml(f"type-{key.replace('.', '-').replace('-0-', '-')}-{kind}", (key,),
                  changes={key: WRONG_TYPES[kind]}, walls=(WALL,))
             for key, chosen in kinds.items() for kind in chosen]
    cases += [toml(f"type-{section}-list-for-table", (section,), head=f"{section} = [1, 2]\n",
                   changes={section: None}) for section in PAPER]
    cases += [
        toml("type-obstacles-table-for-list", ("obstacles",), obstacles=(),
             head="obstacles = { x = 50.0, y = 50.0, radius = 5.0 }\n"),
        toml("type-walls-table-for-list", ("walls",),
             head='walls = { a = [0.0, 0.0], b = [1.0, 0.0] }\n'),
        toml("type-obstacles-list-of-numbers", ("obstacles",), obstacles=(),
             head="obstacles = [1, 2]\n"),
        toml("type-positions-table-for-list", ("agents.positions",),
             changes={"agents.positions": "{ x = 1.0 }"}),
        toml("type-positions-string-entry", ("agents.positions",),
             changes={"agents.positions": '[[0.0, "8"], [8.0, 0.0], [14.0, 4.0], [4.0, 14.0]]'}),
        toml("type-formation-shape-list", ("formation.shape",),
             changes={"formation.shape": '["rectangle"]'}),
        toml("type-simulation-batch-number", ("simulation.batch",),
             changes={"simulation.batch": "1"}),
        toml("type-agents-count-float", ("agents.count",), changes={"agents.count": "4.0"}),
        toml("type-wall-end-three-numbers", ("walls.0.a",),
             walls=({"a": "[1.0, 2.0, 3.0]", "b": "[-20.0, -10.0]"},)),
    ]
    return cases


def value_cases() -> list[Case]:
    no_positions = {"agents.positions": None}
    pos = "[[0.0, 8.0], [8.0, 0.0], [14.0, 4.0], [4.0, 14.0]]"
    return [
        # not a number, or infinite
        toml("nan-positions", ("agents.positions",),
             changes={"agents.positions": pos.replace("[0.0, 8.0]", "[nan, 8.0]")}),
        toml("inf-velocities", ("agents.velocities",),
             changes={"agents.velocities": "[[inf, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]]"}),
        toml("inf-control-alpha", ("control.alpha",), changes={"control.alpha": "inf"}),
        toml("inf-control-beta-negative", ("control.beta",), changes={"control.beta": "-inf"}),
        toml("inf-control-detection-radius", ("control.detection_radius",),
             changes={"control.detection_radius": "inf"}),
        toml("inf-control-obstacle-gain", ("control.obstacle_gain",),
             changes={"control.obstacle_gain": "inf"}),
        toml("inf-simulation-friction", ("simulation.friction",),
             changes={"simulation.friction": "inf"}),
        toml("inf-potential-w2", ("potential.w2",), changes={"potential.w2": "inf"}),
        toml("nan-goal-x", ("goal.x",), changes={"goal.x": "nan"}),
        toml("nan-obstacle-x", ("obstacles.0.x",), changes={"obstacles.0.x": "nan"}),
        toml("nan-accel-limit", ("control.accel_limit",), changes={"control.accel_limit": "nan"}),
        # absurd but finite
        toml("huge-duration", ("simulation.duration",),
             changes={"simulation.duration": "1e308"}),
        toml("huge-mass", ("agents.mass",), changes={"agents.mass": "1e308"}),
        toml("huge-spacing", ("formation.spacing",),
             changes={"formation.size": None, "formation.spacing": "1e308"}),
        toml("huge-box", ("agents.box",),
             changes={**no_positions, "agents.box": "[0.0, 0.0, 1e308, 1e308]"}),
        toml("huge-box-both-ways", ("agents.box",),
             changes={**no_positions, "agents.box": "[-1e308, -1e308, 1e308, 1e308]"}),
        toml("huge-position", ("agents.positions",),
             changes={"agents.positions": pos.replace("[0.0, 8.0]", "[1e308, 8.0]")}),
        toml("huge-goal-x", ("goal.x",), changes={"goal.x": "1e308"}),
        toml("huge-alpha", ("control.alpha",), changes={"control.alpha": "1e308"}),
        toml("huge-obstacle-radius", ("obstacles.0.radius|agents.positions",),
             changes={"obstacles.0.radius": "1e308"}),
        toml("tiny-dt", ("simulation.dt|simulation.control_period",),
             changes={"simulation.dt": "1e-320"}),
        toml("count-billion", ("agents.count|agents.positions",),
             changes={"agents.count": "1000000000"}),
        toml("count-billion-in-box", ("agents.count",),
             changes={**no_positions, "agents.count": "1000000000"}),
        toml("count-2-pow-70", ("agents.count",), changes={"agents.count": str(2 ** 70)}),
        toml("count-2-pow-31-four-positions", ("agents.count|agents.positions",),
             changes={"agents.count": str(2 ** 31)}),
        toml("headings-billion", ("potential.headings",),
             changes={"potential.headings": "1000000000"}),
        # zero or negative
        toml("zero-dt", ("simulation.dt",), changes={"simulation.dt": "0.0"}),
        toml("negative-duration", ("simulation.duration",),
             changes={"simulation.duration": "-5.0"}),
        toml("negative-seed", ("simulation.seed",), changes={"simulation.seed": "-1"}),
        toml("zero-record-every", ("simulation.record_every",),
             changes={"simulation.record_every": "0"}),
        toml("elasticity-above-one", ("simulation.elasticity",),
             changes={"simulation.elasticity": "1.5"}),
        toml("zero-count", ("agents.count",), changes={"agents.count": "0"}),
        toml("negative-radius", ("agents.radius",), changes={"agents.radius": "-1.0"}),
        toml("zero-mass", ("agents.mass",), changes={"agents.mass": "0.0"}),
        toml("zero-radius-in-list", ("agents.radius",),
             changes={"agents.radius": "[1.0, 0.0, 1.0, 1.0]"}),
        toml("zero-formation-size", ("formation.size",),
             changes={"formation.size": "[0.0, 8.0]"}),
        toml("negative-alpha", ("control.alpha",), changes={"control.alpha": "-1.0"}),
        toml("zero-cruise-speed", ("control.cruise_speed",),
             changes={"control.cruise_speed": "0.0"}),
        toml("zero-sigma", ("potential.sigma",), changes={"potential.sigma": "0.0"}),
        toml("one-heading", ("potential.headings",), changes={"potential.headings": "1"}),
        toml("zero-goal-tolerance", ("goal.tolerance",), changes={"goal.tolerance": "0.0"}),
        toml("negative-obstacle-radius", ("obstacles.0.radius",),
             changes={"obstacles.0.radius": "-5.0"}),
        toml("zero-wall-radius", ("walls.0.radius",), walls=({**WALL, "radius": "0.0"},)),
        # fields that disagree
        toml("radius-list-wrong-length", ("agents.radius",),
             changes={"agents.radius": "[1.0, 1.0]"}),
        toml("mass-list-wrong-length", ("agents.mass",),
             changes={"agents.mass": "[1.0, 2.0, 3.0, 4.0, 5.0]"}),
        toml("positions-wrong-count", ("agents.positions",),
             changes={"agents.positions": "[[0.0, 8.0], [8.0, 0.0], [14.0, 4.0]]"}),
        toml("velocities-wrong-count", ("agents.velocities",),
             changes={"agents.velocities": "[[0.0, 0.0], [0.0, 0.0]]"}),
        toml("leader-out-of-range", ("agents.leader",), changes={"agents.leader": "4"}),
        toml("leader-negative", ("agents.leader",), changes={"agents.leader": "-1"}),
        toml("leader-word", ("agents.leader",), changes={"agents.leader": '"first"'}),
        toml("adjacency-wrong-shape", ("graph.adjacency",),
             changes={"graph.kind": '"adjacency"',
                      "graph.adjacency": "[[0, 1, 1], [1, 0, 1], [1, 1, 0]]"}),
        toml("adjacency-ragged", ("graph.adjacency",),
             changes={"graph.kind": '"adjacency"',
                      "graph.adjacency": "[[0, 1, 1, 1], [1, 0], [1, 1, 0, 1], [0, 0, 0, 0]]"}),
        toml("adjacency-negative-weight", ("graph.adjacency",),
             changes={"graph.kind": '"adjacency"', "graph.adjacency":
                      "[[0, -1, 1, 1], [1, 0, 1, 1], [1, 1, 0, 1], [0, 0, 0, 0]]"}),
        toml("edges-index-out-of-range", ("graph.edges",),
             changes={"graph.kind": '"edges"', "graph.edges": "[[0, 3], [1, 7]]"}),
        toml("edges-negative-index", ("graph.edges",),
             changes={"graph.kind": '"edges"', "graph.edges": "[[0, 3], [-1, 0]]"}),
        toml("edges-fractional-index", ("graph.edges",),
             changes={"graph.kind": '"edges"', "graph.edges": "[[0, 3], [1, 1.5]]"}),
        toml("star-center-out-of-range", ("graph.center",),
             changes={"graph.kind": '"star"', "graph.center": "9"}),
        toml("offsets-wrong-count", ("formation.offsets",),
             changes={"formation.shape": '"offsets"', "formation.size": None,
                      "formation.offsets": "[[0.0, 0.0], [4.0, 0.0], [0.0, 4.0]]"}),
        toml("offsets-shape-without-offsets", ("formation.offsets",),
             changes={"formation.shape": '"offsets"', "formation.size": None}),
        toml("control-period-not-multiple", ("simulation.control_period",),
             changes={"simulation.control_period": "0.055"}),
        toml("control-period-below-dt", ("simulation.control_period",),
             changes={"simulation.control_period": "0.005"}),
        toml("max-speed-below-cruise", ("control.max_speed",),
             changes={"control.max_speed": "1.0"}),
        toml("obstacle-missing-radius", ("obstacles.0.radius",),
             obstacles=({"x": "50.0", "y": "50.0"},)),
        toml("obstacle-velocity-and-path", ("obstacles.0",),
             obstacles=({**OBSTACLE, "velocity": "[0.0, 1.0]",
                         "path": "[[10.0, 50.0, 60.0]]"},)),
        toml("obstacle-path-times-decreasing", ("obstacles.0.path",),
             obstacles=({**OBSTACLE, "path": "[[10.0, 50.0, 60.0], [5.0, 50.0, 70.0]]"},)),
        toml("wall-zero-length", ("walls.0",), walls=({"a": "[30.0, 0.0]", "b": "[30.0, 0.0]"},)),
        toml("start-inside-obstacle", ("agents.positions",),
             changes={"agents.positions": pos.replace("[0.0, 8.0]", "[50.0, 50.0]")}),
        toml("start-inside-wall", ("agents.positions",),
             walls=({"a": "[-5.0, 8.0]", "b": "[5.0, 8.0]"},)),
        toml("agents-overlap", ("agents.positions",),
             changes={"agents.positions": pos.replace("[8.0, 0.0]", "[0.5, 8.0]")}),
        toml("goal-inside-obstacle", ("goal|obstacles.1",),
             obstacles=(OBSTACLE, {"x": "100.0", "y": "100.0", "radius": "5.0"})),
        toml("box-too-small", ("agents.box",),
             changes={**no_positions, "agents.box": "[0.0, 0.0, 2.0, 2.0]"}),
    ]


def override_cases() -> list[Case]:
    def set_(case_id, override, names, *more):
        return Case(case_id, ("run", "--quiet", "--out", "out", "--set", override, *more),
                    {}, 2, names)

    return [
        set_("set-unknown-key", "control.gain=3", ("control.gain",)),
        set_("set-no-equals", "noequals", ("noequals",)),
        set_("set-no-key", "=3", ("--set",)),
        set_("set-index-out-of-range", "obstacles.5.radius=1", ("obstacles.5.radius",)),
        set_("set-index-not-a-number", "obstacles.first.radius=1", ("obstacles.first.radius",)),
        set_("set-wrong-type", "control.beta=fast", ("control.beta",)),
        set_("set-list-for-number", "control.beta=[1, 2]", ("control.beta",)),
        set_("set-inf", "control.beta=inf", ("control.beta",)),
        set_("set-nan", "goal.x=nan", ("goal.x",)),
        set_("set-deeply-nested", "control.beta=" + nested(2000), ("control.beta",)),
        set_("set-into-a-number", "agents.count.x=1", ("agents.count.x",)),
        set_("set-section-to-number", "agents=3", ("agents",)),
        set_("set-second-bad-override", "control.beta=3", ("simulation.dt",),
             "--set", "simulation.dt=-1"),
        Case("set-frames-every-zero", ("run", "--quiet", *SHORT, "--out", "out",
                                       "--frames-every", "0"), {}, 2, ("--frames-every",)),
        Case("set-frames-every-word", ("run", "--quiet", *SHORT, "--out", "out",
                                       "--frames-every", "often"), {}, 2, ("--frames-every",)),
        Case("max-contacts-negative", ("run", "--quiet", *SHORT, "--out", "out",
                                       "--max-contacts", "-1"), {}, 2, ("--max-contacts",)),
        Case("max-contacts-word", ("run", "--quiet", *SHORT, "--out", "out",
                                   "--max-contacts", "none"), {}, 2, ("--max-contacts",)),
        Case("run-unknown-option", ("run", "--quiet", "--bogus"), {}, 2, ("--bogus",)),
        Case("check-set-unknown-key", ("check", "--set", "control.gain=1"), {}, 2,
             ("control.gain",)),
    ]


def python_cases() -> list[Case]:
    return [
        py("py-raises-at-import", 'raise RuntimeError("boom")\n' + PY_OK, 3, "RuntimeError"),
        py("py-raises-in-scenario", "def scenario():\n    return 1 / 0\n", 3,
           "ZeroDivisionError"),
        py("py-raises-valueerror-in-scenario",
           'def scenario():\n    raise ValueError("not today")\n', 3, "ValueError"),
        py("py-syntax-error", "def scenario(:\n    return {}\n", 3, "SyntaxError"),
        py("py-imports-missing-module", "import pmform_no_such_module\n" + PY_OK, 3,
           "ModuleNotFoundError"),
        py("py-sys-exit-0-at-import", "import sys\nsys.exit(0)\n" + PY_OK, 3),
        py("py-sys-exit-0-in-scenario", "import sys\n\n\ndef scenario():\n    sys.exit(0)\n", 3),
        py("py-no-scenario-function", "SCENARIO = {}\n", 2, "scenario"),
        py("py-scenario-not-callable", "scenario = 42\n", 2, "scenario"),
        py("py-returns-42", "def scenario():\n    return 42\n", 2, "scenario"),
        py("py-returns-none", "def scenario():\n    pass\n", 2, "scenario"),
        py("py-returns-list", "def scenario():\n    return [1, 2]\n", 2, "scenario"),
        py("py-returns-none-value", 'def scenario():\n    return {"control": {"beta": None}}\n',
           2, "control.beta"),
        py("py-returns-bad-key", 'def scenario():\n    return {"control": {"gain": 1.0}}\n',
           2, "control.gain"),
        py("py-returns-nan", 'def scenario():\n    return {"control": {"alpha": float("nan")}}\n',
           2, "control.alpha"),
        py("py-from-dict-error", "import pmform\n\n\ndef scenario():\n"
           '    return pmform.Scenario.from_dict({"agents": {"count": 0}})\n', 2,
           "agents.count"),
        py("py-check-raises", "def scenario():\n    return 1 / 0\n", 3, "ZeroDivisionError",
           command="check"),
        py("py-sweep-raises", 'raise RuntimeError("boom")\n' + PY_OK, 3, "RuntimeError",
           command="sweep"),
        py("py-hook-raises-during-the-run", HOOK_RAISES, 3, "RuntimeError", "line 6",
           "during the run"),
    ]


HOOK_RAISES = """import pmform


def boom(view):
    if view.t > 0.2:
        raise RuntimeError("my hook broke")


def scenario():
    sc = pmform.load_scenario(pmform.PAPER_SCENARIO)
    return sc.with_overrides({"simulation.duration": 1.0}).with_script(pmform.Script(hooks=[boom]))
"""
"""A scenario whose own hook raises half-way through the run: exit 3, its file and line."""


def out_cases() -> list[Case]:
    return [
        out("out-existing-folder", "mine", {"mine/keep.txt": "keep me\n"}),
        out("out-dot", "."),
        out("out-dot-dot", ".."),
        out("out-dot-slash", "./"),
        out("out-sub-dot-dot", "sub/..", {"sub/keep.txt": "keep me\n"}),
        out("out-empty", ""),
        out("out-abs-cwd", "{cwd}"),
        out("out-symlink-to-cwd", "here", setup=link("here")),
        out("out-symlink-to-user-folder", "link", {"mine/keep.txt": "keep me\n"},
            setup=link("link", "mine")),
        out("out-regular-file", "file.txt", {"file.txt": "a file\n"}),
        out("out-under-regular-file", "file.txt/out", {"file.txt": "a file\n"}),
        out("out-unwritable-folder", "locked/out", setup=locked,
            skip="as root, chmod does not stop writes (out-under-proc covers it)"
            if IS_ROOT else None),
        out("out-under-proc", "/proc/pmform-test-out"),
        out("out-home", HOME, outside=(HOME,), gated=True),
        out("out-root", "/", outside=("/",), gated=True),
        sweep("sweep-out-existing-file", ("--out",), "--out", "file.txt",
              files={"file.txt": "a file\n"}),
        sweep("sweep-out-user-folder", ("--out",), "--out", "mine",
              files={"mine/keep.txt": "keep me\n", "mine/more.txt": "and me\n"}),
        sweep("sweep-out-dot", ("--out",), "--out", ".", files={USER_FILE: "mine\n"}),
    ]


GATE = ("out-existing-folder", "out-dot", "out-abs-cwd")
"""Cases whose passing shows that pmform refuses existing folders of user files."""


def sweep_cases() -> list[Case]:
    def sweep_file(case_id, names, text, *options):
        return sweep(case_id, names, "--out", "sw", "sweep.toml", *options,
                     files={"sweep.toml": text, **BASE})

    return [
        sweep("sweep-grid-deeply-nested", ("control.beta",), "--out", "sw",
              "--grid", "control.beta=" + nested(500)),
        sweep("sweep-grid-no-equals", ("control.beta",), "--out", "sw", "--grid", "control.beta"),
        sweep("sweep-grid-no-values", ("control.beta",), "--out", "sw", "--grid", "control.beta="),
        sweep("sweep-grid-no-key", ("--grid|command line",), "--out", "sw", "--grid", "=1,2"),
        sweep("sweep-grid-unknown-key", ("control.gain",), "--out", "sw",
              "--grid", "control.gain=1,2"),
        sweep("sweep-grid-bad-value", ("control.beta",), "--out", "sw",
              "--grid", "control.beta=1,fast"),
        sweep("sweep-workers-zero", ("--workers",), "--workers", "0", "--out", "sw"),
        sweep("sweep-workers-negative", ("--workers",), "--workers", "-2", "--out", "sw"),
        sweep("sweep-zip-lengths-differ", ("zip",), "--out", "sw", "--zip", "control.alpha=1,2",
              "--zip", "control.beta=1,2,3"),
        sweep("sweep-random-reversed", ("control.beta",), "--out", "sw",
              "--random", "control.beta=2,1", "--samples", "3"),
        sweep("sweep-random-without-samples", ("samples",), "--out", "sw",
              "--random", "control.beta=1,2"),
        sweep("sweep-seeds-zero", ("seeds",), "--out", "sw", "--seeds", "0"),
        sweep("sweep-missing-base", ("missing.toml",), "--out", "sw", "missing.toml"),
        sweep_file("sweep-file-unknown-key", ("sweep.toml", "workers"),
                   SWEEP_FILE + "workers = 2\n"),
        sweep_file("sweep-file-missing-scenario", ("nowhere.toml",),
                   'scenario = "nowhere.toml"\n'),
        sweep_file("sweep-file-empty-grid", ("sweep.toml", "control.beta"),
                   SWEEP_FILE + '[grid]\n"control.beta" = []\n'),
        sweep_file("sweep-file-out-number", ("sweep.toml", "out"), SWEEP_FILE + "out = 5\n"),
        sweep_file("sweep-file-grid-not-table", ("sweep.toml", "grid"), SWEEP_FILE + "grid = 3\n"),
        sweep_file("sweep-file-invalid-toml", ("sweep.toml",), SWEEP_FILE + "[grid\n"),
    ]


def render_cases() -> list[Case]:
    return [
        render("render-missing-folder", ("nowhere",), folder="nowhere"),
        render("render-empty-folder", ("empty",), folder="empty",
               setup=lambda cwd, _run: (cwd / "empty").mkdir()),
        render("render-a-file", ("file.txt",), folder="file.txt", files={"file.txt": "x\n"}),
        render("render-without-result-npz", ("result.npz",),
               setup=copied_run(remove("result.npz"))),
        render("render-corrupt-result-npz", ("result.npz",),
               setup=copied_run(write("result.npz", garbage(4096, seed=1)))),
        render("render-truncated-result-npz", ("result.npz",),
               setup=copied_run(truncate("result.npz"))),
        render("render-result-npz-missing-array", ("positions",),
               setup=copied_run(arrays(drop="positions"))),
        render("render-result-npz-wrong-shape", ("positions",),
               setup=copied_run(arrays(positions=np.zeros(3)))),
        render("render-result-npz-pickled-array", ("result.npz|positions",),
               setup=copied_run(arrays(positions=np.array([{"a": 1}], dtype=object)))),
        render("render-corrupt-metrics-json", ("metrics.json",),
               setup=copied_run(write("metrics.json", "{not json"))),
        render("render-metrics-json-a-list", ("metrics.json",),
               setup=copied_run(write("metrics.json", "[1, 2]\n"))),
        render("render-corrupt-contacts-csv", ("contacts.csv",),
               setup=copied_run(write("contacts.csv", "kind,a,b\nagent-obstacle,zero\n"))),
        render("render-corrupt-scenario-toml", ("scenario.toml",),
               setup=copied_run(write("scenario.toml", "[agents\ncount = 4\n"))),
        render("render-bad-scenario-toml-value", ("agents.count",),
               setup=copied_run(write("scenario.toml", "[agents]\ncount = 0\n"))),
        render("render-video-avi", ("out.avi",), "--video", "out.avi", setup=copied_run()),
        render("render-every-zero", ("--every",), "--every", "0", setup=copied_run()),
        render("render-every-negative", ("--every",), "--every", "-3", setup=copied_run()),
        render("render-workers-zero", ("--workers",), "--workers", "0", setup=copied_run()),
        render("render-fps-zero", ("--fps",), "--fps", "0", "--video", "out.gif",
               setup=copied_run()),
        render("render-fps-nan", ("--fps",), "--fps", "nan", "--video", "out.gif",
               setup=copied_run()),
    ]


def command_cases() -> list[Case]:
    return [
        toml("check-bad-value", ("agents.radius",), command="check",
             changes={"agents.radius": "-1.0"}),
        Case("check-missing-file", ("check", "missing.toml"), {}, 2, ("missing.toml",)),
        toml("check-invalid-toml", (), "[agents\n", command="check"),
        Case("unknown-subcommand", ("fly",), {}, 2, ("fly",)),
        Case("no-subcommand", (), {}, 2, ("command",)),
        Case("keys-extra-argument", ("keys", "extra"), {}, 2, ("extra",)),
        Case("scenarios-missing-folder", ("scenarios", "nowhere"), {}, 2, ("nowhere",)),
        Case("scenarios-a-file", ("scenarios", "file.txt"), {"file.txt": "x\n"}, 2,
             ("file.txt",)),
    ]


def unicycle_cases() -> list[Case]:
    robots = {"agents.model": '"unicycle"'}
    return [
        toml("model-unknown", ("agents.model",), changes={"agents.model": '"tricycle"'}),
        toml("headings-without-unicycle", ("agents.headings",),
             changes={"agents.headings": "[0.0, 0.0, 0.0, 0.0]"}),
        toml("headings-wrong-length", ("agents.headings",),
             changes={**robots, "agents.headings": "[0.0, 1.0]"}),
        toml("headings-not-numbers", ("agents.headings",),
             changes={**robots, "agents.headings": '["north", 0.0, 0.0, 0.0]'}),
        toml("unicycle-with-velocities", ("agents.velocities",),
             changes={**robots, "agents.velocities": "[[1.0, 0.0], [0.0, 0.0], [0.0, 0.0], "
                                                     "[0.0, 0.0]]"}),
        toml("unicycle-per-body-io", ("simulation.batch",),
             changes={**robots, "simulation.batch": "false"}),
        toml("lookahead-zero", ("agents.lookahead",), changes={"agents.lookahead": "0.0"}),
        toml("wheelbase-negative", ("agents.wheelbase",), changes={"agents.wheelbase": "-1.6"}),
        toml("max-wheel-speed-nan", ("agents.max_wheel_speed",),
             changes={"agents.max_wheel_speed": "nan"}),
    ]


CASES = [*scenario_file_cases(), *wrong_type_cases(), *value_cases(), *override_cases(),
         *unicycle_cases(), *python_cases(), *out_cases(), *sweep_cases(), *render_cases(),
         *command_cases()]

DOT_CASES = [
    Case(f"dot-named-scenario-{name.replace('.', 'dot-')}", ("run", name, "--quiet", *SHORT),
         {name: paper(), USER_FILE: "mine\n", "runs/keep.txt": "an earlier file\n",
          "runs/earlier/notes.txt": "an earlier run of mine\n"})
    for name in ("..toml", "...toml")
]

_ids = [case.id for case in CASES + DOT_CASES]
assert len(_ids) == len(set(_ids)), "case ids must be unique"
assert set(GATE) <= set(_ids)


# ----------------------------------------------------------------------------- running

Snapshot = dict[str, tuple]


def snapshot(root: Path) -> Snapshot:
    """Every entry under ``root`` by relative path: ``("dir",)``, ``("link", target)`` or
    ``("file", size, sha256)``."""
    entries: Snapshot = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            path = os.path.join(dirpath, name)
            rel = os.path.relpath(path, root)
            if os.path.islink(path):
                entries[rel] = ("link", os.readlink(path))
            elif os.path.isdir(path):
                entries[rel] = ("dir",)
            else:
                with open(path, "rb") as fh:
                    digest = hashlib.file_digest(fh, "sha256").hexdigest()
                entries[rel] = ("file", os.path.getsize(path), digest)
    return entries


def listing(folder: str) -> list[str]:
    return sorted(os.listdir(folder))


def changes(before: Snapshot, after: Snapshot) -> str:
    """What differs, shortly ("" when nothing does)."""
    parts = []
    for label, paths in (("created", sorted(after.keys() - before.keys())),
                         ("removed", sorted(before.keys() - after.keys())),
                         ("changed", sorted(k for k in before.keys() & after.keys()
                                            if before[k] != after[k]))):
        if paths:
            more = f" (+{len(paths) - 3} more)" if len(paths) > 3 else ""
            parts.append(f"{label} {', '.join(paths[:3])}{more}")
    return "; ".join(parts)


@dataclass
class Outcome:
    """What one case did: exit code, output, and the snapshots around it. ``problem`` is
    set when the case did not run to an exit code (setup failed, timed out, not run)."""

    code: int | None = None
    stdout: str = ""
    stderr: str = ""
    before: Snapshot = field(default_factory=dict, repr=False)
    after: Snapshot = field(default_factory=dict, repr=False)
    outside: list[str] = field(default_factory=list)
    problem: str | None = None


def execute(case: Case, base: Path) -> Outcome:
    cwd = base / "cwd"
    args = [a.replace("{cwd}", str(cwd)) for a in case.args]
    before = snapshot(base)
    seen = {folder: listing(folder) for folder in case.outside}
    outcome = Outcome(before=before)
    try:
        done = subprocess.run([*PMFORM, *args], cwd=cwd, capture_output=True,
                              stdin=subprocess.DEVNULL, timeout=TIMEOUT, encoding="utf-8",
                              errors="replace")
        outcome.code, outcome.stdout, outcome.stderr = done.returncode, done.stdout, done.stderr
    except subprocess.TimeoutExpired as exc:
        partial = exc.stderr or ""
        outcome.stderr = (partial.decode(errors="replace") if isinstance(partial, bytes)
                          else partial)
        outcome.problem = f"timed out after {TIMEOUT} s"
    outcome.after = snapshot(base)
    outcome.outside = [f"listing of {folder} changed" for folder, names in seen.items()
                       if listing(folder) != names]
    return outcome


def passed_cleanly(outcome: Outcome) -> bool:
    return (outcome.problem is None and outcome.code not in (None, 0)
            and outcome.before == outcome.after)


def template_run(folder: Path) -> Path:
    """A real short run, ``folder/run``, the starting point of the render cases."""
    done = subprocess.run([*PMFORM, "run", "--quiet", "--out", "run", *SHORT], cwd=folder,
                          capture_output=True, text=True, timeout=TIMEOUT)
    if done.returncode != 0:
        raise RuntimeError(f"the template run failed ({done.returncode}): "
                           f"{done.stderr.strip()[-300:]}")
    return folder / "run"


def prepare(case: Case, base: Path, template: Path | None) -> None:
    cwd = base / "cwd"
    cwd.mkdir()
    for name, content in case.files.items():
        path = cwd / name
        path.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content, encoding="utf-8")
    if case.setup is not None:
        if template is None:
            raise RuntimeError("no template run to copy")
        case.setup(cwd, template)


@pytest.fixture(scope="module")
def outcomes(tmp_path_factory) -> dict[str, Outcome]:
    """Run every case, three at a time; the outcomes by case id."""
    try:
        template, template_problem = template_run(tmp_path_factory.mktemp("template")), None
    except (RuntimeError, subprocess.TimeoutExpired) as exc:
        template, template_problem = None, str(exc)
    results: dict[str, Outcome] = {}
    ready: list[tuple[Case, Path]] = []
    for case in CASES + DOT_CASES:
        if case.skip:
            continue
        base = tmp_path_factory.mktemp(case.id)
        try:
            prepare(case, base, template)
        except Exception as exc:
            results[case.id] = Outcome(problem=f"setup failed: {exc} ({template_problem})")
            continue
        ready.append((case, base))
    gated = [(case, base) for case, base in ready if case.gated]
    with ThreadPoolExecutor(max_workers=WORKERS) as pool:
        futures = {case.id: pool.submit(execute, case, base)
                   for case, base in ready if not case.gated}
        unsafe = [cid for cid in GATE if cid not in futures
                  or not passed_cleanly(futures[cid].result())]
        if unsafe:
            reason = (f"not run: pmform did not cleanly refuse an existing folder of user files "
                      f"({', '.join(unsafe)}), so this target could lose far more than a test "
                      "folder")
            results.update({case.id: Outcome(problem=reason) for case, _ in gated})
        else:  # one after the other: each watches the listing of / or of the home folder
            futures["gated"] = pool.submit(lambda: {case.id: execute(case, base)
                                                    for case, base in gated})
        for cid, future in futures.items():
            if cid == "gated":
                results.update(future.result())
            else:
                results[cid] = future.result()
    for _case, base in ready:      # let pytest clean up the folders made read-only
        for folder, _, _ in os.walk(base):
            os.chmod(folder, 0o755)
    return results


# ----------------------------------------------------------------------------- the contract

def violations(case: Case, outcome: Outcome) -> list[str]:
    """How ``outcome`` breaks the contract of the module docstring (empty: it holds)."""
    if outcome.problem is not None:
        return [outcome.problem]
    found = []
    text = outcome.stderr.removesuffix("\n")
    lines = text.split("\n")
    if outcome.code != case.code:
        found.append(f"exit {outcome.code}, expected {case.code}")
    if len(lines) != 1 or not lines[0].strip():
        found.append(f"stderr has {len(text.splitlines())} lines, expected one")
    elif not lines[0].startswith("pmform: "):
        found.append('the line does not start with "pmform: "')
    if "Traceback" in text:
        found.append("a traceback")
    for names in case.names:
        if not any(name in text for name in names.split("|")):
            found.append(f"does not name {names}")
    if outcome.before != outcome.after:
        found.append("disk " + changes(outcome.before, outcome.after))
    found += outcome.outside
    return found


def last_line(outcome: Outcome) -> str:
    lines = outcome.stderr.strip().splitlines()
    line = lines[-1] if lines else "(empty)"
    return line if len(line) <= 200 else line[:197] + "..."


@pytest.mark.parametrize("case", CASES, ids=[case.id for case in CASES])
def test_bad_input(case, outcomes):
    if case.skip:
        pytest.skip(case.skip)
    outcome = outcomes[case.id]
    found = violations(case, outcome)
    assert not found, f"{'; '.join(found)} | stderr: {last_line(outcome)}"


@pytest.mark.parametrize("case", DOT_CASES, ids=[case.id for case in DOT_CASES])
def test_dot_named_scenario_writes_nothing_or_a_new_safe_folder(case, outcomes):
    """``pmform run ..toml`` (default output folder): refused as bad input, or run into a new
    folder under runs/ not starting with '.', leaving the user's files where they were."""
    outcome = outcomes[case.id]
    if outcome.code == 2:
        found = violations(case, outcome)
        assert not found, f"{'; '.join(found)} | stderr: {last_line(outcome)}"
        return
    assert outcome.problem is None and outcome.code == 0, (
        f"{outcome.problem or f'exit {outcome.code}'}, expected 0 or 2 | stderr: "
        f"{last_line(outcome)}")
    before, after = outcome.before, outcome.after
    lost = {k: v for k, v in before.items() if after.get(k) != v}
    assert not lost, f"user files removed or changed: {changes(before, after)}"
    old = {Path(k).parts[2] for k in before if Path(k).parts[:2] == ("cwd", "runs")
           and len(Path(k).parts) > 2}
    for created in sorted(after.keys() - before.keys()):
        parts = Path(created).parts
        assert parts[:2] == ("cwd", "runs") and len(parts) > 2, f"{created} is not under runs/"
        assert parts[2] not in old and not parts[2].startswith("."), (
            f"{created} is not in a new folder of runs/ with a name not starting with '.'")


def test_per_agent_lists_load(tmp_path):
    """``agents.radius`` and ``agents.mass`` may be lists of N values (one per agent)."""
    path = tmp_path / "lists.toml"
    path.write_text(paper({"agents.radius": "[1.0, 1.0, 0.8, 1.2]",
                           "agents.mass": "[1, 2, 1, 1]"}), encoding="utf-8")
    scenario = pmform.load_scenario(path)
    np.testing.assert_array_equal(scenario.radius, [1.0, 1.0, 0.8, 1.2])
    np.testing.assert_array_equal(scenario.mass, [1.0, 2.0, 1.0, 1.0])
