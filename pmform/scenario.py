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
from .motion import Paths
from .potentials import PotentialParams, wall_distance


class ScenarioError(ValueError):
    """Invalid scenario input: names the file, the field's dotted path, the value and what
    was expected."""

    def __init__(self, source: str, path: str, value: Any, expected: str):
        self.source, self.path, self.value, self.expected = source, path, value, expected
        shown = _short(value)
        super().__init__(f"{source}: {path} = {shown}: expected {expected}")


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


# ----------------------------------------------------------------------------- the schema

_MISSING = object()


@dataclass(frozen=True)
class Key:
    """One scenario key: its default, what it is (shown in errors), a checker, and docs."""

    default: Any
    expected: str
    check: Callable[[Any], bool]
    doc: str


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and not math.isnan(v)


def _positive(v) -> bool:
    return _is_number(v) and 0 < v < math.inf


def _non_negative(v) -> bool:
    return _is_number(v) and v >= 0


def _finite(v) -> bool:
    return _is_number(v) and math.isfinite(v)


def _int_at_least(low):
    return lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= low


def _one_of(*choices):
    return lambda v: v in choices


def _points(v) -> bool:
    return (isinstance(v, list) and len(v) > 0
            and all(isinstance(p, list) and len(p) == 2 and all(map(_finite, p)) for p in v))


def _positive_or_list(v) -> bool:
    return _positive(v) or (isinstance(v, list) and len(v) > 0 and all(map(_positive, v)))


def _box(v) -> bool:
    return (isinstance(v, list) and len(v) == 4 and all(map(_finite, v))
            and v[0] < v[2] and v[1] < v[3])


def _size(v) -> bool:
    return _positive(v) or (isinstance(v, list) and len(v) == 2 and all(map(_positive, v)))


def _matrix(v) -> bool:
    return isinstance(v, list) and len(v) > 0 and all(
        isinstance(row, list) and all(map(_finite, row)) for row in v)


def _edges(v) -> bool:
    return isinstance(v, list) and all(
        isinstance(e, list) and len(e) in (2, 3) and all(map(_is_number, e)) for e in v)


def _leader(v) -> bool:
    return v == "none" or _int_at_least(0)(v)


def _point(v) -> bool:
    return isinstance(v, list) and len(v) == 2 and all(map(_finite, v))


def _waypoints(v) -> bool:
    return (isinstance(v, list) and len(v) > 0
            and all(isinstance(w, list) and len(w) == 3 and all(map(_finite, w)) for w in v)
            and v[0][0] > 0 and all(a[0] < b[0] for a, b in zip(v, v[1:], strict=False)))


