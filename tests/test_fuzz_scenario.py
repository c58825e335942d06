"""Fuzzing of scenario input: damaged input is loaded or refused with a ScenarioError, quickly.

Property: whatever a scenario table or file holds, ``Scenario.from_dict``,
``Scenario.with_overrides`` and ``load_scenario`` either return a :class:`pmform.Scenario` or
raise :class:`pmform.ScenarioError`; never another exception (TypeError, RecursionError,
MemoryError, OverflowError, ...). A scenario that loads holds finite numbers only (inf means
"no limit" in ``control.accel_limit`` alone) and loads again, unchanged, from the TOML it
writes (``Scenario.to_toml``, as into every run). Every example must finish within the
profile's deadline and within :data:`TIME_LIMIT` seconds of wall time, with at most
:data:`MEMORY_HEADROOM` bytes of extra address space: a value such as
``agents.count = 10**9`` must be refused at once, not allocated.

The inputs start from the bundled scenarios (``scenarios/paper.toml``, ``cluttered.toml``
and ``ring.toml``):

* tables: their resolved data (unset keys dropped, as the TOML writer drops them) with one to
  four mutations: a known, misspelled or random dotted key set to a value from a rich
  strategy (huge and negative integers, inf, nan, 1e308, 5e-324, strings, booleans, None,
  lists, tables, lists and tables nested up to 60 deep and a few far deeper, values like the
  key's own with one item changed or the length changed), a key or a section deleted, a
  section replaced by something that is not a table;
* overrides: the same keys and values through ``Scenario.with_overrides``;
* files: the bytes of the TOML files truncated, with bits flipped, bytes replaced, deleted or
  inserted (TOML tokens too, some repeated thousands of times).

The default profile ``ci`` (tests/conftest.py) is small and derandomized. The long search::

    python -m pytest tests/test_fuzz_scenario.py --hypothesis-profile=long

(``--hypothesis-seed=N`` changes its examples.)
"""

import contextlib
import copy
import math
import signal
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

import pmform
from pmform import Scenario, ScenarioError
from pmform.core.formation import FORMATION_SHAPES
from pmform.core.graph import GRAPH_KINDS
from pmform.scenario import LISTS, SCHEMA

try:
    import resource
except ImportError:  # Windows: no memory bound there
    resource = None

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
BASE_FILES = ("paper.toml", "cluttered.toml", "ring.toml")
BYTE_FILES = ("paper.toml", "cluttered.toml")

TIME_LIMIT = 5.0
"""Seconds of wall time that one load may take, whatever the profile's deadline."""

MEMORY_HEADROOM = 1 << 30
"""Bytes of address space one load may add (on Linux); beyond it, allocation fails."""


def _drop_none(value):
    """The resolved data as a TOML file would hold it: TOML has no null."""
    if isinstance(value, dict):
        return {k: _drop_none(v) for k, v in value.items() if v is not None}
    if isinstance(value, list):
        return [_drop_none(v) for v in value]
    return value


BASES = {name: _drop_none(pmform.load_scenario(SCENARIOS / name).data) for name in BASE_FILES}
PAPER = pmform.load_scenario(SCENARIOS / "paper.toml")


# ----------------------------------------------------------------------------- time and memory

class TooSlow(AssertionError):
    """A load ran past :data:`TIME_LIMIT`."""


def _on_alarm(signum, frame):
    raise TooSlow(f"still running after {TIME_LIMIT} s")


def _address_space() -> int | None:
    try:
        text = Path("/proc/self/status").read_text()
    except OSError:
        return None
    for line in text.splitlines():
        if line.startswith("VmSize:"):
            return int(line.split()[1]) * 1024
    return None


