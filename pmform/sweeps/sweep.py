"""Batch sweeps: many runs of one base scenario over a parameter spec, in parallel, resumable.

A sweep is a base scenario and a :class:`SweepSpec`: parameters by dotted path (the same
overrides as ``--set``) taken as a full grid, as zipped lists, or as seeded random samples
from ranges, times ``seeds`` values of ``simulation.seed``. The runs are the product of the
blocks present::

    grid (every combination) x zip (one row at a time) x random samples x seeds

Each run is named by its id, the digest of its resolved scenario
(:meth:`pmform.Scenario.digest`: the data, pmform's version and, for a Python scenario, the
code of its file and of the modules it imports from its folder), and written to its own
folder by the sweep process under a temporary name renamed into place when complete. The
output folder holds::

    sweep.toml     the spec, rerunnable: pmform sweep OUT/sweep.toml
    base.toml      the resolved base scenario the spec applies to
    results.csv    one row per run: run id, parameters, simulation.seed, every metric, error
    summary.png    success rate, agent-obstacle contacts and time to goal over the parameters
    runs/<id>/     scenario.toml, metrics.json, contacts.csv (+ result.npz, trajectory.png,
                   metrics.png with full=True; + error.txt when the run raised)

The output folder must be new, empty, or a sweep folder pmform wrote (which is resumed); it
and its ``runs/`` carry pmform's marker (see :mod:`pmform.output.folders`), and anything else there
is refused before any run starts.

``results.csv`` is rebuilt from the run folders at the end of every sweep, so it can never
disagree with them. Running the same sweep again skips every run whose folder exists (a
changed script or helper module changes the ids, so those runs run again); a killed sweep
loses nothing that finished and leaves no half-written run folder. A run that raises is
recorded with status ``"error"`` and its error text, a diverged one with status
``"diverged"``; the sweep goes on and reports them at the end.

Bad input stops a sweep before any run, in one line: a bad spec, sweep file or option
(``--workers``, ``--dask``), an output folder another sweep is writing to, or attached code
that worker processes cannot receive is a :class:`~pmform.errors.SweepError`; a swept or
fixed value that the scenario refuses (an unknown key, ``control.beta = -1``) is a
:class:`~pmform.errors.ScenarioError` naming the spec's source.

Examples
--------
>>> import pmform
>>> spec = SweepSpec(grid={"control.alpha": [0.5, 1.0]}, seeds=2)
>>> runs = spec.plan(pmform.load_scenario(pmform.PAPER_SCENARIO))
>>> [run.params for run in runs]  # doctest: +NORMALIZE_WHITESPACE
[{'control.alpha': 0.5, 'simulation.seed': 0}, {'control.alpha': 0.5, 'simulation.seed': 1},
 {'control.alpha': 1.0, 'simulation.seed': 0}, {'control.alpha': 1.0, 'simulation.seed': 1}]
"""

from __future__ import annotations

import copy
import csv
import io
import itertools
import json
import math
import os
import pickle
import re
import shutil
import sys
import tempfile
import time
import tomllib
import traceback
import uuid
from collections.abc import Iterator
from concurrent.futures import Executor, as_completed
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import tomli_w
from tqdm import tqdm

from ..errors import SweepError
from ..output.folders import (
    MARKER,
    check_target,
    free_folder,
    make_folder,
    marker_bytes,
    write_file_atomic,
)
from ..scenario import (
    SCHEMA,
    Scenario,
    ScenarioError,
    check_depth,
    load_scenario,
    parse_override,
)
from ..sim import kernels
from ..sim.loop import simulate
from .executors import default_workers, open_executor

if TYPE_CHECKING:
    import argparse
    from collections.abc import Callable

    from matplotlib.axes import Axes
    from matplotlib.collections import PathCollection
    from matplotlib.image import AxesImage

