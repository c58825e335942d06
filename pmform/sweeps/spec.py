"""What a sweep varies: :class:`SweepSpec` (grid, zip, random samples, seeds over dotted
paths), the planned :class:`Run` s, and the sweep file format (:func:`load_sweep`)."""

from __future__ import annotations

import itertools
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import tomli_w

from ..errors import SweepError
from ..scenario import (
    SCHEMA,
    Scenario,
    ScenarioError,
    check_depth,
    parse_override,
)

if TYPE_CHECKING:

    pass


SEED = "simulation.seed"


_FILE_KEYS = ("scenario", "out", "seeds", "grid", "zip", "random", "set")


_RESERVED_RANDOM = ("samples", "seed")


@dataclass(frozen=True)
class Run:
    """One planned run.

    Attributes
    ----------
    run_id : str
        The digest of the resolved scenario; also the name of the run's folder.
    params : dict
        The swept values by dotted path, in column order.
    scenario : Scenario
        The resolved scenario of the run.
    """

    run_id: str
    params: dict
    scenario: Scenario


@dataclass(frozen=True)
class SweepSpec:
    """What a sweep varies. Validated on construction.

    Parameters
    ----------
    grid : dict of str to list
        Every combination of these values (first path outermost).
    zipped : dict of str to list
        Lists of one length, taken together one row at a time.
    ranges : dict of str to [low, high]
        Bounds of ``samples`` seeded random points, uniform in each range; integers for
        keys whose default is an integer (``agents.count``), floats otherwise.
    samples : int
        Number of random points (required with ``ranges``).
    sample_seed : int
        Seed of the random points.
    seeds : int or list of int, optional
        Values of ``simulation.seed``: ``N`` means ``0 .. N-1``. The seed changes the random
        initial positions, so it only matters when the scenario uses ``agents.box`` instead
        of explicit ``agents.positions``.
    overrides : dict
        Fixed overrides applied to every run (like ``--set``).
    source : str
        Where the spec came from, named in errors.

    Raises
    ------
    SweepError
        On an empty list, zipped lists of different lengths, a malformed range, a path swept
        twice, or a bad ``samples`` / ``seeds``.
    """

    grid: dict[str, list] = field(default_factory=dict)
    zipped: dict[str, list] = field(default_factory=dict)
    ranges: dict[str, list] = field(default_factory=dict)
    samples: int = 0
    sample_seed: int = 0
    seeds: int | list[int] | None = None
    overrides: dict[str, Any] = field(default_factory=dict)
    source: str = "<sweep>"

    def __post_init__(self) -> None:
        for table, values in (("grid", self.grid), ("zip", self.zipped)):
            for path, options in values.items():
                if not isinstance(options, list) or not options:
                    raise SweepError(self.source, f"[{table}] {path}", options,
                                     "a non-empty list of values")
        lengths = {len(v) for v in self.zipped.values()}
        if len(lengths) > 1:
            raise SweepError(self.source, "[zip]", {k: len(v) for k, v in
                                                    self.zipped.items()},
                             "lists of one length")
        for path, bounds in self.ranges.items():
            _check_range(path, bounds, self.source)
        if not _is_int(self.samples) or self.samples < 0 or (self.samples > 0) != bool(
                self.ranges):
            raise SweepError(self.source, "[random] samples", self.samples,
                             "an integer >= 1 together with ranges (and only then)")
        if not _is_int(self.sample_seed) or self.sample_seed < 0:
            raise SweepError(self.source, "[random] seed", self.sample_seed,
                             "an integer >= 0")
        seeds = self.seed_values
        if seeds is not None and (not seeds or not all(_is_int(s) and s >= 0 for s in seeds)):
            raise SweepError(self.source, "seeds", self.seeds,
                             "an integer >= 1 or a non-empty list of integers >= 0")
        swept = self.paths + list(self.overrides)
        twice = sorted({p for p in swept if swept.count(p) > 1})
        if twice:
            raise SweepError(self.source, twice[0], "(several places)",
                             "a path in only one of grid, zip, random, seeds and set")

    @property
    def seed_values(self) -> list[int] | None:
        """The values of ``simulation.seed``, or None when the seed is not swept."""
        if self.seeds is None:
            return None
        if _is_int(self.seeds) and self.seeds >= 1:
            return list(range(self.seeds))
        return self.seeds if isinstance(self.seeds, list) else []

    @property
    def paths(self) -> list[str]:
        """The swept dotted paths, in column order."""
        return [*self.grid, *self.zipped, *self.ranges] + ([SEED] if self.seed_values else [])

    def points(self) -> list[dict[str, Any]]:
        """The swept values of every run, in order (seeds innermost)."""
        grid = [dict(zip(self.grid, combo, strict=True))
                for combo in itertools.product(*self.grid.values())]
        zipped = [dict(zip(self.zipped, row, strict=True))
                  for row in zip(*self.zipped.values(), strict=True)] or [{}]
        seeds = [{SEED: s} for s in self.seed_values or []] or [{}]
        return [{**g, **z, **r, **s}
                for g, z, r, s in itertools.product(grid, zipped, self._random_points(), seeds)]

    def _random_points(self) -> list[dict[str, Any]]:
        if not self.ranges:
            return [{}]
        rng = np.random.default_rng(self.sample_seed)
        columns = {}
        for path, (low, high) in self.ranges.items():
            if _integer_key(path):
                columns[path] = [int(v) for v in rng.integers(low, high, self.samples,
                                                              endpoint=True)]
            else:
                columns[path] = [float(v) for v in rng.uniform(low, high, self.samples)]
        return [dict(zip(columns, row, strict=True)) for row in zip(*columns.values(),
                                                                     strict=True)]

    def plan(self, base: Scenario) -> list[Run]:
        """The runs of this spec on ``base``, each validated; duplicates (same resolved
        scenario, same id) are run once.

        Raises
        ------
        ScenarioError
            Naming this spec's source, when a path is unknown or a value is invalid (this is
            scenario input: the value the spec gives a scenario key).
        """
        try:
            fixed = base.with_overrides(self.overrides) if self.overrides else base
            runs = {}
            for point in self.points():
                scenario = fixed.with_overrides(point)
                run_id = scenario.digest()
                runs.setdefault(run_id, Run(run_id, point, scenario))
        except ScenarioError as exc:
            raise ScenarioError(self.source, exc.path, exc.value, exc.expected,
                                exc.hint) from None
        return list(runs.values())

    def to_toml(self, scenario: str, out: str | None = None) -> str:
        """The spec as a sweep file on base scenario ``scenario`` (see :func:`load_sweep`)."""
        doc: dict[str, Any] = {"scenario": scenario}
        if out is not None:
            doc["out"] = out
        if self.seeds is not None:
            doc["seeds"] = self.seeds
        for table, values in (("set", self.overrides), ("grid", self.grid),
                              ("zip", self.zipped)):
            if values:
                doc[table] = values
        if self.ranges:
            doc["random"] = {"samples": self.samples, "seed": self.sample_seed, **self.ranges}
        return tomli_w.dumps(doc)


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _integer_key(path: str) -> bool:
    section, _, name = path.partition(".")
    key = SCHEMA.get(section, {}).get(name)
    return key is not None and _is_int(key.default)


