"""The scenario schema: every key, its default, its accepted values and its meaning, in one
place (:data:`SCHEMA`, :data:`OBSTACLE_KEYS`, :data:`WALL_KEYS`), the limits that hold across
keys, and the check of a raw table against it (``pmform keys`` prints it).
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Callable, Iterable
from typing import Any

from ..core import formation, graph, kinds, laws, unicycle
from ..core.registry import NumberKey, Registry
from ..errors import ScenarioError
from ..errors import short as _short
from . import shapes
from .keys import (
    LENGTH_TEXT,
    MAX_LENGTH,
    MAX_SPEED,
    MISSING,
    Key,
    finite_number,
    is_number,
    number_in,
    positive_length,
    positive_up_to,
    xy_velocity,
)

MAX_AGENTS = 1_000_000
"""Largest ``agents.count``."""


MAX_DENSE_GRAPH = 10_000
"""Largest team for the graph kinds built as a dense N x N matrix (complete, cycle, path,
star: 800 MB at this size); larger teams use ``knn``, ``edges`` or a sparse adjacency."""


MAX_HEADINGS = 3600
"""Largest ``potential.headings``."""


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
"""Largest recording a run may preallocate (4 GiB): samples x agents x 41 bytes (65 for
unicycle robots, which also record headings and wheel speeds)."""


MAX_DEPTH = 16
"""Deepest nesting of arrays and tables anywhere in a scenario."""


MAX_ITEMS = 100_000
"""Most tables of one list section (``[[obstacles]]``, ``[[walls]]``, ...), and most circles
and most walls that all the sections together stand for."""


def _int_in(low: int, high: int) -> Callable[[Any], bool]:
    return lambda v: isinstance(v, int) and not isinstance(v, bool) and low <= v <= high


def _one_of(*choices: str) -> Callable[[Any], bool]:
    return lambda v: isinstance(v, str) and v in choices


def _points(v: Any) -> bool:
    return (isinstance(v, list) and len(v) > 0
            and all(isinstance(p, list) and len(p) == 2 and all(map(finite_number, p)) for p in v))


def _per_agent_number(check: Callable[[Any], bool]) -> Callable[[Any], bool]:
    """One number, or a list of N of them (N is checked against agents.count later)."""
    return lambda v: check(v) or (isinstance(v, list) and 0 < len(v) <= MAX_AGENTS
                                  and all(map(check, v)))


def _angles(v: Any) -> bool:
    """A list of angles in radians, each in [-1e6, 1e6] (N is checked later)."""
    return (isinstance(v, list) and 0 < len(v) <= MAX_AGENTS
            and all(number_in(-MAX_LENGTH, MAX_LENGTH)(a) for a in v))


def _box(v: Any) -> bool:
    return (isinstance(v, list) and len(v) == 4 and all(map(finite_number, v))
            and v[0] < v[2] and v[1] < v[3])


def _size(v: Any) -> bool:
    return positive_length(v) or (isinstance(v, list) and len(v) == 2
                                  and all(map(positive_length, v)))


def _matrix(v: Any) -> bool:
    weight = number_in(0, MAX_WEIGHT)
    return isinstance(v, list) and 0 < len(v) <= MAX_DENSE_GRAPH and all(
        isinstance(row, list) and all(map(weight, row)) for row in v)


def _edges(v: Any) -> bool:
    weight = number_in(-MAX_WEIGHT, MAX_WEIGHT)
    return isinstance(v, list) and all(
        isinstance(e, list) and len(e) in (2, 3) and all(map(weight, e)) for e in v)


def _leader(v: Any) -> bool:
    return v == "none" or _int_in(0, MAX_AGENTS - 1)(v)


def _velocities(v: Any) -> bool:
    return isinstance(v, list) and len(v) > 0 and all(map(xy_velocity, v))


_GAIN = "a number in [0, 1e6]"


_WEIGHT = "a number in [0, 1e9]"


_SPEED = "a positive speed up to 1e4 m/s"


SCHEMA: dict[str, dict[str, Key]] = {
    "simulation": {
        "dt": Key(0.01, "a number of seconds in [1e-6, 1]", number_in(*DT_RANGE),
                  "physics step (s)"),
        "control_period": Key(0.05, "a positive multiple of simulation.dt, at most 10 s",
                              positive_up_to(10.0),
                              "controller sampling period T, zero-order hold (s), §III.B"),
        "duration": Key(150.0, "a positive number of seconds up to 1e6",
                        positive_up_to(MAX_DURATION),
                        "longest simulated time (s); the run stops earlier at the goal"),
        "seed": Key(0, "an integer in [0, 2**63 - 1]", _int_in(0, 2**63 - 1),
                    "seed of the random initial positions (agents.box)"),
        "record_every": Key(1, "an integer in [1, 1e9]", _int_in(1, MAX_STEPS),
                            "record the state every this many physics steps"),
        "elasticity": Key(0.5, "a number in [0, 1]", number_in(0, 1),
                          "contact elasticity of all shapes"),
        "friction": Key(0.0, "a number in [0, 100]", number_in(0, 100),
                        "contact friction of all shapes"),
        "batch": Key(True, "true or false", lambda v: isinstance(v, bool),
                     "read state and write forces through pymunk.batch (else per body)"),
        "stall_time": Key(30.0, "a number of seconds in [0, 1e6] (0: never give up)",
                          number_in(0, MAX_DURATION),
                          "stop as stalled when the leader gets no closer for this long"),
        "clearance_horizon": Key(5.0, LENGTH_TEXT, positive_length,
                                 "clearances are measured exactly up to this distance"),
        "runaway_distance": Key(1.0e4, "a positive number of metres (inf: never)",
                                positive_up_to(math.inf),
                                "stop as diverged when an agent gets this far from the goal"),
    },
    "agents": {
        "count": Key(4, f"an integer in [1, {MAX_AGENTS}]", _int_in(1, MAX_AGENTS),
                     "number of agents N"),
        "radius": Key(1.0, "a positive number up to 1e6 m, or a list of N of them",
                      _per_agent_number(positive_length), "agent radius R (m), eq. 21"),
        "mass": Key(1.0, "a mass in [1e-6, 1e6] kg, or a list of N of them",
                    _per_agent_number(number_in(*MASS_RANGE)),
                    "agent mass (kg); force = mass * acceleration"),
        "positions": Key(None, "a list of N [x, y] pairs, each in [-1e6, 1e6] m", _points,
                         "initial positions; when absent, drawn at random inside agents.box"),
        "velocities": Key(None, "a list of N [vx, vy] pairs, each in [-1e4, 1e4] m/s",
                          _velocities, "initial velocities (m/s); zero when absent"),
        "start": Key("box", '"box" or "formation"', _one_of("box", "formation"),
                     'where agents start without agents.positions: "box", at random inside '
                     'agents.box; "formation", on their slots, the leader (or the centroid) '
                     "at the box's centre"),
        "box": Key([0.0, 0.0, 10.0, 10.0], "[xmin, ymin, xmax, ymax] in [-1e6, 1e6] m with "
                   "xmin < xmax and ymin < ymax", _box, "box of the random initial positions"),
        "leader": Key(3, 'an agent index or "none"', _leader,
                      "index of the leader (all-zero Laplacian row), §IV"),
        "model": Key(unicycle.MODELS[0], " or ".join(f'"{m}"' for m in unicycle.MODELS),
                     _one_of(*unicycle.MODELS),
                     'agent dynamics: "double-integrator", point masses; "unicycle", '
                     "differential-drive robots driven through their point ahead (eq. U1-U3)"),
        "headings": Key(None, "a list of N angles in radians, each in [-1e6, 1e6]", _angles,
                        "initial headings of unicycle robots (rad); when absent, drawn at "
                        "random from simulation.seed"),
        "lookahead": Key(0.5, LENGTH_TEXT, positive_length,
                         "distance l of a unicycle's controlled point ahead of its axle "
                         "(m), eq. U1"),
        "wheelbase": Key(1.6, LENGTH_TEXT, positive_length,
                         "distance b between a unicycle's wheels (m), eq. U4"),
        "max_wheel_speed": Key(4.0, "a positive speed up to 1e4 m/s (inf: no limit)",
                               lambda v: positive_up_to(MAX_SPEED)(v) or v == math.inf,
                               "largest speed of either wheel of a unicycle (m/s)"),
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
        "spacing": Key(4.0, LENGTH_TEXT, positive_length,
                       "distance between neighbours in line, wedge and grid formations"),
        "rotation": Key(0.0, "a number of degrees in [-1e6, 1e6]", finite_number,
                        "rotation of the formation, counter-clockwise (degrees)"),
        "offsets": Key(None, "a list of N [x, y] pairs, each in [-1e6, 1e6] m", _points,
                       'explicit offsets h for shape = "offsets"'),
        "assign": Key("auto", '"auto", "index" or "nearest"', _one_of("auto", "index", "nearest"),
                      'which agent takes which slot: "index", agent i slot i (the report\'s); '
                      '"nearest", the followers\' slots of least summed squared distance from '
                      "their starts (CAPT: forming up crosses no paths; exact up to 128, in "
                      'parts beyond); "auto", nearest for random starts (agents.box) with '
                      "control.team_avoidance on, else index"),
    },
    "control": {
        "mode": None,           # from the registry of control laws, below
        "alpha": Key(1.0, _GAIN, number_in(0, MAX_GAIN), "position gain alpha, eq. 6"),
        "beta": Key(2.0, _GAIN, number_in(0, MAX_GAIN), "velocity gain beta, eq. 6"),
        "detection_radius": Key(10.0, "a distance in [0, 1e6] m (0 switches avoidance off)",
                                number_in(0, MAX_LENGTH),
                                "paper mode: surface distance below which an agent plans round "
                                "obstacles (m), §IV; blended mode: only the recorded mode"),
        "cruise_speed": Key(2.0, _SPEED, positive_up_to(MAX_SPEED), "leader cruise speed"),
        "max_speed": Key(4.0, _SPEED, positive_up_to(MAX_SPEED),
                         "paper mode: top speed of an avoiding follower heading to its slot"),
        "track_gain": Key(2.0, "a positive rate up to 1e6 (1/s)", positive_up_to(MAX_GAIN),
                          "velocity-tracking gain k_v: u = k_v (v_desired - v)"),
        "slow_radius": Key(10.0, LENGTH_TEXT, positive_length,
                           "the leader slows down linearly inside this distance of the goal"),
        "accel_limit": Key(math.inf, "a positive number (inf for no limit)",
                           lambda v: is_number(v) and v > 0,
                           "largest acceleration magnitude of any agent (m/s^2)"),
        "obstacle_gain": Key(2.0, _GAIN, number_in(0, MAX_GAIN),
                             "blended mode: weight of the potential force -grad U_ob"),
        "team_avoidance": Key(True, "true or false", lambda v: isinstance(v, bool),
                              "agents avoid one another (potential.team_*); false: the "
                              "report's law, which avoids obstacles only"),
        "team_horizon": Key(1.0, "a time in [0, 1e6] s", number_in(0.0, 1.0e6),
                            "paper mode with team avoidance: an agent also plans (eq. 19) "
                            "while a teammate within the detection radius closes on it fast "
                            "enough to touch within this time (s); 0: never"),
        "escape": Key("auto", '"auto", "none" or "boundary"',
                      _one_of("auto", "none", "boundary"),
                      "way out of a local minimum: boundary = a trapped agent follows the "
                      "level set of the obstacle potential (Bug2, Lumelsky & Stepanov "
                      '1987); "auto", boundary with control.team_avoidance on, else none'),
        "escape_time": Key(5.0, "a number of seconds in (0, 1e6]", positive_up_to(1e6),
                           "escape: an agent near an obstacle is trapped after this long "
                           "without progress"),
        "escape_progress": Key(1.0, LENGTH_TEXT, positive_length,
                               "escape: progress toward the goal that counts (m)"),
        "escape_limit": Key(120.0, "a number of seconds in (0, 1e6]", positive_up_to(1e6),
                            "escape: longest boundary following (s)"),
        "safety": None,         # from the registry of safety filters, below
        "cbf_k0": Key(4.0, "a positive rate up to 1e6 (1/s^2)", positive_up_to(MAX_GAIN),
                      "safety = cbf: k0 of h'' + k1 h' + k0 h >= 0"),
        "cbf_k1": Key(4.0, "a positive rate up to 1e6 (1/s)", positive_up_to(MAX_GAIN),
                      "safety = cbf: k1 of h'' + k1 h' + k0 h >= 0"),
        "cbf_margin": Key(0.1, "a distance in [0, 1e6] m", number_in(0, MAX_LENGTH),
                          "safety = cbf: extra distance kept between surfaces (m)"),
        "cbf_range": Key(6.0, LENGTH_TEXT, positive_length,
                         "safety = cbf: surface distance within which pairs are constrained "
                         "(at least: wider for fast pairs, see docs/avoidance.md)"),
        "cbf_solver": Key("local", '"clarabel" or "local"', _one_of("clarabel", "local"),
                          "safety = cbf: one QP for the team (Clarabel), or one per agent "
                          "with each pair's condition shared (Wang et al. 2017)"),
    },
    "potential": {
        "kind": None,           # from the registry of potential kinds, below
        "w_a": Key(0.05, _WEIGHT, number_in(0, MAX_WEIGHT), "attraction weight w_a, eq. 20"),
        "team_weight": Key(100.0, _WEIGHT, number_in(0, MAX_WEIGHT),
                           "teammate repulsion: weight of eq. 21 between two agents"),
        "team_sigma": Key(1.5, LENGTH_TEXT, positive_length,
                          "teammate repulsion: width sigma of eq. 21"),
        "team_range": Key(3.0, LENGTH_TEXT, positive_length,
                          "teammate repulsion: surface distance within which agents repel"),
        "headings": Key(9, f"an integer in [2, {MAX_HEADINGS}]", _int_in(2, MAX_HEADINGS),
                        "paper mode: planner headings K, 360/K degrees apart, eq. 19"),
        "step": Key(1.0, LENGTH_TEXT, positive_length, "paper mode: planner look-ahead lambda"),
    },
    "goal": {
        "x": Key(100.0, "a number in [-1e6, 1e6]", finite_number, "target x (m)"),
        "y": Key(100.0, "a number in [-1e6, 1e6]", finite_number, "target y (m)"),
        "tolerance": Key(1.0, LENGTH_TEXT, positive_length,
                         "the formation reference must come this close to the target"),
        "formation_tolerance": Key(0.5, LENGTH_TEXT, positive_length,
                                   "formation error below which the formation holds"),
    },
}


LISTS: dict[str, dict[str, Key]] = {}
"""The list sections (``[[obstacles]]``, ``[[walls]]``, and every other registered
:mod:`obstacle shape <pmform.scenario.shapes>`): section name to its tables' keys, kept in
step with :data:`pmform.scenario.shapes.SHAPES`."""


def _follow_shapes() -> None:
    LISTS.clear()
    LISTS.update((shape.name, shape.keys) for shape in shapes.SHAPES)


shapes.SHAPES.on_change(_follow_shapes)

OBSTACLE_KEYS: dict[str, Key] = shapes.get("obstacles").keys
"""The keys of an ``[[obstacles]]`` table (:mod:`pmform.scenario.shapes.circle`)."""

WALL_KEYS: dict[str, Key] = shapes.get("walls").keys
"""The keys of a ``[[walls]]`` table (:mod:`pmform.scenario.shapes.wall`)."""


def _choice_key(registry: Registry, default: str, doc: str) -> Key:
    """The key that selects an entry of ``registry`` (its accepted values are the names
    registered when it is checked)."""
    return Key(default, registry.expectation(), lambda v: v in registry, doc)


def _number_key(key: NumberKey) -> Key:
    return Key(key.default, key.expectation(), key.accepts, key.doc)


_FOLLOWED: dict[str, tuple[dict[str, Key], list[tuple[Registry, str, str]]]] = {}
"""Per section: its own keys, and the registries whose choice key and keys it takes."""


def _rebuild(section: str) -> None:
    """``SCHEMA[section]`` from its own keys and its registries as they are now: each choice
    key accepts every registered name, and every entry's keys follow the section's own."""
    base, followed = _FOLLOWED[section]
    choices = {choice: _choice_key(registry, default,
                                   "; ".join(f"{e.name}: {e.summary}" for e in registry))
               for registry, choice, default in followed}
    keys = {name: choices.get(name, key) for name, key in base.items()}
    for registry, _, _ in followed:
        for entry in registry:
            for name, key in entry.keys.items():
                keys.setdefault(name, _number_key(key))
    SCHEMA[section] = keys


def _follow(registry: Registry, section: str, choice: str, default: str) -> None:
    """Keep ``SCHEMA[section]`` in step with ``registry`` (see :func:`_rebuild`)."""
    base, followed = _FOLLOWED.setdefault(section, (dict(SCHEMA[section]), []))
    followed.append((registry, choice, default))
    registry.on_change(lambda: _rebuild(section))


_follow(laws.LAWS, "control", "mode", "paper")
_follow(laws.FILTERS, "control", "safety", "none")
_follow(kinds.KINDS, "potential", "kind", "gaussian")


def describe_keys() -> str:
    """Every scenario key with its default, meaning and accepted values, one per line
    (``pmform keys``), after the limits that hold across keys."""
    lines = [f"# limits: agents.count <= {MAX_AGENTS}; complete, cycle, path and star graphs "
             f"for at most {MAX_DENSE_GRAPH} agents (dense matrices; knn beyond); "
             f"at most {MAX_ITEMS} tables in a list section, and {MAX_ITEMS} circles and "
             f"{MAX_ITEMS} walls in all; "
             f"duration / dt <= {MAX_STEPS:.0e} steps; a recording of at most "
             f"{MAX_RECORDING_BYTES / 2**30:.0f} GiB; nesting at most {MAX_DEPTH} levels deep"]
    for section, keys in SCHEMA.items():
        lines.append(f"[{section}]")
        for name, key in keys.items():
            default = "(none)" if key.default is None else _short(key.default)
            lines.append(f"  {name:<20} {default:<22} {key.doc}; {key.expected}")
    for section, keys in LISTS.items():
        lines.append(f"[[{section}]]   (a list of tables: {shapes.get(section).summary})")
        for name, key in keys.items():
            default = "(required)" if key.default is MISSING else (
                "(none)" if key.default is None else _short(key.default))
            lines.append(f"  {name:<20} {default:<22} {key.doc}; {key.expected}")
    return "\n".join(lines)


def resolve(raw: dict, source: str) -> dict:
    data: dict[str, Any] = {}
    for section in raw:
        if section not in SCHEMA and section not in LISTS:
            hint = did_you_mean(section, [*SCHEMA, *LISTS])
            if not hint and isinstance(raw[section], list):
                hint = ("a list section of an obstacle shape not registered here? the Python "
                        "scenario or module that registers it must be imported first")
            raise ScenarioError(source, section, raw[section],
                                "one of the sections " + ", ".join([*SCHEMA, *LISTS]), hint)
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
        for name in ("positions", "velocities", "radius", "mass", "headings"):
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
        if value is MISSING:
            raise ScenarioError(source, f"{prefix}.{name}", "(missing)", key.expected)
        if value is None and key.default is not None:
            raise ScenarioError(source, f"{prefix}.{name}", None, key.expected,
                                "leave the key out for its default")
        if value is not None and not key.check(value):
            raise ScenarioError(source, f"{prefix}.{name}", value, key.expected)
        table[name] = _as_float(value) if isinstance(key.default, float) else value
    return table


def _as_float(value: Any) -> float | list[float] | None:
    """Numbers of a float-typed key as floats (one value or a per-agent list)."""
    if isinstance(value, list):
        return [float(v) for v in value]
    return None if value is None else float(value)


def did_you_mean(name: str, choices: Iterable[object]) -> str:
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
