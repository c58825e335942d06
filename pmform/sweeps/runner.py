"""Running a sweep: one run in a worker (:func:`run_one`), submitting the runs not yet
complete to an executor, and :func:`sweep`, the Python entry point."""

from __future__ import annotations

import copy
import json
import pickle
import tempfile
import time
import traceback
from concurrent.futures import Executor, as_completed
from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from tqdm import tqdm

from ..errors import SweepError
from ..output.folders import (
    MARKER,
    check_target,
    make_folder,
    marker_bytes,
)
from ..scenario import (
    Scenario,
    load_scenario,
)
from ..sim.loop import simulate
from ..sim.packed import pack_key, passes_key, simulate_many, unpackable
from .executors import default_workers, open_executor
from .report import FAILED_STATUSES, plot_params, plot_summary, write_table
from .spec import Run, SweepSpec
from .store import (
    base_reference,
    collect,
    exclusive,
    incomplete,
    remove_stale,
    write_file,
    write_run_folder,
)

if TYPE_CHECKING:
    from ..output.result import Result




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
        return _files(simulate(scenario), full)
    except Exception as exc:
        return _error_files(scenario, exc)


def run_pack(scenarios: list[Scenario], full: bool = False) -> list[dict[str, bytes]]:
    """Simulate runs of one structure together (:func:`pmform.sim.packed.simulate_many`) and
    return the files of each run's folder, as :func:`run_one` returns them, in order.

    An exception of the pack (there is no user code in a pack) is recorded in the folder
    of every run of it, as :func:`run_one` records a run's."""
    try:
        return [_files(result, full) for result in simulate_many(scenarios)]
    except Exception as exc:
        return [_error_files(scenario, exc) for scenario in scenarios]


def _files(result: Result, full: bool) -> dict[str, bytes]:
    """The files of a run's folder by name (the arrays and plots only when ``full``)."""
    with tempfile.TemporaryDirectory(prefix="pmform-run-") as tmp:
        folder = result.save(Path(tmp) / "run", plots=full, arrays=full)
        return {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()}


def _error_files(scenario: Scenario, exc: Exception) -> dict[str, bytes]:
    """The folder of a run that raised ``exc``: its scenario, ``status = "error"`` with the
    error text, and the traceback."""
    metrics = {"status": "error", "error": f"{type(exc).__name__}: {exc}"}
    files = {"scenario.toml": scenario.to_toml().encode(),
             "metrics.json": (json.dumps(metrics, indent=2) + "\n").encode(),
             "error.txt": traceback.format_exc().encode()}
    return {**files, MARKER: marker_bytes("run", files, scenario=scenario.digest())}


def packs(runs: list[Run], size: int) -> list[list[Run]]:
    """``runs`` in packs of at most ``size`` that can share a space
    (:func:`pmform.sim.packed.pack_key`) and the same kind of stages
    (:func:`pmform.sim.packed.passes_key`: the paper runs of a sweep over ``control.mode``
    run as passes, the others run by run), in plan order within each; a run that cannot be
    packed (a script, moving obstacles: :func:`pmform.sim.packed.unpackable`) or
    ``size = 1`` gives packs of one, which run alone."""
    if size <= 1:
        return [[run] for run in runs]
    groups: dict[tuple, list[Run]] = {}
    alone = []
    for run in runs:
        if unpackable(run.scenario) is not None:
            alone.append([run])
        else:
            key = pack_key(run.scenario), passes_key(run.scenario)
            groups.setdefault(key, []).append(run)
    return [group[i:i + size] for group in groups.values()
            for i in range(0, len(group), size)] + alone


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
          pack: int = 1, progress: bool = False) -> list[dict]:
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
    pack : int
        Simulate up to this many runs of one structure together in one pymunk space
        (:func:`pmform.sim.packed.simulate_many`; see :func:`packs`); 1 runs each alone.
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
                      dask=dask, full=full, pack=pack, progress=progress)
    return rows