SCHEMA: dict[str, dict[str, Key]] = {
    "simulation": {
        "dt": Key(0.01, "a positive number of seconds", _positive, "physics step (s)"),
        "control_period": Key(0.05, "a positive multiple of simulation.dt", _positive,
                              "controller sampling period T, zero-order hold (s), §III.B"),
        "duration": Key(150.0, "a positive number of seconds", _positive,
                        "longest simulated time (s); the run stops earlier at the goal"),
        "seed": Key(0, "an integer >= 0", _int_at_least(0),
                    "seed of the random initial positions (agents.box)"),
        "record_every": Key(1, "an integer >= 1", _int_at_least(1),
                            "record the state every this many physics steps"),
        "elasticity": Key(0.5, "a number in [0, 1]", lambda v: _non_negative(v) and v <= 1,
                          "contact elasticity of all shapes"),
        "friction": Key(0.0, "a number >= 0", _non_negative, "contact friction of all shapes"),
        "batch": Key(True, "true or false", lambda v: isinstance(v, bool),
                     "read state and write forces through pymunk.batch (else per body)"),
        "stall_time": Key(30.0, "a number of seconds >= 0 (0: never give up)", _non_negative,
                          "stop as stalled when the leader gets no closer for this long"),
        "clearance_horizon": Key(5.0, "a positive distance (m)", _positive,
                                 "clearances are measured exactly up to this distance"),
        "runaway_distance": Key(1.0e4, "a positive number of metres", _positive,
                                "stop as diverged when an agent gets this far from the goal"),
    },
    "agents": {
        "count": Key(4, "an integer >= 1", _int_at_least(1), "number of agents N"),
        "radius": Key(1.0, "a positive number or a list of N of them", _positive_or_list,
                      "agent radius R (m), eq. 21"),
        "mass": Key(1.0, "a positive number or a list of N of them", _positive_or_list,
                    "agent mass (kg); force = mass * acceleration"),
        "positions": Key(None, "a list of N [x, y] pairs", _points,
                         "initial positions; when absent, drawn at random inside agents.box"),
        "velocities": Key(None, "a list of N [vx, vy] pairs", _points,
                          "initial velocities (m/s); zero when absent"),
        "box": Key([0.0, 0.0, 10.0, 10.0], "[xmin, ymin, xmax, ymax] with xmin < xmax and "
                   "ymin < ymax", _box, "box of the random initial positions"),
        "leader": Key(3, 'an agent index or "none"', _leader,
                      "index of the leader (all-zero Laplacian row), §IV"),
    },
    "graph": {
        "kind": Key("paper", "one of " + ", ".join(graph.GRAPH_KINDS + ("adjacency", "edges")),
                    _one_of(*graph.GRAPH_KINDS, "adjacency", "edges"),
                    "communication graph builder, §II.A"),
        "adjacency": Key(None, "an N x N matrix of weights >= 0", _matrix,
                         "A[i][j] > 0: agent i receives from agent j"),
        "edges": Key(None, "a list of [i, j] or [i, j, weight]", _edges,
                     "edge [i, j, w]: agent i receives from agent j with weight w"),
        "k": Key(3, "an integer >= 1", _int_at_least(1), "neighbours of the knn graph"),
        "directed": Key(None, "true or false", lambda v: isinstance(v, bool),
                        "cycle or path directed? (default: directed cycle, undirected path)"),
        "center": Key(0, "an agent index", _int_at_least(0), "centre of the star graph"),
    },
    "formation": {
        "shape": Key("rectangle", "one of " + ", ".join(formation.FORMATION_SHAPES),
                     _one_of(*formation.FORMATION_SHAPES), "formation shape, §III.A"),
        "size": Key(None, "a positive number or [width, height]", _size,
                    "rectangle [width, height] or polygon circumradius (m); default: spacing"),
        "spacing": Key(4.0, "a positive number of metres", _positive,
                       "distance between neighbours in line, wedge and grid formations"),
        "rotation": Key(0.0, "a finite number of degrees", _finite,
                        "rotation of the formation, counter-clockwise (degrees)"),
        "offsets": Key(None, "a list of N [x, y] pairs", _points,
                       'explicit offsets h for shape = "offsets"'),
    },
    "control": {
        "mode": Key("paper", '"paper" or "blended"', _one_of("paper", "blended"),
                    "paper: switching planner (§IV); blended: consensus + potential force"),
        "alpha": Key(1.0, "a number >= 0", _non_negative, "position gain alpha, eq. 6"),
        "beta": Key(2.0, "a number >= 0", _non_negative, "velocity gain beta, eq. 6"),
        "detection_radius": Key(10.0, "a number >= 0 (0 switches avoidance off)",
                                _non_negative,
                                "surface distance below which an agent avoids (m), §IV"),
        "cruise_speed": Key(2.0, "a positive speed (m/s)", _positive, "leader cruise speed"),
        "max_speed": Key(4.0, "a positive speed (m/s)", _positive,
                         "top speed of an avoiding follower heading to its slot"),
        "track_gain": Key(2.0, "a positive rate (1/s)", _positive,
                          "velocity-tracking gain k_v: u = k_v (v_desired - v)"),
        "slow_radius": Key(10.0, "a positive distance (m)", _positive,
                           "the leader slows down linearly inside this distance of the goal"),
        "accel_limit": Key(math.inf, "a positive number (inf for no limit)",
                           lambda v: _is_number(v) and v > 0,
                           "largest acceleration magnitude of any agent (m/s^2)"),
        "obstacle_gain": Key(1.0, "a number >= 0", _non_negative,
                             "blended mode: weight of the potential force -grad U_ob"),
    },
    "potential": {
        "kind": Key("gaussian", '"gaussian" or "classical"', _one_of("gaussian", "classical"),
                    "obstacle potential: Gaussian eq. 21 or classical eq. 9"),
        "w_a": Key(0.05, "a number >= 0", _non_negative, "attraction weight w_a, eq. 20"),
        "w2": Key(100.0, "a number >= 0", _non_negative, "Gaussian weight w_2, eq. 21"),
        "sigma": Key(4.0, "a positive number", _positive, "Gaussian width sigma, eq. 21"),
        "eta": Key(50.0, "a number >= 0", _non_negative, "classical gain eta, eq. 9"),
        "rho0": Key(8.0, "a positive distance (m)", _positive,
                    "classical influence distance rho_0, eq. 9"),
        "headings": Key(9, "an integer >= 2", _int_at_least(2),
                        "planner headings K, 360/K degrees apart, eq. 19"),
        "step": Key(1.0, "a positive distance (m)", _positive, "planner look-ahead lambda"),
    },
    "goal": {
        "x": Key(100.0, "a finite number", _finite, "target x (m)"),
        "y": Key(100.0, "a finite number", _finite, "target y (m)"),
        "tolerance": Key(1.0, "a positive distance (m)", _positive,
                         "the formation reference must come this close to the target"),
        "formation_tolerance": Key(0.5, "a positive distance (m)", _positive,
                                   "formation error below which the formation holds"),
    },
}

