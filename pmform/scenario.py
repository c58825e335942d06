"""Scenarios: the data that describes one run, validated once, with clear errors.

A scenario is a nested table with the sections of :data:`SCHEMA` (``simulation``, ``agents``,
``graph``, ``formation``, ``control``, ``potential``, ``goal``) plus two lists, ``obstacles``
(circles, standing still or moving, :data:`OBSTACLE_KEYS`) and ``walls`` (line segments,
:data:`WALL_KEYS`). :data:`SCHEMA` and those two are the single place where every key, its
type, its default and its meaning are written down; ``pmform keys`` prints them and
``docs/scenarios.md`` describes the file format.

Scenarios come from TOML files (read with the standard library's ``tomllib``, data only), from
Python files defining ``scenario()``, or from a dict. All three go through
:meth:`Scenario.from_dict`, and overrides (``Scenario.with_overrides`` and the CLI's
``--set key=value``) change the raw table and validate it again, so every path gives the same
errors. Agents, obstacles and walls are numbered from 0.

A scenario may carry a :class:`pmform.script.Script` (events, hooks, custom controllers:
code, not data), attached with :meth:`Scenario.with_script`. The data part is all that
``to_toml`` writes; its first line then names the file the script came from.

Examples
--------
>>> sc = Scenario.from_dict({"agents": {"count": 3, "leader": "none",
...                                      "positions": [[0, 0], [3, 0], [0, 3]]},
...                          "graph": {"kind": "complete"}, "formation": {"shape": "line"}})
>>> sc.positions.shape, sc.leader
((3, 2), None)
>>> sc.with_overrides({"control.beta": 3.0}).data["control"]["beta"]
3.0
"""

from __future__ import annotations

import ast
import copy
import dataclasses
import difflib
import hashlib
import importlib.util
import math
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from . import formation, graph
from .errors import ScenarioError, ScriptError
from .errors import short as _short
from .motion import Paths
from .potentials import PotentialParams, wall_distance

# ----------------------------------------------------------------------------- the schema

_MISSING = object()

MAX_AGENTS = 1_000_000
"""Largest ``agents.count``."""
MAX_DENSE_GRAPH = 10_000
"""Largest team for the graph kinds built as a dense N x N matrix (complete, cycle, path,
star: 800 MB at this size); larger teams use ``knn``, ``edges`` or a sparse adjacency."""
MAX_HEADINGS = 3600
"""Largest ``potential.headings``."""
MAX_LENGTH = 1.0e6
"""Largest coordinate, size or distance (m) anywhere in a scenario: 1000 km."""
MAX_SPEED = 1.0e4
"""Largest speed (m/s)."""
MAX_GAIN = 1.0e6
"""Largest gain or rate (alpha, beta, track_gain, obstacle_gain)."""
MAX_WEIGHT = 1.0e9
"""Largest potential weight (w_a, w_2, eta)."""
MASS_RANGE = (1.0e-6, 1.0e6)
"""Smallest and largest agent mass (kg)."""
DT_RANGE = (1.0e-6, 1.0)
"""Smallest and largest physics step (s)."""
MAX_DURATION = 1.0e6
"""Longest simulated time (s): about 11.6 days."""
MAX_STEPS = 10**9
"""Most physics steps of one run (duration / dt)."""
MAX_RECORDING_BYTES = 4 * 2**30
"""Largest recording a run may preallocate (4 GiB): samples x agents x 41 bytes."""
MAX_DEPTH = 16
"""Deepest nesting of arrays and tables anywhere in a scenario."""
MAX_ITEMS = 100_000
"""Most ``[[obstacles]]`` and most ``[[walls]]``."""


@dataclass(frozen=True)
class Key:
    """One scenario key: its default, what it is (shown in errors), a checker, and docs."""

    default: Any
    expected: str
    check: Callable[[Any], bool]
    doc: str


def _is_number(v) -> bool:
    return (isinstance(v, (int, float)) and not isinstance(v, bool)
            and (isinstance(v, int) or not math.isnan(v)))


def _within(low: float, high: float, *, open_low: bool = False):
    """A number in [low, high] (or (low, high] with ``open_low``)."""
    def check(v) -> bool:
        return _is_number(v) and (low < v if open_low else low <= v) and v <= high
    return check


def _positive_up_to(high: float):
    return _within(0, high, open_low=True)


def _finite(v) -> bool:
    return _within(-MAX_LENGTH, MAX_LENGTH)(v)


def _length(v) -> bool:
    return _positive_up_to(MAX_LENGTH)(v)


def _int_in(low: int, high: int):
    return lambda v: isinstance(v, int) and not isinstance(v, bool) and low <= v <= high


def _one_of(*choices):
    return lambda v: isinstance(v, str) and v in choices


def _points(v) -> bool:
    return (isinstance(v, list) and len(v) > 0
            and all(isinstance(p, list) and len(p) == 2 and all(map(_finite, p)) for p in v))


def _per_agent_number(check):
    """One number, or a list of N of them (N is checked against agents.count later)."""
    return lambda v: check(v) or (isinstance(v, list) and 0 < len(v) <= MAX_AGENTS
                                  and all(map(check, v)))


def _box(v) -> bool:
    return (isinstance(v, list) and len(v) == 4 and all(map(_finite, v))
            and v[0] < v[2] and v[1] < v[3])


def _size(v) -> bool:
    return _length(v) or (isinstance(v, list) and len(v) == 2 and all(map(_length, v)))


def _matrix(v) -> bool:
    weight = _within(0, MAX_WEIGHT)
    return isinstance(v, list) and 0 < len(v) <= MAX_DENSE_GRAPH and all(
        isinstance(row, list) and all(map(weight, row)) for row in v)


def _edges(v) -> bool:
    weight = _within(-MAX_WEIGHT, MAX_WEIGHT)
    return isinstance(v, list) and all(
        isinstance(e, list) and len(e) in (2, 3) and all(map(weight, e)) for e in v)