@contextlib.contextmanager
def _bounded():
    """Interrupt the block after TIME_LIMIT s; let it allocate at most MEMORY_HEADROOM more."""
    limits = None
    used = _address_space() if resource is not None else None
    if used is not None:
        limits = resource.getrlimit(resource.RLIMIT_AS)
        cap = used + MEMORY_HEADROOM
        if limits[1] != resource.RLIM_INFINITY:
            cap = min(cap, limits[1])
        resource.setrlimit(resource.RLIMIT_AS, (cap, limits[1]))
    alarm = hasattr(signal, "setitimer")
    if alarm:
        previous = signal.signal(signal.SIGALRM, _on_alarm)
        signal.setitimer(signal.ITIMER_REAL, TIME_LIMIT)
    try:
        yield
    finally:
        if alarm:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, previous)
        if limits is not None:
            resource.setrlimit(resource.RLIMIT_AS, limits)


def load_or_refuse(load):
    """Call ``load()``: it must return a Scenario (checked with :func:`check_loaded`) or raise
    a ScenarioError (anything else propagates), within TIME_LIMIT seconds."""
    start = time.perf_counter()
    with _bounded():
        try:
            made = load()
        except ScenarioError as exc:
            made = exc
    elapsed = time.perf_counter() - start
    assert elapsed < TIME_LIMIT, f"took {elapsed:.2f} s (limit {TIME_LIMIT} s)"
    if isinstance(made, ScenarioError):
        assert str(made).startswith(made.source)
    else:
        check_loaded(made)
    return made


INFINITE_ALLOWED = {"control.accel_limit"}
"""The keys where inf means something (no limit); everywhere else it is refused."""


def _floats(value, path=""):
    if isinstance(value, dict):
        for name, child in value.items():
            yield from _floats(child, f"{path}.{name}" if path else name)
    elif isinstance(value, list):
        for i, child in enumerate(value):
            yield from _floats(child, f"{path}.{i}")
    elif isinstance(value, float):
        yield path, value


def check_loaded(sc):
    """What a loaded scenario must be: finite numbers (but in INFINITE_ALLOWED), and written
    to TOML (as into every run) it loads again to the same scenario."""
    assert isinstance(sc, Scenario)
    for path, x in _floats(sc.data):
        assert math.isfinite(x) or path in INFINITE_ALLOWED, f"accepted {path} = {x}"
    with _bounded():
        again = Scenario.from_dict(tomllib.loads(sc.to_toml()), "scenario.toml")
    path, was, now = _difference(sc.data, again.data)
    assert path is None, f"{path} = {was!r} loads back from to_toml() as {now!r}"


def _difference(a, b, path="(top level)"):
    """The first dotted path where ``a`` and ``b`` differ, with both values, or Nones."""
    if isinstance(a, dict) and isinstance(b, dict):
        for name in {*a, *b}:
            found = _difference(a.get(name), b.get(name),
                                name if path == "(top level)" else f"{path}.{name}")
            if found[0] is not None:
                return found
    elif isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            found = _difference(x, y, f"{path}.{i}")
            if found[0] is not None:
                return found
    elif a != b or type(a) is not type(b):
        return path, a, b
    return None, None, None


# ----------------------------------------------------------------------------- values

_WORDS = sorted({*GRAPH_KINDS, *FORMATION_SHAPES, "none", "adjacency", "edges", "paper",
                 "blended", "gaussian", "classical", "", " ", "inf", "nan", "1.0", "true", "0",
                 "-1", "é", "\x00", "x" * 10_000})
_SPECIAL_FLOATS = [math.inf, -math.inf, math.nan, 1e308, -1e308, 1.7976931348623157e308,
                   5e-324, -5e-324, 1e-300, 0.0, -0.0, 1e16, 0.1]
_SPECIAL_INTS = [0, -1, 1, 2, 3, 2**31, 2**53 + 1, 2**63, 2**64, 10**6, 100_000, 10**9,
                 10**18, 10**308, 10**400, -(10**400), 10**4000]