OBSTACLE_KEYS: dict[str, Key] = {
    "x": Key(_MISSING, "a finite number", _finite, "centre x (m) (at t = 0 if it moves)"),
    "y": Key(_MISSING, "a finite number", _finite, "centre y (m) (at t = 0 if it moves)"),
    "radius": Key(_MISSING, "a positive number", _positive, "radius r (m), eq. 21"),
    "velocity": Key(None, "[vx, vy], two finite numbers", _point,
                    "moves on at this velocity from (x, y) (m/s); a kinematic body"),
    "path": Key(None, "a list of [t, x, y] with times > 0 strictly increasing", _waypoints,
                "moves in straight lines through these timed waypoints, then rests"),
}

WALL_KEYS: dict[str, Key] = {
    "a": Key(_MISSING, "[x, y], two finite numbers", _point, "one end of the wall (m)"),
    "b": Key(_MISSING, "[x, y], two finite numbers", _point, "the other end (m)"),
    "radius": Key(0.25, "a positive number", _positive,
                  "half-thickness (m): the wall is every point this close to the segment"),
}

LISTS = {"obstacles": OBSTACLE_KEYS, "walls": WALL_KEYS}
"""The list sections: ``[[obstacles]]`` and ``[[walls]]`` tables."""


def describe_keys() -> str:
    """Every scenario key with its default and meaning, one per line (``pmform keys``)."""
    lines = []
    for section, keys in SCHEMA.items():
        lines.append(f"[{section}]")
        for name, key in keys.items():
            default = "(none)" if key.default is None else _short(key.default)
            lines.append(f"  {name:<20} {default:<22} {key.doc}")
    for section, keys in LISTS.items():
        lines.append(f"[[{section}]]   (a list of tables)")
        for name, key in keys.items():
            default = "(required)" if key.default is _MISSING else (
                "(none)" if key.default is None else _short(key.default))
            lines.append(f"  {name:<20} {default:<22} {key.doc}")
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