def _leader(v) -> bool:
    return v == "none" or _int_in(0, MAX_AGENTS - 1)(v)


def _point(v) -> bool:
    return isinstance(v, list) and len(v) == 2 and all(map(_finite, v))


def _velocity(v) -> bool:
    return isinstance(v, list) and len(v) == 2 and all(map(_within(-MAX_SPEED, MAX_SPEED), v))


def _velocities(v) -> bool:
    return isinstance(v, list) and len(v) > 0 and all(map(_velocity, v))


def _waypoints(v) -> bool:
    return (isinstance(v, list) and len(v) > 0
            and all(isinstance(w, list) and len(w) == 3 and all(map(_finite, w)) for w in v)
            and v[0][0] > 0 and all(a[0] < b[0] for a, b in zip(v, v[1:], strict=False)))


_LENGTH = "a positive distance up to 1e6 m"
_GAIN = "a number in [0, 1e6]"
_WEIGHT = "a number in [0, 1e9]"
_SPEED = "a positive speed up to 1e4 m/s"

SCHEMA: dict[str, dict[str, Key]] = {
    "simulation": {
        "dt": Key(0.01, "a number of seconds in [1e-6, 1]", _within(*DT_RANGE),
                  "physics step (s)"),
        "control_period": Key(0.05, "a positive multiple of simulation.dt, at most 10 s",
                              _positive_up_to(10.0),
                              "controller sampling period T, zero-order hold (s), §III.B"),
        "duration": Key(150.0, "a positive number of seconds up to 1e6",
                        _positive_up_to(MAX_DURATION),
                        "longest simulated time (s); the run stops earlier at the goal"),
        "seed": Key(0, "an integer in [0, 2**63 - 1]", _int_in(0, 2**63 - 1),
                    "seed of the random initial positions (agents.box)"),
        "record_every": Key(1, "an integer in [1, 1e9]", _int_in(1, MAX_STEPS),
                            "record the state every this many physics steps"),
        "elasticity": Key(0.5, "a number in [0, 1]", _within(0, 1),
                          "contact elasticity of all shapes"),
        "friction": Key(0.0, "a number in [0, 100]", _within(0, 100),
                        "contact friction of all shapes"),
        "batch": Key(True, "true or false", lambda v: isinstance(v, bool),
                     "read state and write forces through pymunk.batch (else per body)"),
        "stall_time": Key(30.0, "a number of seconds in [0, 1e6] (0: never give up)",
                          _within(0, MAX_DURATION),
                          "stop as stalled when the leader gets no closer for this long"),
        "clearance_horizon": Key(5.0, _LENGTH, _length,
                                 "clearances are measured exactly up to this distance"),
        "runaway_distance": Key(1.0e4, "a positive number of metres (inf: never)",
                                _positive_up_to(math.inf),
                                "stop as diverged when an agent gets this far from the goal"),
    },
    "agents": {
        "count": Key(4, f"an integer in [1, {MAX_AGENTS}]", _int_in(1, MAX_AGENTS),
                     "number of agents N"),
        "radius": Key(1.0, "a positive number up to 1e6 m, or a list of N of them",
                      _per_agent_number(_length), "agent radius R (m), eq. 21"),
        "mass": Key(1.0, "a mass in [1e-6, 1e6] kg, or a list of N of them",
                    _per_agent_number(_within(*MASS_RANGE)),
                    "agent mass (kg); force = mass * acceleration"),
        "positions": Key(None, "a list of N [x, y] pairs, each in [-1e6, 1e6] m", _points,
                         "initial positions; when absent, drawn at random inside agents.box"),
        "velocities": Key(None, "a list of N [vx, vy] pairs, each in [-1e4, 1e4] m/s",
                          _velocities, "initial velocities (m/s); zero when absent"),
        "box": Key([0.0, 0.0, 10.0, 10.0], "[xmin, ymin, xmax, ymax] in [-1e6, 1e6] m with "
                   "xmin < xmax and ymin < ymax", _box, "box of the random initial positions"),
        "leader": Key(3, 'an agent index or "none"', _leader,
                      "index of the leader (all-zero Laplacian row), §IV"),
    },
    "graph": {
        "kind": Key("paper", "one of " + ", ".join(graph.GRAPH_KINDS + ("adjacency", "edges")),
                    _one_of(*graph.GRAPH_KINDS, "adjacency", "edges"),
                    "communication graph builder, §II.A"),
        "adjacency": Key(None, f"an N x N matrix of weights in [0, 1e9], N <= "
                         f"{MAX_DENSE_GRAPH}", _matrix,
                         "A[i][j] > 0: agent i receives from agent j"),
        "edges": Key(None, "a list of [i, j] or [i, j, weight]", _edges,
                     "edge [i, j, w]: agent i receives from agent j with weight w"),
        "k": Key(3, "an integer >= 1", _int_in(1, MAX_AGENTS), "neighbours of the knn graph"),
        "directed": Key(None, "true or false", lambda v: isinstance(v, bool),
                        "cycle or path directed? (default: directed cycle, undirected path)"),
        "center": Key(0, "an agent index", _int_in(0, MAX_AGENTS - 1),
                      "centre of the star graph"),
    },
    "formation": {
        "shape": Key("rectangle", "one of " + ", ".join(formation.FORMATION_SHAPES),
                     _one_of(*formation.FORMATION_SHAPES), "formation shape, §III.A"),
        "size": Key(None, "a positive number or [width, height], up to 1e6 m", _size,
                    "rectangle [width, height] or polygon circumradius (m); default: spacing"),
        "spacing": Key(4.0, _LENGTH, _length,
                       "distance between neighbours in line, wedge and grid formations"),
        "rotation": Key(0.0, "a number of degrees in [-1e6, 1e6]", _finite,
                        "rotation of the formation, counter-clockwise (degrees)"),
        "offsets": Key(None, "a list of N [x, y] pairs, each in [-1e6, 1e6] m", _points,
                       'explicit offsets h for shape = "offsets"'),
    },
    "control": {
        "mode": Key("paper", '"paper" or "blended"', _one_of("paper", "blended"),
                    "paper: switching planner (§IV); blended: consensus + potential force"),
        "alpha": Key(1.0, _GAIN, _within(0, MAX_GAIN), "position gain alpha, eq. 6"),
        "beta": Key(2.0, _GAIN, _within(0, MAX_GAIN), "velocity gain beta, eq. 6"),
        "detection_radius": Key(10.0, "a distance in [0, 1e6] m (0 switches avoidance off)",
                                _within(0, MAX_LENGTH),
                                "surface distance below which an agent avoids (m), §IV"),
        "cruise_speed": Key(2.0, _SPEED, _positive_up_to(MAX_SPEED), "leader cruise speed"),
        "max_speed": Key(4.0, _SPEED, _positive_up_to(MAX_SPEED),
                         "top speed of an avoiding follower heading to its slot"),
        "track_gain": Key(2.0, "a positive rate up to 1e6 (1/s)", _positive_up_to(MAX_GAIN),
                          "velocity-tracking gain k_v: u = k_v (v_desired - v)"),
        "slow_radius": Key(10.0, _LENGTH, _length,
                           "the leader slows down linearly inside this distance of the goal"),
        "accel_limit": Key(math.inf, "a positive number (inf for no limit)",
                           lambda v: _is_number(v) and v > 0,
                           "largest acceleration magnitude of any agent (m/s^2)"),
        "obstacle_gain": Key(1.0, _GAIN, _within(0, MAX_GAIN),
                             "blended mode: weight of the potential force -grad U_ob"),
    },
    "potential": {
        "kind": Key("gaussian", '"gaussian" or "classical"', _one_of("gaussian", "classical"),
                    "obstacle potential: Gaussian eq. 21 or classical eq. 9"),
        "w_a": Key(0.05, _WEIGHT, _within(0, MAX_WEIGHT), "attraction weight w_a, eq. 20"),
        "w2": Key(100.0, _WEIGHT, _within(0, MAX_WEIGHT), "Gaussian weight w_2, eq. 21"),
        "sigma": Key(4.0, _LENGTH, _length, "Gaussian width sigma, eq. 21"),
        "eta": Key(50.0, _WEIGHT, _within(0, MAX_WEIGHT), "classical gain eta, eq. 9"),
        "rho0": Key(8.0, _LENGTH, _length, "classical influence distance rho_0, eq. 9"),
        "headings": Key(9, f"an integer in [2, {MAX_HEADINGS}]", _int_in(2, MAX_HEADINGS),
                        "planner headings K, 360/K degrees apart, eq. 19"),
        "step": Key(1.0, _LENGTH, _length, "planner look-ahead lambda"),
    },
    "goal": {
        "x": Key(100.0, "a number in [-1e6, 1e6]", _finite, "target x (m)"),
        "y": Key(100.0, "a number in [-1e6, 1e6]", _finite, "target y (m)"),
        "tolerance": Key(1.0, _LENGTH, _length,
                         "the formation reference must come this close to the target"),
        "formation_tolerance": Key(0.5, _LENGTH, _length,
                                   "formation error below which the formation holds"),
    },
}