SEED = "simulation.seed"
FAILED_STATUSES = ("diverged", "stalled", "error")  # as pmform run: exit code 1
SUMMARY_METRICS = (("success", "success rate", (0.0, 1.0)),  # (lower end, least upper end)
                   ("contacts", "mean agent-obstacle contacts", (0.0, 1.0)),
                   ("time_to_goal", "mean time to goal (s)", (None, None)))
_FILE_KEYS = ("scenario", "out", "seeds", "grid", "zip", "random", "set")
_RESERVED_RANDOM = ("samples", "seed")


# ----------------------------------------------------------------------------- the spec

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


# ----------------------------------------------------------------------------- sweep files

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


# ----------------------------------------------------------------------------- one run

def run_one(scenario: Scenario, full: bool = False) -> dict[str, bytes]:
    """Simulate one run and return the files of its folder by name (executed by workers).

    Parameters
    ----------
    scenario : Scenario
        The run's resolved scenario; its :meth:`~pmform.Scenario.digest` is the run id.
    full : bool
        Also write ``result.npz`` and the plots (else scenario, contacts and metrics only).

    Returns
    -------
    dict of str to bytes
        Any exception of the run is caught: the folder then holds ``scenario.toml``,
        ``metrics.json`` with ``status = "error"`` and the error text, and ``error.txt``
        with the traceback.
    """
    try:
        result = simulate(scenario)
        with tempfile.TemporaryDirectory(prefix="pmform-run-") as tmp:
            folder = result.save(Path(tmp) / "run", plots=full, arrays=full)
            return {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()}
    except Exception as exc:
        metrics = {"status": "error", "error": f"{type(exc).__name__}: {exc}"}
        files = {"scenario.toml": scenario.to_toml().encode(),
                 "metrics.json": (json.dumps(metrics, indent=2) + "\n").encode(),
                 "error.txt": traceback.format_exc().encode()}
        return {**files, MARKER: marker_bytes("run", files, scenario=scenario.digest())}


def _write_folder(folder: Path, files: dict[str, bytes]) -> None:
    """Write ``files`` into ``folder`` through a temporary name renamed into place."""
    tmp = folder.with_name(f".{folder.name}.tmp-{uuid.uuid4().hex[:8]}")
    tmp.mkdir()
    try:
        for name, data in files.items():
            (tmp / name).write_bytes(data)
        os.replace(tmp, folder)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)  # pmform's own temporary folder
        raise


def _write_file(path: Path, data: bytes) -> None:
    write_file_atomic(path, data)


# ----------------------------------------------------------------------------- the sweep

@dataclass
class Tally:
    """What one execution of a sweep did.

    Attributes
    ----------
    total, skipped, done : int
        Planned runs, runs already complete, runs completed now.
    failed : int
        Runs completed now that diverged, stalled or raised.
    lost : list of (Run, str)
        Runs the executor lost, with its error text; they have no folder.
    seconds : float
        Wall time of the execution.
    """

    total: int = 0
    skipped: int = 0
    done: int = 0
    failed: int = 0
    lost: list[tuple[Run, str]] = field(default_factory=list)
    seconds: float = 0.0