ints = st.one_of(st.integers(-3, 12), st.integers(), st.sampled_from(_SPECIAL_INTS))
floats = st.one_of(st.floats(-200, 200), st.floats(), st.sampled_from(_SPECIAL_FLOATS))
numbers = st.one_of(ints, floats)
sizes = st.sampled_from([0, 50, 2000, 10**4, 10**5, 10**6, 10**9, 2**63, 10**400])
"""Counts, indices and lengths that are too large to allocate, or to loop over."""
strings = st.one_of(st.text(max_size=12), st.sampled_from(_WORDS))
scalars = st.one_of(numbers, strings, st.booleans(), st.none())


@dataclass(frozen=True)
class Deep:
    """A value nested ``depth`` lists (or one-key tables) deep around ``leaf``, built when the
    mutation is applied: a short repr in Hypothesis' report however deep it is."""

    depth: int
    leaf: object = 1.0
    table: bool = False

    def build(self):
        value = self.leaf
        for _ in range(self.depth):
            value = {"a": value} if self.table else [value]
        return value


def built(value):
    return value.build() if isinstance(value, Deep) else value


nested = st.builds(Deep, st.one_of(st.integers(1, 60), st.sampled_from([64, 65, 600, 1500])),
                   scalars, st.booleans())
pairs = st.lists(st.lists(numbers, min_size=1, max_size=3), max_size=10)
good_pairs = st.lists(st.lists(st.floats(-50, 50), min_size=2, max_size=2), min_size=1,
                      max_size=10)
matrices = st.integers(0, 9).flatmap(
    lambda n: st.lists(st.lists(numbers, min_size=n, max_size=n), min_size=n, max_size=n))
waypoints = st.lists(st.lists(numbers, min_size=3, max_size=3), max_size=5)
obstacle_tables = st.fixed_dictionaries(
    {"x": numbers, "y": numbers, "radius": numbers},
    optional={"velocity": pairs.map(lambda p: p[0] if p else []), "path": waypoints})
wall_tables = st.fixed_dictionaries({"a": good_pairs.map(lambda p: p[0]),
                                     "b": good_pairs.map(lambda p: p[0])},
                                    optional={"radius": numbers})
trees = st.recursive(scalars, lambda inner: st.lists(inner, max_size=4)
                     | st.dictionaries(st.text(max_size=6), inner, max_size=3), max_leaves=12)
per_agent = st.lists(st.one_of(st.floats(0.1, 3), numbers), min_size=1, max_size=10)

values = st.one_of(
    scalars, nested, pairs, good_pairs, matrices, waypoints, obstacle_tables, wall_tables, trees,
    per_agent, st.lists(numbers, max_size=12), st.lists(scalars, max_size=6),
    st.lists(obstacle_tables, max_size=3), st.lists(wall_tables, max_size=3))
non_tables = values.filter(lambda v: not isinstance(v, dict))


# ----------------------------------------------------------------------------- keys

def _paths(value, prefix=()):
    """``(dotted path, value)`` of everything inside a table: sections, keys, list elements."""
    if isinstance(value, dict):
        items = value.items()
    elif isinstance(value, list):
        items = ((str(i), v) for i, v in enumerate(value))
    else:
        return
    for name, child in items:
        path = (*prefix, name)
        yield ".".join(path), child
        yield from _paths(child, path)


EXAMPLES = {f"{section}.{name}": key.default for section, keys in SCHEMA.items()
            for name, key in keys.items() if key.default is not None}
"""A typical value of every key (its default, else one from the bundled files or made up):
the mutations start from these more often than from nothing."""
EXAMPLES.update({
    "agents.velocities": [[0.0, 0.0]] * 4, "graph.directed": True,
    "graph.adjacency": [[0, 1, 1, 1], [1, 0, 1, 1], [1, 1, 0, 1], [1, 1, 1, 0]],
    "graph.edges": [[0, 1], [1, 2, 0.5], [2, 3], [3, 0]],
    "formation.offsets": [[0.0, 0.0], [4.0, 0.0], [0.0, 4.0], [4.0, 4.0]],
    **{f"obstacles.{j}.{name}": value for j in (0, 1) for name, value in
       [("x", 30.0), ("y", 20.0), ("radius", 2.0), ("velocity", [1.0, -0.5]),
        ("path", [[1.0, 30.0, 25.0], [5.0, 40.0, 25.0]])]},
    **{f"walls.{j}.{name}": value for j in (0, 1) for name, value in
       [("a", [30.0, 0.0]), ("b", [30.0, 10.0]), ("radius", 0.5)]},
})
for _base in BASES.values():
    for _path, _value in _paths(_base):
        EXAMPLES.setdefault(_path, _value)
