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

A scenario may carry a :class:`pmform.sim.script.Script` (events, hooks, custom controllers:
code, not data), attached with :meth:`Scenario.with_script`. The data part is all that
``to_toml`` writes; its first line then names the file the script came from.

:meth:`Scenario.digest` is a run's identity (sweeps name their run folders by it): the data,
the version of pmform, and for a scenario from a Python file the code of that file and of
the modules it imports from its own folder.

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
import functools
import hashlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import tomli_w

from .. import version
from ..core.motion import Paths
from ..core.potentials import PotentialParams
from ..core.unicycle import UnicycleParams
from ..errors import ScenarioError
from .derive import derive
from .schema import LISTS, SCHEMA, check_depth, did_you_mean, resolve

if TYPE_CHECKING:  # hints only: the scenario layer does not import the simulation's
    from ..sim.script import Script


@dataclass(frozen=True, eq=False)
class Scenario:
    """A validated scenario. Build it with :meth:`from_dict`, :func:`load_scenario` or
    :meth:`with_overrides`; ``data`` is the resolved table (every default filled in).

    The derived arrays (``positions``, ``adjacency``, ``offsets``, ...) are computed once
    during validation and are what the simulation uses. ``obstacle_moving`` marks the
    obstacles with a ``velocity`` or a ``path``, whose motion is ``obstacle_paths`` (in index
    order; None when nothing moves). ``unicycle`` holds the robots' parameters and
    ``headings`` their initial headings (rad) when ``agents.model = "unicycle"``, None for
    point masses. ``script`` is the attached
    :class:`pmform.sim.script.Script`, or None.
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
    unicycle: UnicycleParams | None = field(repr=False, default=None)
    headings: np.ndarray | None = field(repr=False, default=None)
    script: Any = field(repr=False, default=None)

    def __repr__(self) -> str:
        """One short line, whatever the size of the arrays: source file, agents, control
        mode, obstacles, walls, goal (and the script's presence), e.g.
        ``<Scenario paper.toml: N=4, mode paper, 1 obstacle, 0 walls, goal (100, 100)>``."""
        name = Path(self.source).name or self.source
        if len(name) > 60:
            name = name[:28] + "..." + name[-29:]
        obstacles, walls = len(self.obstacle_radii), len(self.wall_radii)
        x, y = (float(v) for v in self.goal)
        mode = str(self.data["control"]["mode"])[:30]
        script = ", scripted" if self.script is not None else ""
        return (f"<Scenario {name}: N={self.n_agents}, mode {mode}, "
                f"{obstacles} obstacle{'' if obstacles == 1 else 's'}, "
                f"{walls} wall{'' if walls == 1 else 's'}, goal ({x:.6g}, {y:.6g}){script}>")

    @property
    def n_agents(self) -> int:
        return len(self.positions)

    @property
    def control_radius(self) -> np.ndarray:
        """The radius of the disc the controller steers around each agent's controlled
        point: the agent's radius, plus ``agents.lookahead`` for unicycle robots (whose body
        lies inside that disc around the point ahead, see :mod:`pmform.core.unicycle`)."""
        if self.unicycle is None:
            return self.radius
        return self.radius + self.unicycle.lookahead

    @property
    def walls(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """``(starts, ends, radii)`` of the walls, as the wall potentials take them, or None
        when there are none."""
        if len(self.wall_radii) == 0:
            return None
        return self.wall_starts, self.wall_ends, self.wall_radii

    @classmethod
    def from_dict(cls, raw: dict, source: str = "<scenario>", *,
                  script: Script | None = None) -> Scenario:
        """Validate a raw scenario table and fill in every default; attach ``script`` (a
        :class:`pmform.sim.script.Script`) if given.

        Raises
        ------
        ScenarioError
            On an unknown key, a wrong type, or an impossible value (in the script too).
        """
        if not isinstance(raw, dict):
            raise ScenarioError(source, "(top level)", raw, "a table of sections")
        check_depth(raw, source)
        data = resolve(raw, source)
        made = cls(data=data, source=source, **derive(data, source))
        return made if script is None else made.with_script(script)

    def with_overrides(self, overrides: dict[str, Any]) -> Scenario:
        """A copy with values replaced by dotted path, e.g. ``{"control.beta": 2.0}`` or
        ``{"obstacles.0.radius": 3}``; validated like a file. The script stays attached."""
        raw = copy.deepcopy(self.data)
        for path, value in overrides.items():
            _set_dotted(raw, path, value, self.source)
        return Scenario.from_dict(raw, self.source, script=self.script)

    def with_script(self, script: Script | None) -> Scenario:
        """A copy carrying ``script`` (a :class:`pmform.sim.script.Script`, or None to drop it),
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
        """A short hash of what makes the run: identical for identical runs, different when
        the data, pmform or the scenario's code changes. Sweeps name their run folders by it.

        It covers:

        - the resolved data (``to_toml`` without the comment lines);
        - the version of pmform (:data:`pmform.version.__version__`);
        - for a scenario whose ``source`` is a ``.py`` file, the bytes of that file and of
          every module it imports from its own folder, recursively (found by reading the
          import statements with :mod:`ast`, never by running anything; see
          :func:`local_modules`), each named relative to that folder;
        - for a scenario with a script, the script file's resolved path and the script's
          summary.

        Paths are resolved, so the same file typed differently (``./a/../x.py``) gives the
        same digest. The code is read when the digest is taken (a sweep takes it while
        planning, right after loading the scenario), not when the scenario was loaded.

        Returns
        -------
        str
            The first 16 hexadecimal digits of a SHA-256.
        """
        text = tomli_w.dumps(_without_none(self.data)) + f"\n# pmform {version.__version__}"
        source = Path(self.source)
        is_file = _is_file(source)
        if self.script is not None:
            where = str(source.resolve()) if is_file else self.source
            text += f"\n# script {where} ({self.script.summary()})"
        digest = hashlib.sha256(text.encode())
        if is_file and source.suffix == ".py":
            file = source.resolve()
            for path in local_modules(file):
                code = _read(path)
                name = path.relative_to(file.parent).as_posix()
                digest.update(f"\n# code {name} {len(code)}\n".encode())
                digest.update(code)
        return digest.hexdigest()[:16]