def sweep(base: Scenario | str | Path, spec: SweepSpec | None = None, *,
          grid: dict[str, list] | None = None, zipped: dict[str, list] | None = None,
          ranges: dict[str, list] | None = None, samples: int = 0, sample_seed: int = 0,
          seeds: int | list[int] | None = None, overrides: dict[str, Any] | None = None,
          out: str | Path = "runs/sweep", executor: Executor | None = None,
          workers: int | None = None, dask: str | None = None, full: bool = False,
          progress: bool = False) -> list[dict]:
    """Run a sweep and return its table (the rows of ``results.csv``).

    Parameters
    ----------
    base : Scenario, str or Path
        The base scenario, or its file.
    spec : SweepSpec, optional
        The spec; or give its parts: ``grid``, ``zipped``, ``ranges`` with ``samples`` and
        ``sample_seed``, ``seeds``, ``overrides`` (see :class:`SweepSpec`).
    out : str or Path
        Output folder (see the module docstring); runs already in it are skipped.
    executor : concurrent.futures.Executor, optional
        Where runs execute, e.g. ``dask.distributed.Client(...).get_executor()``; left
        running. Default: a pool opened with ``workers`` and ``dask``
        (:func:`pmform.sweeps.executors.open_executor`) and shut down at the end.
    full : bool
        Also write the arrays (``result.npz``) and plots of every run.
    progress : bool
        Show a progress bar (runs done, failed, ETA) on stderr.

    Returns
    -------
    list of dict
        One row per run, in plan order: ``run`` (the id), the swept parameters and
        ``simulation.seed``, every metric (``status`` first), ``error`` for runs that raised.

    Examples
    --------
    >>> rows = sweep("scenarios/paper.toml", grid={"control.beta": [1, 2]}, seeds=3,
    ...              out="runs/beta")                                   # doctest: +SKIP
    >>> sum(r["reached_goal"] for r in rows) / len(rows)                # doctest: +SKIP
    1.0
    """
    base = base if isinstance(base, Scenario) else load_scenario(base)
    spec = spec or SweepSpec(grid=grid or {}, zipped=zipped or {}, ranges=ranges or {},
                             samples=samples, sample_seed=sample_seed, seeds=seeds,
                             overrides=overrides or {})
    runs = spec.plan(base)
    rows, _ = execute(runs, spec, base, Path(out), executor=executor, workers=workers,
                      dask=dask, full=full, progress=progress)
    return rows


def execute(runs: list[Run], spec: SweepSpec, base: Scenario, out: Path, *,
            executor: Executor | None = None, workers: int | None = None,
            dask: str | None = None, full: bool = False,
            progress: bool = False) -> tuple[list[dict], Tally]:
    """Run the planned ``runs`` not yet complete in ``out``, then rebuild ``results.csv``
    and ``summary.png`` from the run folders (also when interrupted).

    Returns
    -------
    rows : list of dict
        The table, as :func:`sweep` returns it.
    tally : Tally
        Counts of this execution; ``tally.lost`` lists ``(run, error text)`` of runs the
        executor lost (a worker died, the cluster went away): they have no folder and run
        again next time.

    Raises
    ------
    OutputError
        When ``out`` is a place pmform refuses to write.
    SweepError
        When another sweep is writing to ``out``, local worker processes cannot receive the
        scenario's attached code, or Dask is asked for and not installed or not reachable.
    """
    folder = out / "runs"
    check_target(out, "sweep", source="sweep")
    tally = Tally(total=len(runs))
    started = time.perf_counter()
    pending = _incomplete(runs, folder)
    if executor is not None or not pending:
        pool = nullcontext(executor)
    else:  # opened before anything is written: a bad --dask leaves no folder behind
        if dask is None:
            _check_picklable(base)
            _load_kernels(base)
        pool = open_executor(min(workers or default_workers(), len(pending)), dask)
    with pool as chosen:
        make_folder(out, "sweep", source="sweep")
        make_folder(folder, "sweep-runs", source="sweep", field="runs folder")
        with _exclusive(out):
            _remove_stale(folder)
            _write_file(out / "base.toml", base.to_toml().encode())
            _write_file(out / "sweep.toml", spec.to_toml(_base_reference(base), ".").encode())
            pending = _incomplete(pending, folder)  # again, now that no one else writes
            tally.skipped = len(runs) - len(pending)
            try:
                if pending:
                    _submit_all(chosen, pending, folder, tally, full=full, progress=progress)
            finally:
                tally.seconds = time.perf_counter() - started
                rows = collect(runs, folder, spec.paths)
                _write_table(rows, out / "results.csv")
                plot_summary(rows, _plot_params(spec), out / "summary.png")
    return rows, tally