KNOWN_PATHS = sorted({*EXAMPLES, *SCHEMA, *LISTS})


@st.composite
def misspelled(draw, path):
    """``path`` with one character dropped, doubled, swapped, changed or upper-cased."""
    i = draw(st.integers(0, len(path) - 1))
    how = draw(st.sampled_from(["drop", "double", "swap", "change", "upper"]))
    if how == "drop":
        return path[:i] + path[i + 1:]
    if how == "double":
        return path[:i] + path[i] + path[i:]
    if how == "swap":
        return path[:i] + path[i + 1:i + 2] + path[i] + path[i + 2:]
    if how == "change":
        return path[:i] + draw(st.sampled_from("._ -0aeZ")) + path[i + 1:]
    return path[:i] + path[i:].upper()


schema_keys = st.sampled_from(sorted(
    {f"{section}.{key}" for section, keys in SCHEMA.items() for key in keys}
    | {f"{section}.{j}.{key}" for section, keys in LISTS.items() for key in keys for j in (0, 1)}))
dotted_keys = st.one_of(
    *[schema_keys] * 6, st.sampled_from(KNOWN_PATHS), st.sampled_from(KNOWN_PATHS),
    st.sampled_from(KNOWN_PATHS).flatmap(misspelled),
    st.lists(st.one_of(st.text(max_size=8), st.integers(0, 12).map(str)), min_size=1,
             max_size=4).map(".".join))
sections = st.one_of(st.sampled_from([*SCHEMA, *LISTS]), st.text(max_size=10))