def load_scenario(path: str | Path) -> Scenario:
    """Load a scenario from a TOML file or a Python file defining ``scenario()``.

    The Python function may return a :class:`Scenario` or a raw dict.
    """
    path = Path(path)
    source = str(path)
    if not path.is_file():
        raise ScenarioError(source, "(file)", str(path), "an existing .toml or .py file")
    if path.suffix == ".py":
        return _load_python(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ScenarioError(source, "(file)", path.name, f"valid TOML ({exc})") from None
    return Scenario.from_dict(raw, source)


def _load_python(path: Path) -> Scenario:
    """Run the file's ``scenario()``; errors raised inside it without a file name (a
    ``Scenario.from_dict`` call in the file) are reported as the file's."""
    source = str(path)
    spec = importlib.util.spec_from_file_location(f"pmform_scenario_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    build = getattr(module, "scenario", None)
    if not callable(build):
        raise ScenarioError(source, "scenario", build, "a function scenario() in the file")
    try:
        made = build()
    except ScenarioError as exc:
        if exc.source != Scenario.source:
            raise
        raise ScenarioError(source, exc.path, exc.value, exc.expected) from None
    if isinstance(made, Scenario):
        return made if made.source != Scenario.source else dataclasses.replace(made,
                                                                               source=source)
    if isinstance(made, dict):
        return Scenario.from_dict(made, source)
    raise ScenarioError(source, "scenario()", type(made).__name__, "a Scenario or a dict")


LIBRARY = Path(__file__).resolve().parents[1] / "scenarios"
"""The scenario library: the ``scenarios/`` folder next to the package in a source checkout."""


def describe_file(path: str | Path, width: int = 100) -> str:
    """The one-line description of a scenario file, read without running it: the first
    sentence of a Python file's docstring or of a TOML file's leading comment block,
    shortened to ``width`` characters."""
    path = Path(path)
    text = path.read_text(encoding="utf-8")
    if path.suffix == ".py":
        try:
            words = (ast.get_docstring(ast.parse(text)) or "").split("\n\n")[0]
        except SyntaxError:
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
    except tomllib.TOMLDecodeError:
        parsed = value.strip()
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
                                "one of the sections " + ", ".join([*SCHEMA, *LISTS]))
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


def check_table(given: dict, keys: dict[str, Key], prefix: str, source: str) -> dict:
    """``given`` checked against ``keys`` (unknown keys, types, values) with every default
    filled in; errors name ``prefix.<key>``."""
    for name in given:
        if name not in keys:
            raise ScenarioError(source, f"{prefix}.{name}", given[name],
                                "one of the keys " + ", ".join(keys))
    table = {}
    for name, key in keys.items():
        value = given.get(name, key.default)
        if value is _MISSING:
            raise ScenarioError(source, f"{prefix}.{name}", "(missing)", key.expected)
        if value is not None and not key.check(value):
            raise ScenarioError(source, f"{prefix}.{name}", value, key.expected)
        if value is not None:
            table[name] = float(value) if isinstance(key.default, float) else value
        else:
            table[name] = None
    return table


def _set_dotted(raw: dict, path: str, value: Any, source: str) -> None:
    parts = path.split(".")
    where: Any = raw
    for depth, part in enumerate(parts):
        last = depth == len(parts) - 1
        if isinstance(where, list):
            if not part.isdigit() or int(part) >= len(where):
                raise ScenarioError(source, path, value,
                                    f"an index 0..{len(where) - 1} at '{part}'")
            part = int(part)
        elif not isinstance(where, dict) or (part not in where and not _known(parts[:depth + 1])):
            raise ScenarioError(source, path, value, "a known dotted key (see pmform keys)")
        if last:
            where[part] = value
        else:
            where = where[part]


def _known(parts: list[str]) -> bool:
    if len(parts) == 1:
        return parts[0] in SCHEMA or parts[0] in LISTS
    return len(parts) == 2 and parts[1] in SCHEMA.get(parts[0], {})


def _per_agent(values, n: int, path: str, source: str) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    if array.ndim == 1 and len(array) != n:
        raise ScenarioError(source, path, values, f"one value or a list of {n} (agents.count)")
    return np.broadcast_to(array, (n,)).copy()


def _derive(data: dict, source: str) -> dict:
    """Compute the arrays the simulation needs and check the cross-field constraints."""
    sim, agents, ctl = data["simulation"], data["agents"], data["control"]
    n = agents["count"]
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
        positions = _random_positions(n, radius, agents["box"], centers, radii, walls,
                                      sim["seed"], source)
    _check_start(positions, radius, centers, radii, walls, source)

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


def _check_start(positions, radius, centers, radii, walls, source: str) -> None:
    gap = np.linalg.norm(positions[:, None] - centers[None], axis=-1) - radius[:, None] - radii
    if gap.size and gap.min() < 0:
        i, j = np.unravel_index(np.argmin(gap), gap.shape)
        raise ScenarioError(source, f"agents.positions.{i}", positions[i].tolist(),
                            f"a start outside obstacle {j} (centre {centers[j].tolist()}, "
                            f"radius {radii[j]}) for an agent of radius {radius[i]}")
    gap = wall_distance(positions, *walls, radius)
    if gap.size and gap.min() < 0:
        i, j = np.unravel_index(np.argmin(gap), gap.shape)
        raise ScenarioError(source, f"agents.positions.{i}", positions[i].tolist(),
                            f"a start clear of wall {j} (from {walls[0][j].tolist()} to "
                            f"{walls[1][j].tolist()}, radius {walls[2][j]}) for an agent of "
                            f"radius {radius[i]}")
    pair = np.linalg.norm(positions[:, None] - positions[None], axis=-1)
    pair -= radius[:, None] + radius[None]
    np.fill_diagonal(pair, np.inf)
    if pair.size and pair.min() < 0:
        i, k = np.unravel_index(np.argmin(pair), pair.shape)
        raise ScenarioError(source, f"agents.positions.{i}", positions[i].tolist(),
                            f"a start that does not overlap agent {k} at "
                            f"{positions[k].tolist()}")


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