def _load_kernels(base: Scenario) -> None:
    """Simulate two control periods of the base scenario's data (without its script) here.

    Loading the compiled kernels of :mod:`pmform.sim.kernels` costs a process about 0.3 s.
    Local worker processes are forked from this one when the first run is submitted, so
    after this they start with the kernels loaded instead of each loading them."""
    data = copy.deepcopy(base.data)
    data["simulation"]["duration"] = 2 * data["simulation"]["control_period"]
    simulate(Scenario.from_dict(data))


def _submit_all(executor: Executor, runs: list[Run], folder: Path, tally: Tally, *,
                full: bool, progress: bool) -> None:
    futures = {executor.submit(run_one, run.scenario, full): run for run in runs}
    bar = tqdm(total=len(runs), unit="run", desc="sweep", disable=not progress,
               dynamic_ncols=True)
    try:
        for future in as_completed(futures):
            run = futures.pop(future)
            try:
                files = future.result()
            except Exception as exc:
                tally.lost.append((run, f"{type(exc).__name__}: {exc}"))
                continue
            _write_folder(folder / run.run_id, files)
            status = json.loads(files["metrics.json"])["status"]
            tally.done += 1
            tally.failed += status in FAILED_STATUSES
            bar.set_postfix_str(f"failed {tally.failed + len(tally.lost)}", refresh=False)
            bar.update()
    finally:
        for future in futures:
            future.cancel()
        bar.close()


def _base_reference(base: Scenario) -> str:
    """The base scenario as ``OUT/sweep.toml`` names it: ``base.toml`` (its resolved data,
    written beside), or for a scripted scenario its source file, since the script is code
    that ``base.toml`` cannot hold (the ``.py`` file that attaches it, when it came from
    one)."""
    return "base.toml" if base.script is None else str(Path(base.source).resolve())


def _check_picklable(scenario: Scenario) -> None:
    """Worker processes receive scenarios through pickle: a scenario whose attached code
    (a script's lambdas, say) cannot be pickled is bad input to the sweep (a
    :class:`~pmform.errors.SweepError`: the scenario itself runs with ``pmform run``), not a
    lost run."""
    try:
        pickle.dumps(scenario)
    except (pickle.PicklingError, AttributeError, TypeError) as exc:
        raise SweepError(scenario.source, "(attached code)", type(exc).__name__,
                         "code that worker processes can receive through pickle "
                         f"(module-level functions, no lambdas), or --dask ({exc})"
                         ) from None


def _incomplete(runs: list[Run], folder: Path) -> list[Run]:
    """The runs without a folder (a run folder only ever appears complete)."""
    complete = set(os.listdir(folder)) if folder.is_dir() else set()
    return [run for run in runs if run.run_id not in complete]


@contextmanager
def _exclusive(out: Path) -> Iterator[None]:
    """Hold a lock on ``out`` so that two sweeps never write one folder at once (the lock
    goes with the process, also when it is killed); a :class:`~pmform.errors.SweepError`
    when another sweep holds it."""
    try:
        import fcntl
    except ImportError:  # not POSIX: no lock
        yield
        return
    with open(out / ".lock", "w") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise SweepError(str(out), "--out", str(out),
                             "a folder no other sweep is writing to") from None
        yield


_STALE = re.compile(r"\..+\.tmp-[0-9a-f]{8}")


def _remove_stale(folder: Path) -> None:
    """Remove the temporary run folders (``.ID.tmp-XXXXXXXX``) a killed sweep left behind."""
    for entry in folder.iterdir():
        if _STALE.fullmatch(entry.name) and entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry, ignore_errors=True)


# ----------------------------------------------------------------------------- results