OBSTACLE_KEYS: dict[str, Key] = {
    "x": Key(_MISSING, "a number in [-1e6, 1e6]", _finite,
             "centre x (m) (at t = 0 if it moves)"),
    "y": Key(_MISSING, "a number in [-1e6, 1e6]", _finite,
             "centre y (m) (at t = 0 if it moves)"),
    "radius": Key(_MISSING, _LENGTH, _length, "radius r (m), eq. 21"),
    "velocity": Key(None, "[vx, vy], two numbers in [-1e4, 1e4]", _velocity,
                    "moves on at this velocity from (x, y) (m/s); a kinematic body"),
    "path": Key(None, "a list of [t, x, y] with times > 0 strictly increasing", _waypoints,
                "moves in straight lines through these timed waypoints, then rests"),
}

WALL_KEYS: dict[str, Key] = {
    "a": Key(_MISSING, "[x, y], two numbers in [-1e6, 1e6]", _point, "one end of the wall (m)"),
    "b": Key(_MISSING, "[x, y], two numbers in [-1e6, 1e6]", _point, "the other end (m)"),
    "radius": Key(0.25, _LENGTH, _length,
                  "half-thickness (m): the wall is every point this close to the segment"),
}

LISTS = {"obstacles": OBSTACLE_KEYS, "walls": WALL_KEYS}
"""The list sections: ``[[obstacles]]`` and ``[[walls]]`` tables."""


def describe_keys() -> str:
    """Every scenario key with its default, meaning and accepted values, one per line
    (``pmform keys``), after the limits that hold across keys."""
    lines = [f"# limits: agents.count <= {MAX_AGENTS}; complete, cycle, path and star graphs "
             f"for at most {MAX_DENSE_GRAPH} agents (dense matrices; knn beyond); "
             f"at most {MAX_ITEMS} obstacles and {MAX_ITEMS} walls; "
             f"duration / dt <= {MAX_STEPS:.0e} steps; a recording of at most "
             f"{MAX_RECORDING_BYTES / 2**30:.0f} GiB; nesting at most {MAX_DEPTH} levels deep"]
    for section, keys in SCHEMA.items():
        lines.append(f"[{section}]")
        for name, key in keys.items():
            default = "(none)" if key.default is None else _short(key.default)
            lines.append(f"  {name:<20} {default:<22} {key.doc}; {key.expected}")
    for section, keys in LISTS.items():
        lines.append(f"[[{section}]]   (a list of tables)")
        for name, key in keys.items():
            default = "(required)" if key.default is _MISSING else (
                "(none)" if key.default is None else _short(key.default))
            lines.append(f"  {name:<20} {default:<22} {key.doc}; {key.expected}")
    return "\n".join(lines)


# ----------------------------------------------------------------------------- the scenario