def local_modules(file: str | Path) -> list[Path]:
    """A Python file and the modules it imports from its own folder, recursively, without
    running any of them.

    Every ``import x`` and ``from x import y`` in the file (at any depth: also inside
    functions) is resolved against the file's folder as Python's path finder would: ``x`` is
    a package when ``x/__init__.py`` exists beside the file, a module when ``x.py`` does, and
    a namespace folder when only ``x/`` does; ``import x.y`` also takes ``x/y.py`` (or
    ``x/y/__init__.py``), ``from x import y`` takes ``x/y.py`` when ``y`` is a submodule, and
    relative imports (``from . import y`` in ``x/__init__.py``) resolve inside the package.
    The modules found are read the same way. Names with nothing beside the file (``numpy``,
    ``pmform``, ``math``) are left out.

    Parameters
    ----------
    file : str or Path
        The Python file.

    Returns
    -------
    list of Path
        ``file`` first, then the modules found, by path; each at most once, also when the
        imports go round in a cycle. A file that cannot be read or parsed as Python imports
        nothing.
    """
    file = Path(file)
    root = file.parent
    found: dict[Path, None] = {}
    todo = [file]
    while todo:
        path = todo.pop()
        if path in found:
            continue
        found[path] = None
        package = path.relative_to(root).parts[:-1]
        for level, module, names in _imports(_read(path)):
            if level > len(package) + 1:
                continue  # beyond the folder: not one of its modules
            within = package[:len(package) - level + 1] if level else ()
            base = tuple(part for part in (*within, *module.split(".")) if part)
            for parts in [base, *((*base, name) for name in names if name != "*")]:
                todo.extend(_module_files(root, parts))
    first, *rest = found
    return [first, *sorted(rest)]


def _module_files(root: Path, parts: tuple[str, ...]) -> list[Path]:
    """The files under ``root`` that importing the dotted name ``parts`` executes (its
    packages' ``__init__.py`` and the module itself); empty when it is not under ``root``."""
    files, folder = [], root
    for part in parts:
        if not part.isidentifier():
            break
        init, module = folder / part / "__init__.py", folder / f"{part}.py"
        if _is_file(init):
            files.append(init)
        elif _is_file(module):
            files.append(module)
            break
        elif not _is_dir(folder / part):
            break
        folder = folder / part
    return files


@functools.lru_cache(maxsize=256)
def _imports(code: bytes) -> tuple[tuple[int, str, tuple[str, ...]], ...]:
    """``(level, module, names)`` of every import statement of ``code``: ``import a.b`` is
    ``(0, "a.b", ())``, ``from ..m import x, y`` is ``(2, "m", ("x", "y"))``; nothing when
    ``code`` is not Python. Cached by the code itself, so a sweep parses each file once."""
    try:
        tree = ast.parse(code)
    except (SyntaxError, ValueError, RecursionError, MemoryError):
        return ()
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(0, alias.name, ()) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            found.append((node.level, node.module or "",
                          tuple(alias.name for alias in node.names)))
    return tuple(found)


def _read(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError:
        return b""


def _is_file(path: Path) -> bool:
    """``path.is_file()``, False also for names the system refuses (too long, say)."""
    try:
        return path.is_file()
    except (OSError, ValueError):
        return False


def _is_dir(path: Path) -> bool:
    """``path.is_dir()``, False also for names the system refuses."""
    try:
        return path.is_dir()
    except (OSError, ValueError):
        return False


def _without_none(value: Any) -> Any:
    """TOML has no null: keys left unset are simply absent from the file."""
    if isinstance(value, dict):
        return {k: _without_none(v) for k, v in value.items() if v is not None}
    if isinstance(value, list):
        return [_without_none(v) for v in value]
    return value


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