def _check_range(path: str, bounds: Any, source: str) -> None:
    numbers = (isinstance(bounds, list) and len(bounds) == 2
               and all(isinstance(b, int | float) and not isinstance(b, bool)
                       and math.isfinite(b) for b in bounds))
    if not numbers or bounds[0] >= bounds[1]:
        raise SweepError(source, f"[random] {path}", bounds,
                         "[low, high], two finite numbers with low < high")
    if _integer_key(path) and not all(map(_is_int, bounds)):
        raise SweepError(source, f"[random] {path}", bounds,
                         "[low, high] integers (the key takes integers)")


def is_sweep_file(path: str | Path) -> bool:
    """Whether ``path`` is a sweep file (a TOML file with a top-level ``scenario`` path)
    rather than a scenario."""
    path = Path(path)
    if path.suffix != ".toml" or not path.is_file():
        return False
    try:
        return isinstance(tomllib.loads(path.read_text(encoding="utf-8")).get("scenario"), str)
    except (ValueError, RecursionError, OSError):  # not a readable TOML file: not a sweep
        return False


def load_sweep(path: str | Path) -> tuple[SweepSpec, Path, Path | None]:
    """Read a sweep file.

    A sweep file names the base scenario and holds the spec; paths in it are relative to
    the file::

        scenario = "paper_box.py"        # the base scenario (.toml or .py)
        out = "../runs/gains"            # optional output folder
        seeds = 10                       # or a list of seeds

        [set]                            # fixed overrides of every run
        "simulation.duration" = 100.0

        [grid]                           # every combination
        "control.alpha" = [0.5, 1.0, 2.0]
        "control.beta" = [0.5, 1.0, 2.0]

        [zip]                            # lists of one length, one row at a time
        [random]                         # samples = N, seed = S, "path" = [low, high]

    Dotted paths may be quoted (``"control.alpha" = ...``) or written as TOML dotted keys
    (``control.alpha = ...``); both mean the same.

    Returns
    -------
    spec : SweepSpec
    scenario : Path
        The base scenario file.
    out : Path or None
        The output folder, when the file names one.

    Raises
    ------
    SweepError
        When the file cannot be read, is not TOML, is nested too deeply, has an unknown key,
        a table that is not one, no ``scenario`` path, or a spec :class:`SweepSpec` refuses.
    """
    path = Path(path)
    source = str(path)
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:  # also TOMLDecodeError, UnicodeDecodeError
        raise SweepError(source, "(file)", path.name, f"a readable TOML file ({exc})"
                         ) from None
    except RecursionError:
        raise SweepError(source, "(file)", path.name, "TOML nested less deeply") from None
    try:
        check_depth(doc, source)
    except ScenarioError as exc:
        raise SweepError(source, exc.path, exc.value, exc.expected) from None
    for key in doc:
        if key not in _FILE_KEYS:
            raise SweepError(source, key, doc[key], "one of " + ", ".join(_FILE_KEYS))
    for key in ("grid", "zip", "random", "set"):
        if not isinstance(doc.get(key, {}), dict):
            raise SweepError(source, key, doc[key], "a table")
    if not isinstance(doc.get("scenario"), str):
        raise SweepError(source, "scenario", doc.get("scenario", "(missing)"),
                         "the path of the base scenario, relative to the sweep file")
    if not isinstance(doc.get("out", ""), str):
        raise SweepError(source, "out", doc["out"],
                         "the path of the output folder, relative to the sweep file")
    random = dict(doc.get("random", {}))
    reserved = {k: random.pop(k) for k in _RESERVED_RANDOM if k in random}
    spec = SweepSpec(grid=_flatten(doc.get("grid", {})), zipped=_flatten(doc.get("zip", {})),
                     ranges=_flatten(random), samples=reserved.get("samples", 0),
                     sample_seed=reserved.get("seed", 0), seeds=doc.get("seeds"),
                     overrides=_flatten(doc.get("set", {})), source=source)
    out = path.parent / doc["out"] if "out" in doc else None
    return spec, path.parent / doc["scenario"], out


def _flatten(table: dict, prefix: str = "") -> dict[str, Any]:
    flat = {}
    for key, value in table.items():
        if isinstance(value, dict):
            flat.update(_flatten(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat


def parse_values(text: str, source: str) -> tuple[str, list]:
    """Split ``key=v1,v2,...`` (the command line's ``--grid``, ``--zip``, ``--random``) into
    the dotted path and its list of values, each read as a TOML value (bare words are
    strings): ``control.alpha=0.5,1,2``, ``formation.shape=line,wedge``."""
    key, _ = parse_override(text, source)
    raw = text.partition("=")[2].strip()
    try:
        values = tomllib.loads(f"v = [{raw}]")["v"]
    except ValueError:  # not TOML: plain words
        return key, [parse_override(f"{key}={item}", source)[1] for item in raw.split(",")]
    except RecursionError:
        raise ScenarioError(source, key, raw, "values nested less deeply") from None
    check_depth(values, source, key)
    return key, values