def collect(runs: list[Run], folder: Path, paths: list[str]) -> list[dict]:
    """The table of ``runs`` read back from their folders under ``folder`` (runs without a
    folder are left out). Parameter values come from each run's own ``scenario.toml``."""
    columns = paths if SEED in paths else [*paths, SEED]
    rows = []
    for run in runs:
        where = folder / run.run_id
        try:
            metrics = json.loads((where / "metrics.json").read_text(encoding="utf-8"))
            data = tomllib.loads((where / "scenario.toml").read_text(encoding="utf-8"))
        except FileNotFoundError:
            continue
        rows.append({"run": run.run_id, **{p: _get_dotted(data, p) for p in columns},
                     **metrics})
    return rows


def _get_dotted(data: dict, path: str) -> Any:
    for part in path.split("."):
        data = data[int(part)] if isinstance(data, list) else data.get(part)
    return data


def _write_table(rows: list[dict], path: Path) -> None:
    names = list(dict.fromkeys(key for row in rows for key in row))
    if "error" in names:
        names.append(names.pop(names.index("error")))
    text = io.StringIO(newline="")
    writer = csv.DictWriter(text, fieldnames=names or ["run"])
    writer.writeheader()
    writer.writerows({k: _cell(v) for k, v in row.items()} for row in rows)
    _write_file(path, text.getvalue().encode())


def _cell(value: Any) -> Any:
    return json.dumps(value) if isinstance(value, list | dict) else value


def aggregate(rows: list[dict], keys: list[str]) -> list[dict]:
    """Group ``rows`` by the values of ``keys`` (first appearance order) with, per group:
    ``runs``, ``failed`` (diverged, stalled or raised), ``success`` (share that reached the goal),
    ``contacts`` (mean agent-obstacle contacts of runs without error) and ``time_to_goal``
    (mean over the runs that reached it; NaN for none)."""
    groups: dict[str, list[dict]] = {}
    for row in rows:
        groups.setdefault(json.dumps([row.get(k) for k in keys]), []).append(row)
    table = []
    for members in groups.values():
        ran = [r for r in members if r["status"] != "error"]
        times = [r["time_to_goal"] for r in ran if r.get("reached_goal")]
        table.append({**{k: members[0].get(k) for k in keys},
                      "runs": len(members),
                      "failed": sum(r["status"] in FAILED_STATUSES for r in members),
                      "success": sum(bool(r.get("reached_goal")) for r in members)
                      / len(members),
                      "contacts": float(np.mean([r["contacts_agent_obstacle"] for r in ran]))
                      if ran else math.nan,
                      "time_to_goal": float(np.mean(times)) if times else math.nan})
    return table


def _plot_params(spec: SweepSpec) -> list[str]:
    """The parameters the summary is shown over: the swept ones but the seed (averaged
    over), or the seed alone when nothing else is swept."""
    return [p for p in spec.paths if p != SEED] or spec.paths


def format_table(rows: list[dict], keys: list[str], limit: int = 30) -> str:
    """The summary table printed at the end of ``pmform sweep``: one line per point of
    ``keys`` (seeds averaged over), at most ``limit`` lines."""
    table = aggregate(rows, keys)
    head = [*keys, "runs", "failed", "success", "contacts", "time_to_goal"]
    body = [[_show(g[k]) for k in head] for g in table[:limit]]
    widths = [max(len(h), *(len(line[i]) for line in body)) if body else len(h)
              for i, h in enumerate(head)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(head, widths, strict=True))]
    lines += ["  ".join(c.ljust(w) for c, w in zip(line, widths, strict=True))
              for line in body]
    if len(table) > limit:
        lines.append(f"... {len(table) - limit} more points in results.csv")
    return "\n".join(lines)


def _show(value: object) -> str:
    if isinstance(value, float):
        return "-" if math.isnan(value) else f"{value:.4g}"
    return json.dumps(value) if isinstance(value, list) else str(value)