def execute(runs: list[Run], spec: SweepSpec, base: Scenario, out: Path, *,
            executor: Executor | None = None, workers: int | None = None,
            dask: str | None = None, full: bool = False, pack: int = 1,
            progress: bool = False) -> tuple[list[dict], Tally]:
    """Run the planned ``runs`` not yet complete in ``out``, then rebuild ``results.csv``
    and ``summary.png`` from the run folders (also when interrupted); ``pack`` runs of one
    structure are simulated together (see :func:`packs`).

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
        scenario's attached code, Dask is asked for and not installed or not reachable, or
        ``pack`` is not a positive integer.
    """
    if isinstance(pack, bool) or not isinstance(pack, int) or pack < 1:
        raise SweepError("sweep", "--pack", pack, "an integer >= 1 (runs per pymunk space)")
    folder = out / "runs"
    check_target(out, "sweep", source="sweep")
    tally = Tally(total=len(runs))
    started = time.perf_counter()
    pending = incomplete(runs, folder)
    if executor is not None or not pending:
        pool = nullcontext(executor)
    else:  # opened before anything is written: a bad --dask leaves no folder behind
        if dask is None:
            _check_picklable(base)
            _load_kernels(base, pack > 1)
        pool = open_executor(min(workers or default_workers(), len(packs(pending, pack))),
                             dask)
    with pool as chosen:
        make_folder(out, "sweep", source="sweep")
        make_folder(folder, "sweep-runs", source="sweep", field="runs folder")
        with exclusive(out):
            remove_stale(folder)
            write_file(out / "base.toml", base.to_toml().encode())
            write_file(out / "sweep.toml", spec.to_toml(base_reference(base), ".").encode())
            pending = incomplete(pending, folder)  # again, now that no one else writes
            tally.skipped = len(runs) - len(pending)
            try:
                if pending:
                    submit_all(chosen, pending, folder, tally, full=full, pack=pack,
                               progress=progress)
            finally:
                tally.seconds = time.perf_counter() - started
                rows = collect(runs, folder, spec.paths)
                write_table(rows, out / "results.csv")
                plot_summary(rows, plot_params(spec), out / "summary.png")
    return rows, tally


def _load_kernels(base: Scenario, packed: bool = False) -> None:
    """Simulate two control periods of the base scenario's data (without its script) here,
    alone, and when ``packed`` also two such runs in a pack.

    Loading the compiled kernels of :mod:`pmform.sim.kernels` costs a process about 0.3 s.
    Local worker processes are forked from this one when the first run is submitted, so
    after this they start with the kernels loaded instead of each loading them."""
    data = copy.deepcopy(base.data)
    data["simulation"]["duration"] = 2 * data["simulation"]["control_period"]
    short = Scenario.from_dict(data)
    simulate(short)
    if packed and unpackable(short) is None:
        simulate_many([short, short])


def submit_all(executor: Executor, runs: list[Run], folder: Path, tally: Tally, *,
               full: bool, pack: int = 1, progress: bool) -> None:
    """Submit ``runs`` to ``executor`` (alone, or ``pack`` at a time: :func:`packs`) and
    write each finished run's folder under ``folder`` (counted in ``tally``; a run the
    executor loses is listed in ``tally.lost``)."""
    futures = {(executor.submit(run_one, group[0].scenario, full) if len(group) == 1 else
                executor.submit(run_pack, [run.scenario for run in group], full)): group
               for group in packs(runs, pack)}
    bar = tqdm(total=len(runs), unit="run", desc="sweep", disable=not progress,
               dynamic_ncols=True)
    try:
        for future in as_completed(futures):
            group = futures.pop(future)
            try:
                done = future.result()
            except Exception as exc:
                tally.lost.extend((run, f"{type(exc).__name__}: {exc}") for run in group)
                continue
            for run, files in zip(group, [done] if len(group) == 1 else done, strict=True):
                write_run_folder(folder / run.run_id, files)
                status = json.loads(files["metrics.json"])["status"]
                tally.done += 1
                tally.failed += status in FAILED_STATUSES
            bar.set_postfix_str(f"failed {tally.failed + len(tally.lost)}", refresh=False)
            bar.update(len(group))
    finally:
        for future in futures:
            future.cancel()
        bar.close()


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