def _tweaked(example, seed: int, new):
    """``example`` with one leaf (chosen by ``seed``) replaced by ``new``."""
    if isinstance(example, list) and example:
        i = seed % len(example)
        return [*example[:i], _tweaked(example[i], seed // len(example), new),
                *example[i + 1:]]
    return new


def _resized(example, n: int):
    """A list ``example`` cut or repeated to ``n`` items."""
    if not isinstance(example, list):
        return [example] * n
    return (example * n)[:n] if example else [0.0] * n


def like(example):
    """Values shaped like ``example``, good ones and bad ones."""
    shaped = [values, st.none()]
    if isinstance(example, (int, float)) and not isinstance(example, bool):
        shaped += [numbers, numbers, per_agent, sizes]
    if isinstance(example, list):
        shaped += [st.builds(_tweaked, st.just(example), st.integers(0, 1000), values),
                   st.builds(_tweaked, st.just(example), st.integers(0, 1000), numbers),
                   st.builds(_resized, st.just(example), st.integers(0, 12))]
    return st.one_of(shaped)


@st.composite
def assignments(draw):
    """A ``(dotted key, value)`` pair; known keys get values like theirs more often."""
    key = draw(dotted_keys)
    return key, draw(like(EXAMPLES[key]) if key in EXAMPLES else values)


# ----------------------------------------------------------------------------- mutations

def _child(where, part):
    if isinstance(where, dict):
        return where.get(part)
    if isinstance(where, list) and part.isdigit() and int(part) < len(where):
        return where[int(part)]
    return None


def _assign(where, part, value):
    if isinstance(where, dict):
        where[part] = value
    elif part.isdigit() and int(part) < len(where):
        where[int(part)] = value
    else:
        where.append(value)


def mutate(table: dict, mutations) -> dict:
    """A copy of ``table`` with the mutations applied (missing tables on the way made up)."""
    table = copy.deepcopy(table)
    for op, key, *value in mutations:
        parts = key.split(".")
        if op == "set":
            where = table
            for part in parts[:-1]:
                child = _child(where, part)
                if not isinstance(child, (dict, list)):
                    child = {}
                    _assign(where, part, child)
                where = child
            _assign(where, parts[-1], built(value[0]))
        elif op == "delete":
            where = table
            for part in parts[:-1]:
                where = _child(where, part)
            if isinstance(where, dict):
                where.pop(parts[-1], None)
            elif isinstance(where, list) and _child(where, parts[-1]) is not None:
                del where[int(parts[-1])]
        elif op == "delete section":
            table.pop(key, None)
        else:  # "replace section"
            table[key] = built(value[0])
    return table


mutations = st.lists(st.one_of(
    assignments().map(lambda kv: ("set", *kv)),
    assignments().map(lambda kv: ("set", *kv)),
    st.tuples(st.just("delete"), dotted_keys),
    st.tuples(st.just("delete section"), sections),
    st.tuples(st.just("replace section"), sections, non_tables)), min_size=1, max_size=4)


# ----------------------------------------------------------------------------- byte damage

_TOKENS = [b"[", b"]", b"{", b"}", b'"', b"'", b'"""', b"=", b",", b".", b"#", b"\n", b"\r",
           b"\\", b"-", b"+", b"e", b"9", b"0x", b"inf", b"nan", b"\x00", b"\xff", b"\xef\xbb\xbf",
           b"1979-05-27T07:32:00Z", b"[[obstacles]]\n", b"[agents]\n", b"a.b.c = 1\n",
           b"x = [", b"x = {a = "]

edits = st.lists(st.one_of(
    st.tuples(st.just("truncate"), st.integers(0, 10_000)),
    st.tuples(st.just("flip"), st.integers(0, 10_000), st.integers(0, 7)),
    st.tuples(st.just("replace"), st.integers(0, 10_000), st.integers(0, 255)),
    st.tuples(st.just("delete"), st.integers(0, 10_000), st.integers(1, 16)),
    st.tuples(st.just("insert"), st.integers(0, 10_000), st.binary(min_size=1, max_size=8)),
    st.tuples(st.just("insert"), st.integers(0, 10_000),
              st.builds(lambda token, n: token * n, st.sampled_from(_TOKENS),
                        st.one_of(st.integers(1, 4), st.sampled_from([100, 1000, 5000]))))),
    min_size=1, max_size=6)


def damage(text: bytes, edits) -> bytes:
    """``text`` with the edits applied in turn (positions taken modulo its length + 1)."""
    data = bytearray(text)
    for op, at, *arg in edits:
        at %= len(data) + 1
        if op == "truncate":
            del data[at:]
        elif op == "insert":
            data[at:at] = arg[0]
        elif op == "delete":
            del data[at:at + arg[0]]
        elif at < len(data):
            data[at] = data[at] ^ (1 << arg[0]) if op == "flip" else arg[0]
    return bytes(data)


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    """A folder for the damaged files (module-scoped: @given tests take no tmp_path)."""
    return tmp_path_factory.mktemp("fuzz")


# ----------------------------------------------------------------------------- tests

def test_starting_points_are_valid_and_mutations_apply():
    for name, base in BASES.items():
        assert isinstance(Scenario.from_dict(copy.deepcopy(base), name), Scenario)
    table = mutate(BASES["paper.toml"], [("set", "agents.count", 7), ("delete", "goal.x"),
                                         ("set", "obstacles.0.radius", -1),
                                         ("set", "new.key.deep", 1)])
    assert table["agents"]["count"] == 7 and "x" not in table["goal"]
    assert table["obstacles"][0]["radius"] == -1 and table["new"] == {"key": {"deep": 1}}
    assert BASES["paper.toml"]["agents"]["count"] == 4
    assert damage(b"abc", [("flip", 1, 0), ("insert", 3, b"[["), ("truncate", 4)]) == b"acc["


KNOWN_BAD_TABLES = {
    # Inputs the fuzzing found, kept so that they stay fixed (paper.toml, then the mutations).
    "radius list": [("set", "agents.radius", [1.0, 1.0, 1.0, 1.0])],
    "mass list": [("set", "agents.mass", [1.0, 2.0, 1.0, 1.0])],
    "count None": [("set", "agents.count", None)],
    "dt None": [("set", "simulation.dt", None)],
    "control_period None": [("set", "simulation.control_period", None)],
    "max_speed None": [("set", "control.max_speed", None)],
    "rotation None": [("set", "formation.rotation", None)],
    "count 10**9": [("set", "agents.count", 10**9)],
    "count 2**63": [("set", "agents.count", 2**63)],
    "count 10**5 at random": [("set", "agents.count", 10**5), ("delete", "agents.positions"),
                              ("set", "agents.box", [0.0, 0.0, 1e4, 1e4])],
    "10**4 agents placed": [("set", "agents.count", 10**4), ("set", "agents.leader", "none"),
                            ("set", "graph.kind", "knn"), ("set", "formation.shape", "grid"),
                            ("delete", "formation.size"),
                            ("set", "agents.positions", [[3.0 * (i % 100) - 1e3,
                                                          3.0 * (i // 100) - 1e3]
                                                         for i in range(10**4)])],
    "box None": [("set", "agents.box", None)],
    "box 1e308": [("delete", "agents.positions"),
                  ("set", "agents.box", [-1e308, -1e308, 1e308, 1e308])],
    "positions 1500 deep": [("set", "agents.positions", Deep(1500))],
    "goal.x 10**400": [("set", "goal.x", 10**400)],
    "positions 10**400": [("set", "agents.positions.0.0", 10**400)],
    "dt 5e-324": [("set", "simulation.dt", 5e-324)],
    "alpha inf": [("set", "control.alpha", math.inf)],
}

KNOWN_BAD_FILES = {
    # paper.toml with one text replaced.
    "arrays 3000 deep": (b"dt = 0.01", b"dt = " + b"[" * 3000),
    "inline tables 2000 deep": (b"dt = 0.01", b"dt = " + b"{a = " * 2000 + b"1" + b"}" * 2000),
    "integer of 5000 digits": (b"seed = 0", b"seed = " + b"9" * 5000),
}


@pytest.mark.parametrize("name", KNOWN_BAD_TABLES)
def test_known_bad_table_is_refused(name):
    table = mutate(BASES["paper.toml"], KNOWN_BAD_TABLES[name])
    load_or_refuse(lambda: Scenario.from_dict(table, "fuzz"))


@pytest.mark.parametrize("name", KNOWN_BAD_FILES)
def test_known_bad_file_is_refused(scratch, name):
    old, new = KNOWN_BAD_FILES[name]
    path = scratch / "known.toml"
    path.write_bytes((SCENARIOS / "paper.toml").read_bytes().replace(old, new, 1))
    load_or_refuse(lambda: pmform.load_scenario(path))


@given(base=st.sampled_from(BASE_FILES), mutations=mutations)
def test_mutated_table_loads_or_raises_scenario_error(base, mutations):
    table = mutate(BASES[base], mutations)
    load_or_refuse(lambda: Scenario.from_dict(table, "fuzz"))


@given(overrides=st.lists(assignments(), min_size=1, max_size=4).map(dict))
def test_overrides_load_or_raise_scenario_error(overrides):
    overrides = {key: built(value) for key, value in overrides.items()}
    load_or_refuse(lambda: PAPER.with_overrides(overrides))


@given(name=st.sampled_from(BYTE_FILES), edits=edits)
def test_damaged_file_loads_or_raises_scenario_error(scratch, name, edits):
    path = scratch / name
    path.write_bytes(damage((SCENARIOS / name).read_bytes(), edits))
    load_or_refuse(lambda: pmform.load_scenario(path))