@dataclass(frozen=True, eq=False)
class Scenario:
    """A validated scenario. Build it with :meth:`from_dict`, :func:`load_scenario` or
    :meth:`with_overrides`; ``data`` is the resolved table (every default filled in).

    The derived arrays (``positions``, ``adjacency``, ``offsets``, ...) are computed once
    during validation and are what the simulation uses. ``obstacle_moving`` marks the
    obstacles with a ``velocity`` or a ``path``, whose motion is ``obstacle_paths`` (in index
    order; None when nothing moves). ``script`` is the attached
    :class:`pmform.script.Script`, or None.
    """

    data: dict
    source: str = "<scenario>"
    positions: np.ndarray = field(repr=False, default=None)
    velocities: np.ndarray = field(repr=False, default=None)
    radius: np.ndarray = field(repr=False, default=None)
    mass: np.ndarray = field(repr=False, default=None)
    leader: int | None = None
    adjacency: Any = field(repr=False, default=None)
    offsets: np.ndarray = field(repr=False, default=None)
    obstacle_centers: np.ndarray = field(repr=False, default=None)
    obstacle_radii: np.ndarray = field(repr=False, default=None)
    goal: np.ndarray = field(repr=False, default=None)
    potential: PotentialParams = field(repr=False, default=None)
    substeps: int = 1
    obstacle_moving: np.ndarray = field(repr=False, default=None)
    obstacle_paths: Paths | None = field(repr=False, default=None)
    wall_starts: np.ndarray = field(repr=False, default=None)
    wall_ends: np.ndarray = field(repr=False, default=None)
    wall_radii: np.ndarray = field(repr=False, default=None)
    script: Any = field(repr=False, default=None)

    @property
    def n_agents(self) -> int:
        return len(self.positions)

    @property
    def walls(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """``(starts, ends, radii)`` of the walls, as the wall potentials take them, or None
        when there are none."""
        if len(self.wall_radii) == 0:
            return None
        return self.wall_starts, self.wall_ends, self.wall_radii

    @classmethod
    def from_dict(cls, raw: dict, source: str = "<scenario>", *, script=None) -> Scenario:
        """Validate a raw scenario table and fill in every default; attach ``script`` (a
        :class:`pmform.script.Script`) if given.

        Raises
        ------
        ScenarioError
            On an unknown key, a wrong type, or an impossible value (in the script too).
        """
        if not isinstance(raw, dict):
            raise ScenarioError(source, "(top level)", raw, "a table of sections")
        check_depth(raw, source)
        data = _resolve(raw, source)
        made = cls(data=data, source=source, **_derive(data, source))
        return made if script is None else made.with_script(script)

    def with_overrides(self, overrides: dict[str, Any]) -> Scenario:
        """A copy with values replaced by dotted path, e.g. ``{"control.beta": 2.0}`` or
        ``{"obstacles.0.radius": 3}``; validated like a file. The script stays attached."""
        raw = copy.deepcopy(self.data)
        for path, value in overrides.items():
            _set_dotted(raw, path, value, self.source)
        return Scenario.from_dict(raw, self.source, script=self.script)

    def with_script(self, script) -> Scenario:
        """A copy carrying ``script`` (a :class:`pmform.script.Script`, or None to drop it),
        checked against this scenario: event actions, obstacle indices and controlled agents
        are validated now, with errors naming ``script.<field>``."""
        return dataclasses.replace(self, script=None if script is None else script.checked(self))

    def to_toml(self) -> str:
        """The resolved scenario as TOML (written as ``scenario.toml`` into every run).

        For a scenario with a script, a first comment line names the script's file: the TOML
        holds the data only, and running it alone runs without the script."""
        text = tomli_w.dumps(_without_none(self.data))
        if self.script is None:
            return text
        return (f"# Data part of the scripted scenario {self.source} ({self.script.summary()});"
                f"\n# this file alone runs without the script.\n{text}")

    def digest(self) -> str:
        """A short hash of the resolved scenario, identical for identical runs. A script is
        identified by its file's resolved path and summary, however the path was typed."""
        text = tomli_w.dumps(_without_none(self.data))
        if self.script is not None:
            source = Path(self.source)
            where = str(source.resolve()) if source.is_file() else self.source
            text += f"\n# script {where} ({self.script.summary()})"
        return hashlib.sha256(text.encode()).hexdigest()[:16]


SCENARIO_SUFFIXES = (".toml", ".py")


def load_scenario(path: str | Path) -> Scenario:
    """Load a scenario from a TOML file or a Python file defining ``scenario()``.

    The Python function may return a :class:`Scenario` or a raw dict. A Python scenario is
    code: loading it runs it.

    Raises
    ------
    ScenarioError
        When the file is missing, not ``.toml`` or ``.py``, not valid TOML, or not a valid
        scenario.
    ScriptError
        When the code of a Python scenario raises (at import or in ``scenario()``).
    """
    path = Path(path)
    source = str(path)
    if not path.is_file():
        raise ScenarioError(source, "(file)", str(path), "an existing .toml or .py file")
    if path.suffix not in SCENARIO_SUFFIXES:
        raise ScenarioError(source, "(file)", path.name, "a .toml or .py scenario file",
                            f"pmform reads no {path.suffix or 'suffix-less'} files; write the "
                            "scenario as TOML (see docs/scenarios.md)")
    if path.suffix == ".py":
        return _load_python(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except ValueError as exc:  # TOMLDecodeError, UnicodeDecodeError, int too long
        raise ScenarioError(source, "(file)", path.name, f"valid TOML ({exc})") from None
    except RecursionError:
        raise ScenarioError(source, "(file)", path.name, f"TOML with arrays and tables nested "
                            f"at most {MAX_DEPTH} levels deep") from None
    except OSError as exc:
        raise ScenarioError(source, "(file)", path.name, f"a readable file ({exc})") from None
    return Scenario.from_dict(raw, source)


def _load_python(path: Path) -> Scenario:
    """Run the file's ``scenario()``; errors raised inside it without a file name (a
    ``Scenario.from_dict`` call in the file) are reported as the file's, and anything else
    the code raises (or a ``sys.exit``) is a :class:`~pmform.errors.ScriptError`."""
    source = str(path)
    spec = importlib.util.spec_from_file_location(f"pmform_scenario_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
    except ScenarioError as exc:
        raise _as_file_error(exc, source) from None
    except (Exception, SystemExit) as exc:
        raise ScriptError(source, exc, "at import") from None
    build = getattr(module, "scenario", None)
    if not callable(build):
        raise ScenarioError(source, "scenario", build, "a function scenario() in the file")
    try:
        made = build()
    except ScenarioError as exc:
        raise _as_file_error(exc, source) from None
    except (Exception, SystemExit) as exc:
        raise ScriptError(source, exc, "in scenario()") from None
    if isinstance(made, Scenario):
        return made if made.source != Scenario.source else dataclasses.replace(made,
                                                                               source=source)
    if isinstance(made, dict):
        return Scenario.from_dict(made, source)
    raise ScenarioError(source, "scenario()", type(made).__name__, "a Scenario or a dict")


def _as_file_error(exc: ScenarioError, source: str) -> ScenarioError:
    """An error of a ``from_dict`` call without a source, as the file's own."""
    if exc.source != Scenario.source:
        return exc
    return type(exc)(source, exc.path, exc.value, exc.expected, exc.hint)


PAPER_SCENARIO = Path(__file__).resolve().parent / "data" / "paper.toml"
"""The report's case, shipped with the package (``pmform run`` with no scenario runs it)."""

LIBRARY = Path(__file__).resolve().parents[1] / "scenarios"
"""The scenario library: the ``scenarios/`` folder next to the package in a source checkout."""


def describe_file(path: str | Path, width: int = 100) -> str:
    """The one-line description of a scenario file, read without running it: the first
    sentence of a Python file's docstring or of a TOML file's leading comment block,
    shortened to ``width`` characters."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        return f"(unreadable: {exc.strerror})"
    if path.suffix == ".py":
        try:
            words = (ast.get_docstring(ast.parse(text)) or "").split("\n\n")[0]
        except (SyntaxError, ValueError, RecursionError, MemoryError):  # not Python
            words = ""
    else:
        block = []
        for line in text.splitlines():
            if not line.startswith("#"):
                break
            block.append(line.lstrip("#").strip())
        words = " ".join(block)
    words = " ".join(words.split())
    end = words.find(". ")
    sentence = words if end < 0 else words[:end + 1]
    return sentence if len(sentence) <= width else sentence[:width - 3].rstrip() + "..."


def library(folder: str | Path = LIBRARY) -> list[tuple[Path, str]]:
    """The ``.toml`` and ``.py`` scenario files of ``folder`` with their descriptions, by name."""
    files = sorted(p for p in Path(folder).glob("*") if p.suffix in (".toml", ".py")
                   and not p.name.startswith(("_", ".")))
    return [(p, describe_file(p)) for p in files]


def parse_override(text: str, source: str = "--set") -> tuple[str, Any]:
    """Split ``key=value`` and read the value as a TOML value (``2``, ``1.5``, ``true``,
    ``[1, 2]``, ``"line"``); anything that is not TOML is taken as a plain string."""
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise ScenarioError(source, text, text, "key=value, e.g. control.beta=2.0")
    try:
        parsed = tomllib.loads(f"v = {value.strip()}")["v"]
    except ValueError:  # not TOML: a plain string
        parsed = value.strip()
    except RecursionError:
        raise ScenarioError(source, key.strip(), value, f"a TOML value nested at most "
                            f"{MAX_DEPTH} levels deep") from None
    check_depth(parsed, source, key.strip())
    return key.strip(), parsed


def _without_none(value):
    """TOML has no null: keys left unset are simply absent from the file."""
    if isinstance(value, dict):
        return {k: _without_none(v) for k, v in value.items() if v is not None}
    if isinstance(value, list):
        return [_without_none(v) for v in value]
    return value


# ----------------------------------------------------------------------------- validation

def _resolve(raw: dict, source: str) -> dict:
    data: dict[str, Any] = {}
    for section in raw:
        if section not in SCHEMA and section not in LISTS:
            raise ScenarioError(source, section, raw[section],
                                "one of the sections " + ", ".join([*SCHEMA, *LISTS]),
                                did_you_mean(section, [*SCHEMA, *LISTS]))
    _check_lengths(raw, source)
    for section, keys in SCHEMA.items():
        given = raw.get(section, {})
        if not isinstance(given, dict):
            raise ScenarioError(source, section, given, "a table")
        data[section] = check_table(given, keys, section, source)
    for section, keys in LISTS.items():
        items = raw.get(section, [])
        if not isinstance(items, list):
            raise ScenarioError(source, section, items, f"a list of [[{section}]] tables")
        data[section] = []
        for j, item in enumerate(items):
            if not isinstance(item, dict):
                raise ScenarioError(source, f"{section}.{j}", item,
                                    "a table with " + ", ".join(keys))
            data[section].append(check_table(item, keys, f"{section}.{j}", source))
    if data["graph"]["kind"] in ("adjacency", "edges") or "kind" not in raw.get("graph", {}):
        for kind in ("adjacency", "edges"):
            if data["graph"][kind] is not None:
                data["graph"]["kind"] = kind
    return data


def _check_lengths(raw: dict, source: str) -> None:
    """Per-agent lists whose length differs from ``agents.count``, and lists longer than
    pmform takes, refused before their items are checked one by one."""
    agents = raw.get("agents")
    if isinstance(agents, dict):
        count = agents.get("count", SCHEMA["agents"]["count"].default)
        n = count if _int_in(1, MAX_AGENTS)(count) else None
        for name in ("positions", "velocities", "radius", "mass"):
            value = agents.get(name)
            if isinstance(value, list) and n is not None and len(value) != n:
                raise ScenarioError(source, f"agents.{name}", value,
                                    f"a list of {n} (agents.count)")
    for section in LISTS:
        items = raw.get(section)
        if isinstance(items, list) and len(items) > MAX_ITEMS:
            raise ScenarioError(source, section, f"({len(items)} items)",
                                f"at most {MAX_ITEMS} [[{section}]] tables")


def check_table(given: dict, keys: dict[str, Key], prefix: str, source: str) -> dict:
    """``given`` checked against ``keys`` (unknown keys, types, values) with every default
    filled in; errors name ``prefix.<key>``."""
    for name in given:
        if name not in keys:
            raise ScenarioError(source, f"{prefix}.{name}", given[name],
                                "one of the keys " + ", ".join(keys), did_you_mean(name, keys))
    table = {}
    for name, key in keys.items():
        value = given.get(name, key.default)
        if value is _MISSING:
            raise ScenarioError(source, f"{prefix}.{name}", "(missing)", key.expected)
        if value is None and key.default is not None:
            raise ScenarioError(source, f"{prefix}.{name}", None, key.expected,
                                "leave the key out for its default")
        if value is not None and not key.check(value):
            raise ScenarioError(source, f"{prefix}.{name}", value, key.expected)
        table[name] = _as_float(value) if isinstance(key.default, float) else value
    return table


def _as_float(value):
    """Numbers of a float-typed key as floats (one value or a per-agent list)."""
    if isinstance(value, list):
        return [float(v) for v in value]
    return None if value is None else float(value)


def did_you_mean(name: str, choices) -> str:
    """``"did you mean 'x'?"`` for the choice closest to a misspelled ``name``, or ``""``."""
    close = difflib.get_close_matches(str(name), [str(c) for c in choices], n=1, cutoff=0.6)
    return f"did you mean {close[0]!r}?" if close else ""


def check_depth(value: Any, source: str, path: str = "(top level)",
                limit: int = MAX_DEPTH) -> None:
    """Refuse arrays and tables nested deeper than ``limit`` (without recursing)."""
    stack = [(value, path, 0)]
    while stack:
        item, where, depth = stack.pop()
        if depth > limit:
            raise ScenarioError(source, where, "(nested too deep)",
                                f"arrays and tables nested at most {limit} levels deep")
        if isinstance(item, dict):
            stack.extend((v, f"{k}" if where == "(top level)" else f"{where}.{k}", depth + 1)
                         for k, v in item.items())
        elif isinstance(item, (list, tuple)):
            stack.extend((v, f"{where}.{j}", depth + 1) for j, v in enumerate(item))


def _set_dotted(raw: dict, path: str, value: Any, source: str) -> None:
    check_depth(value, source, path)
    parts = path.split(".")
    where: Any = raw
    for depth, part in enumerate(parts):
        last = depth == len(parts) - 1
        if isinstance(where, list):
            if not part.isdigit() or int(part) >= len(where):
                raise ScenarioError(source, path, value,
                                    f"an index 0..{len(where) - 1} at '{part}'"
                                    if where else f"an existing item at '{part}' (the list "
                                    "is empty)")
            part = int(part)
        elif not isinstance(where, dict) or (part not in where and not _known(parts[:depth + 1])):
            choices = ([*SCHEMA, *LISTS] if depth == 0 else
                       [*SCHEMA.get(parts[0], LISTS.get(parts[0], {}))])
            raise ScenarioError(source, path, value, "a known dotted key (see pmform keys)",
                                did_you_mean(part, choices))
        if last:
            where[part] = value
        else:
            where = where[part]


def _known(parts: list[str]) -> bool:
    if len(parts) == 1:
        return parts[0] in SCHEMA or parts[0] in LISTS
    return len(parts) == 2 and parts[1] in SCHEMA.get(parts[0], {})


def _per_agent(values, n: int, path: str, source: str) -> np.ndarray:
    if isinstance(values, list) and len(values) != n:
        raise ScenarioError(source, path, values, f"one value or a list of {n} (agents.count)")
    return np.broadcast_to(np.asarray(values, dtype=float), (n,)).copy()


def _derive(data: dict, source: str) -> dict:
    """Compute the arrays the simulation needs and check the cross-field constraints."""
    sim, agents, ctl = data["simulation"], data["agents"], data["control"]
    n = agents["count"]
    _check_sizes(data, source)
    radius = _per_agent(agents["radius"], n, "agents.radius", source)
    mass = _per_agent(agents["mass"], n, "agents.mass", source)

    leader = None if agents["leader"] == "none" else agents["leader"]
    if leader is not None and leader >= n:
        raise ScenarioError(source, "agents.leader", leader,
                            f'an agent index 0..{n - 1} or "none"')

    centers = np.array([[o["x"], o["y"]] for o in data["obstacles"]], dtype=float).reshape(-1, 2)
    radii = np.array([o["radius"] for o in data["obstacles"]], dtype=float)
    moving, paths = _motion(data["obstacles"], source)
    walls = _walls(data["walls"], source)

    if agents["positions"] is not None:
        positions = np.asarray(agents["positions"], dtype=float)
        if len(positions) != n:
            raise ScenarioError(source, "agents.positions", agents["positions"],
                                f"{n} [x, y] pairs (agents.count)")
    else:
        _check_room(radius, agents["box"], source)
        positions = _random_positions(n, radius, agents["box"], centers, radii, walls,
                                      sim["seed"], source)
    _check_start(positions, radius, centers, radii, walls, source)
    _check_goal(data, positions, radius, centers[~moving], radii[~moving], walls, source)

    velocities = np.zeros((n, 2))
    if agents["velocities"] is not None:
        velocities = np.asarray(agents["velocities"], dtype=float)
        if len(velocities) != n:
            raise ScenarioError(source, "agents.velocities", agents["velocities"],
                                f"{n} [vx, vy] pairs (agents.count)")

    ratio = sim["control_period"] / sim["dt"]
    substeps = round(ratio)
    if substeps < 1 or abs(ratio - substeps) > 1e-9 * ratio:
        raise ScenarioError(source, "simulation.control_period", sim["control_period"],
                            f"a positive whole multiple of simulation.dt = {sim['dt']}")
    check_control(ctl, source)

    return dict(
        positions=positions, velocities=velocities, radius=radius, mass=mass, leader=leader,
        adjacency=_adjacency(data["graph"], n, positions, leader, source),
        offsets=formation_offsets(data["formation"], n, leader, source),
        obstacle_centers=centers, obstacle_radii=radii,
        goal=np.array([data["goal"]["x"], data["goal"]["y"]]),
        potential=potential_params(data["potential"], source), substeps=substeps,
        obstacle_moving=moving, obstacle_paths=paths, wall_starts=walls[0], wall_ends=walls[1],
        wall_radii=walls[2],
    )


def check_control(ctl: dict, source: str, prefix: str = "control") -> None:
    """The cross-field constraint of a resolved ``[control]`` table."""
    if ctl["max_speed"] < ctl["cruise_speed"]:
        raise ScenarioError(source, f"{prefix}.max_speed", ctl["max_speed"],
                            f"at least control.cruise_speed = {ctl['cruise_speed']}")


def _motion(obstacles: list[dict], source: str) -> tuple[np.ndarray, Paths | None]:
    """Which obstacles move, and their :class:`~pmform.motion.Paths` (None if none moves)."""
    for j, o in enumerate(obstacles):
        if o["velocity"] is not None and o["path"] is not None:
            raise ScenarioError(source, f"obstacles.{j}.path", o["path"],
                                f"no path when obstacles.{j}.velocity is given (one or the "
                                "other)")
    moving = np.array([o["velocity"] is not None or o["path"] is not None for o in obstacles],
                      dtype=bool)
    if not moving.any():
        return moving, None
    chosen = [o for o, m in zip(obstacles, moving, strict=True) if m]
    return moving, Paths([[o["x"], o["y"]] for o in chosen],
                         [o["path"] or [] for o in chosen],
                         [o["velocity"] or [0.0, 0.0] for o in chosen])


def _walls(walls: list[dict], source: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Wall end points (W, 2) twice and half-thicknesses (W,)."""
    for j, w in enumerate(walls):
        if w["a"] == w["b"]:
            raise ScenarioError(source, f"walls.{j}.b", w["b"], f"a point other than "
                                f"walls.{j}.a = {w['a']} (a wall needs a length)")
    starts = np.array([w["a"] for w in walls], dtype=float).reshape(-1, 2)
    ends = np.array([w["b"] for w in walls], dtype=float).reshape(-1, 2)
    return starts, ends, np.array([w["radius"] for w in walls], dtype=float)


def _adjacency(spec: dict, n: int, positions: np.ndarray, leader, source: str):
    kind = spec["kind"]
    if kind == "star" and spec["center"] >= n:
        raise ScenarioError(source, "graph.center", spec["center"], f"an agent index 0..{n - 1}")
    if kind == "knn" and spec["k"] >= n:
        raise ScenarioError(source, "graph.k", spec["k"], f"an integer in [1, {n - 1}] "
                            f"(agents.count - 1)")
    try:
        if kind == "adjacency":
            if spec["adjacency"] is None:
                raise ValueError("graph.kind = 'adjacency' needs graph.adjacency")
            matrix = graph.as_adjacency(spec["adjacency"])
            if matrix.shape != (n, n):
                raise ValueError(f"an {n} x {n} matrix (agents.count)")
            return matrix if leader is None else graph.with_leader(matrix, leader)
        if kind == "edges":
            if spec["edges"] is None:
                raise ValueError("graph.kind = 'edges' needs graph.edges")
            matrix = graph.adjacency_from_edges(spec["edges"], n)
            return matrix if leader is None else graph.with_leader(matrix, leader)
        return graph.build(kind, n, positions=positions, k=spec["k"] if kind == "knn" else None,
                           directed=spec["directed"], leader=leader, center=spec["center"])
    except ValueError as exc:
        field_name = kind if kind in ("adjacency", "edges") else "kind"
        raise ScenarioError(source, f"graph.{field_name}", spec[field_name], str(exc)) from None


def formation_offsets(spec: dict, n: int, leader, source: str,
                      prefix: str = "formation") -> np.ndarray:
    """Offsets h of a resolved ``[formation]`` table; errors name ``prefix.<key>``."""
    if spec["shape"] == "offsets" and spec["offsets"] is None:
        raise ScenarioError(source, f"{prefix}.offsets", None,
                            f'{n} [x, y] pairs when {prefix}.shape = "offsets"')
    if spec["offsets"] is not None and len(spec["offsets"]) != n:
        raise ScenarioError(source, f"{prefix}.offsets", spec["offsets"],
                            f"{n} [x, y] pairs (agents.count)")
    size = spec["size"]
    try:
        return formation.offsets(
            spec["shape"], n, size=tuple(size) if isinstance(size, list) else size,
            spacing=spec["spacing"], rotation=math.radians(spec["rotation"]), leader=leader,
            points=spec["offsets"])
    except ValueError as exc:
        raise ScenarioError(source, f"{prefix}.shape", spec["shape"], str(exc)) from None


def potential_params(spec: dict, source: str, prefix: str = "potential") -> PotentialParams:
    """The :class:`~pmform.potentials.PotentialParams` of a resolved ``[potential]`` table."""
    try:
        return PotentialParams(**spec)
    except ValueError as exc:
        raise ScenarioError(source, prefix, spec, str(exc)) from None


def _check_sizes(data: dict, source: str) -> None:
    """What the team size and the duration would cost, checked before anything is
    allocated: lists of N, the step count, the recording, dense graphs."""
    sim, agents = data["simulation"], data["agents"]
    n = agents["count"]
    for path, value in (("agents.positions", agents["positions"]),
                        ("agents.velocities", agents["velocities"])):
        if value is not None and len(value) != n:
            raise ScenarioError(source, path, value, f"{n} [x, y] pairs (agents.count)")
    steps = math.ceil(sim["duration"] / sim["dt"] - 1e-9)
    if steps > MAX_STEPS:
        raise ScenarioError(source, "simulation.duration", sim["duration"],
                            f"at most {MAX_STEPS:.0e} physics steps of simulation.dt = "
                            f"{sim['dt']} s (that is {MAX_STEPS * sim['dt']:.3g} s)")
    recording = (steps // sim["record_every"] + 2) * n * 41
    if recording > MAX_RECORDING_BYTES:
        raise ScenarioError(source, "simulation.record_every", sim["record_every"],
                            f"a recording of at most {MAX_RECORDING_BYTES / 2**30:.0f} GiB "
                            f"(this one: {recording / 2**30:.3g} GiB for {n} agents over "
                            f"{steps} steps); record less often or shorten the duration")
    kind = data["graph"]["kind"]
    if kind in ("complete", "cycle", "path", "star") and n > MAX_DENSE_GRAPH:
        raise ScenarioError(source, "graph.kind", kind,
                            f'"knn" or "edges" for more than {MAX_DENSE_GRAPH} agents (a {kind} '
                            f"graph of {n} agents is a dense matrix of {8 * n * n / 2**30:.3g} "
                            "GiB)")


def _check_room(radius: np.ndarray, box: list, source: str) -> None:
    """Random starts need room: discs dropped at random jam near 55 % coverage, so more than
    half the box covered by agents is refused at once."""
    covered = math.pi * float(np.sum(radius ** 2))
    area = (box[2] - box[0]) * (box[3] - box[1])
    if covered > 0.5 * area:
        raise ScenarioError(source, "agents.box", box,
                            f"room for {len(radius)} non-overlapping agents: they cover "
                            f"{covered:.4g} m^2, more than half of the box's {area:.4g} m^2")


def _check_goal(data: dict, positions, radius, centers, radii, walls, source: str) -> None:
    """The target lies outside every standing obstacle and wall, and within
    ``simulation.runaway_distance`` of every start (else the run would end as diverged at
    once)."""
    goal = np.array([data["goal"]["x"], data["goal"]["y"]])
    inside = np.flatnonzero(np.linalg.norm(centers - goal, axis=1) < radii)
    if inside.size:
        j = inside[0]
        raise ScenarioError(source, "goal", goal.tolist(),
                            f"a target outside the obstacles (it lies inside one at "
                            f"{centers[j].tolist()}, radius {radii[j]})")
    gap = wall_distance(goal[None], *walls, np.zeros(1))
    if gap.size and gap.min() < 0:
        j = int(np.argmin(gap))
        raise ScenarioError(source, "goal", goal.tolist(),
                            f"a target outside the walls (it lies inside wall {j})")
    far = np.linalg.norm(positions - goal, axis=1)
    runaway = data["simulation"]["runaway_distance"]
    if far.max() >= runaway:
        i = int(np.argmax(far))
        raise ScenarioError(source, "goal", goal.tolist(),
                            f"a target within simulation.runaway_distance = {runaway} m of "
                            f"every start (agent {i} starts {far[i]:.4g} m away)")


def _check_start(positions, radius, centers, radii, walls, source: str) -> None:
    """No agent starts inside an obstacle, a wall or another agent; O(N log N) through a
    k-d tree of the starts."""
    from scipy.spatial import cKDTree

    tree = cKDTree(positions)
    reach = float(radius.max())
    for j, (center, r) in enumerate(zip(centers, radii, strict=True)):
        near = tree.query_ball_point(center, r + reach)
        gap = np.linalg.norm(positions[near] - center, axis=1) - radius[near] - r
        if gap.size and gap.min() < 0:
            i = near[int(np.argmin(gap))]
            raise ScenarioError(source, f"agents.positions.{i}", positions[i].tolist(),
                                f"a start outside obstacle {j} (centre {center.tolist()}, "
                                f"radius {r}) for an agent of radius {radius[i]}")
    if len(walls[2]):
        gap = wall_distance(positions, *walls, radius)
        if gap.min() < 0:
            i, j = np.unravel_index(np.argmin(gap), gap.shape)
            raise ScenarioError(source, f"agents.positions.{i}", positions[i].tolist(),
                                f"a start clear of wall {j} (from {walls[0][j].tolist()} to "
                                f"{walls[1][j].tolist()}, radius {walls[2][j]}) for an agent "
                                f"of radius {radius[i]}")
    pairs = tree.query_pairs(2 * reach, output_type="ndarray")
    if len(pairs):
        i, k = pairs[:, 0], pairs[:, 1]
        gap = np.linalg.norm(positions[i] - positions[k], axis=1) - radius[i] - radius[k]
        if gap.min() < 0:
            worst = int(np.argmin(gap))
            a, b = sorted((int(i[worst]), int(k[worst])))
            raise ScenarioError(source, f"agents.positions.{a}", positions[a].tolist(),
                                f"a start that does not overlap agent {b} at "
                                f"{positions[b].tolist()}")


def _random_positions(n, radius, box, centers, radii, walls, seed, source) -> np.ndarray:
    """Seeded uniform positions inside ``box`` that overlap no obstacle, no wall and no other
    agent."""
    rng = np.random.default_rng(seed)
    low, high = np.array(box[:2]), np.array(box[2:])
    placed = np.empty((n, 2))
    for i in range(n):
        for _ in range(1000):
            p = rng.uniform(low, high)
            clear_obstacles = np.all(np.linalg.norm(centers - p, axis=1) > radii + radius[i])
            clear_agents = np.all(np.linalg.norm(placed[:i] - p, axis=1) > radius[:i] + radius[i])
            clear_walls = np.all(wall_distance(p, *walls, radius[i]) > 0)
            if clear_obstacles and clear_agents and clear_walls:
                placed[i] = p
                break
        else:
            raise ScenarioError(source, "agents.box", box,
                                f"room for {n} non-overlapping agents clear of the obstacles "
                                "and walls")
    return placed