def plot_summary(rows: list[dict], params: list[str], path: Path, *, dpi: int = 110) -> None:
    """Save ``summary.png``: per metric of :data:`SUMMARY_METRICS`, a heat map over the
    first two ``params`` (a scatter when their values do not form a full grid) or lines over
    one, each point the mean over the runs that share its values. Nothing is written without
    rows or parameters."""
    if not rows or not params:
        return
    from matplotlib.figure import Figure  # the Agg canvas, no pyplot state

    keys = params[:2]
    table = aggregate(rows, keys)
    fig = Figure(figsize=(5.2 * len(SUMMARY_METRICS), 4.4), dpi=dpi, layout="constrained")
    axes = fig.subplots(1, len(SUMMARY_METRICS))
    for ax, (metric, title, (low, least_high)) in zip(axes, SUMMARY_METRICS, strict=True):
        values = np.array([g[metric] for g in table], dtype=float)
        finite = values[np.isfinite(values)]
        high = None if least_high is None else max([least_high, *finite])
        x = _Axis([g[keys[0]] for g in table])
        ax.set(title=title, xlabel=keys[0])
        if len(keys) == 1:
            order = np.argsort(x.coords, kind="stable")
            ax.plot(x.coords[order], values[order], "o-")
            if high is not None:
                ax.set_ylim(low - 0.05 * (high - low), high + 0.05 * (high - low))
            ax.grid(alpha=0.3)
            x.label(ax.set_xticks)
        else:
            ax.set_ylabel(keys[1])
            fig.colorbar(_heat_map(ax, x, _Axis([g[keys[1]] for g in table]), values,
                                   (low, high)), ax=ax)
    varied = [p for p in [*params[2:], SEED] if p not in keys
              and len(aggregate(rows, [*keys, p])) > len(table)]
    fig.suptitle(f"{len(rows)} runs" + (f", each point the mean over {', '.join(varied)}"
                                        if varied else ""))
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp)
    os.replace(tmp, path)


class _Axis:
    """The coordinates of one parameter's values: the numbers themselves, or for values that
    are not all numbers the index of each distinct value, labelled with it."""

    def __init__(self, values: list) -> None:
        if all(isinstance(v, int | float) and not isinstance(v, bool) for v in values):
            self.coords, self.labels = np.array(values, dtype=float), None
        else:
            self.labels = list(dict.fromkeys(_show(v) for v in values))
            self.coords = np.array([self.labels.index(_show(v)) for v in values], dtype=float)
        self.levels = np.unique(self.coords)

    def label(self, set_ticks: Callable[..., object], *, cells: bool = False) -> None:
        """Put the value labels on the axis: at the categories, or with ``cells`` at the
        columns (rows) of a heat map."""
        if cells:
            set_ticks(range(len(self.levels)),
                      self.labels or [_show(float(v)) for v in self.levels])
        elif self.labels is not None:
            set_ticks(range(len(self.labels)), self.labels)


def _heat_map(ax: Axes, x: _Axis, y: _Axis, values: np.ndarray,
              limits: tuple) -> PathCollection | AxesImage:
    if len(x.levels) * len(y.levels) != len(values):  # not a full grid: random or zipped
        x.label(ax.set_xticks)
        y.label(ax.set_yticks)
        return ax.scatter(x.coords, y.coords, c=values, cmap="viridis", s=36,
                          edgecolors="0.3", vmin=limits[0], vmax=limits[1])
    grid = np.full((len(y.levels), len(x.levels)), np.nan)
    grid[np.searchsorted(y.levels, y.coords), np.searchsorted(x.levels, x.coords)] = values
    shown = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis", vmin=limits[0],
                      vmax=limits[1])
    if grid.size <= 100:
        shade = shown.norm(grid)
        for (row, col), value in np.ndenumerate(grid):
            ax.text(col, row, _show(float(value)), ha="center", va="center", fontsize=8,
                    color="0.5" if math.isnan(value) else "k" if shade[row, col] > 0.6
                    else "w")
    x.label(ax.set_xticks, cells=True)
    y.label(ax.set_yticks, cells=True)
    return shown


# ----------------------------------------------------------------------------- command line

def main(args: argparse.Namespace) -> bool:
    """``pmform sweep``: plan, run and summarize. Returns whether every run succeeded (none
    diverged, stalled, raised or was lost); raises SweepError on bad sweep input, and
    ScenarioError on bad scenario input."""
    if args.workers is not None and args.workers < 1:
        raise SweepError("command line", "--workers", args.workers, "an integer >= 1")
    spec, base_path, out = _spec_from_args(args)
    base = load_scenario(base_path)
    runs = spec.plan(base)
    if args.out or out:
        out = Path(args.out) if args.out else out
        check_target(out, "sweep")
    else:
        out = free_folder("runs", Path(args.spec).stem, "sweep", lambda marker: True)
    if spec.seed_values and all(r.scenario.data["agents"]["positions"] is not None
                                for r in runs):
        print("pmform: note: the runs set agents.positions, so simulation.seed changes no "
              "initial position (leave positions out and set agents.box for random starts)",
              file=sys.stderr)
    if args.dry_run:
        print(_format_plan(runs, out))
        return True
    if not args.quiet:
        kernels.announce_compilation()
    rows, tally = execute(runs, spec, base, out, workers=args.workers, dask=args.dask,
                          full=args.full, progress=not args.quiet and sys.stderr.isatty())
    if not args.quiet:
        print(format_table(rows, _plot_params(spec)))
        print(_format_tally(rows, tally, out))
    return not tally.lost and not any(r["status"] in FAILED_STATUSES for r in rows)


def _spec_from_args(args: argparse.Namespace) -> tuple[SweepSpec, Path, Path | None]:
    """The spec of the command line: its options alone, or added to a sweep file's."""
    tables = {"grid": args.grid, "zipped": args.zip, "ranges": args.random}
    given = {name: dict(parse_values(text, "command line") for text in texts)
             for name, texts in tables.items()}
    given["overrides"] = dict(parse_override(o, "command line") for o in args.overrides)
    scalars = {name: value for name, value in (("samples", args.samples),
                                               ("sample_seed", args.sample_seed),
                                               ("seeds", args.seeds)) if value is not None}
    if not is_sweep_file(args.spec):
        return SweepSpec(**given, **scalars, source="command line"), Path(args.spec), None
    spec, base_path, out = load_sweep(args.spec)
    if any(given.values()) or scalars:
        spec = replace(spec, **{k: {**getattr(spec, k), **v} for k, v in given.items()},
                       **scalars, source=f"{spec.source} with the command line options")
    return spec, base_path, out


def _format_plan(runs: list[Run], out: Path) -> str:
    todo = {run.run_id for run in _incomplete(runs, out / "runs")}
    lines = [f"{k:>5}  {run.run_id}  "
             + " ".join(f"{p}={_show(v)}" for p, v in run.params.items())
             + ("" if run.run_id in todo else "  [complete]")
             for k, run in enumerate(runs)]
    lines.append(f"{len(runs)} runs into {out}: {len(runs) - len(todo)} complete, "
                 f"{len(todo)} to run")
    return "\n".join(lines)


def _format_tally(rows: list[dict], tally: Tally, out: Path) -> str:
    statuses: dict[str, int] = {}
    for row in rows:
        statuses[row["status"]] = statuses.get(row["status"], 0) + 1
    lines = [f"{tally.total} runs into {out} in {tally.seconds:.1f} s: {tally.done} run now, "
             f"{tally.skipped} already complete, {len(tally.lost)} lost",
             "status: " + ", ".join(f"{k} {v}" for k, v in statuses.items())]
    if tally.lost:
        run, error = tally.lost[0]
        lines.append(f"lost to the executor (run again to retry), first: {run.run_id}: "
                     f"{error}")
    lines.append(f"table: {out / 'results.csv'}, plot: {out / 'summary.png'}")
    return "\n".join(lines)
