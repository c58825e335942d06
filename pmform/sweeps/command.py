"""``pmform sweep``: plan, run and summarize from the command line."""

from __future__ import annotations

import json
import sys
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import SweepError
from ..output.folders import (
    check_target,
    free_folder,
)
from ..scenario import (
    load_scenario,
    parse_override,
)
from ..sim import kernels
from .report import (
    DEFAULT_SUMMARY,
    FAILED_STATUSES,
    format_table,
    parse_summary,
    plot_params,
    plot_summary,
    show_value,
)
from .runner import Tally, execute
from .spec import SEED, Run, SweepSpec, is_sweep_file, load_sweep, parse_values
from .store import incomplete

if TYPE_CHECKING:
    import argparse



def main(args: argparse.Namespace) -> bool:
    """``pmform sweep``: plan, run and summarize. Returns whether every run succeeded (none
    diverged, stalled, raised or was lost); raises SweepError on bad sweep input (an unknown
    ``--summary`` metric among it), and ScenarioError on bad scenario input.

    ``args.summary`` (``--summary``; absent or None: :data:`~.report.DEFAULT_SUMMARY`)
    names the metrics of ``summary.png``, ``summary.csv`` and the printed table."""
    if args.workers is not None and args.workers < 1:
        raise SweepError("command line", "--workers", args.workers, "an integer >= 1")
    if getattr(args, "pack", 1) < 1:
        raise SweepError("command line", "--pack", args.pack,
                         "an integer >= 1 (runs per pymunk space)")
    chosen = getattr(args, "summary", None)
    metrics = DEFAULT_SUMMARY if chosen is None else parse_summary(chosen)
    spec, base_path, out = _spec_from_args(args)
    base = load_scenario(base_path)
    runs = spec.plan(base)
    if args.out or out:
        out = Path(args.out) if args.out else out
        check_target(out, "sweep")
    else:
        out = free_folder("runs", Path(args.spec).stem, "sweep", lambda marker: True)
    warning = seed_warning(runs)
    if warning:
        print(f"pmform: warning: {warning}", file=sys.stderr)
    if args.dry_run:
        print(_format_plan(runs, out))
        return True
    if not args.quiet:
        kernels.announce_compilation()
    rows, tally = execute(runs, spec, base, out, workers=args.workers, dask=args.dask,
                          full=args.full, pack=getattr(args, "pack", 1),
                          progress=not args.quiet and sys.stderr.isatty())
    if metrics != DEFAULT_SUMMARY:  # execute drew the default metrics
        plot_summary(rows, plot_params(spec), out / "summary.png", metrics=metrics)
    if not args.quiet:
        print(format_table(rows, plot_params(spec), metrics=metrics))
        print(_format_tally(rows, tally, out))
    return not tally.lost and not any(r["status"] in FAILED_STATUSES for r in rows)


def seed_warning(runs: list[Run]) -> str | None:
    """Why the swept seeds cannot change any of the planned ``runs``, or None when they
    may.

    ``simulation.seed`` seeds only the random initial positions drawn inside
    ``agents.box`` (:mod:`pmform.scenario.derive`), which a scenario does not draw when it
    gives ``agents.positions`` or starts the team on its slots (``agents.start =
    "formation"``). So when more than one seed is swept (``--seeds``, or
    ``simulation.seed`` in a grid), no run draws its start and none carries a script
    (whose code could read the seed), the seeds repeat identical runs."""
    seeds = {json.dumps(r.params[SEED]) for r in runs if SEED in r.params}
    if len(seeds) < 2 or any(_random_start(r) or r.scenario.script is not None
                             for r in runs):
        return None
    points = len({json.dumps({k: v for k, v in r.params.items() if k != SEED},
                             sort_keys=True, default=str) for r in runs})
    return (f"{len(seeds)} seeds change nothing here: every run starts at fixed positions "
            '(agents.positions or agents.start = "formation") and nothing else is random, '
            f"so the {len(runs)} runs give {points} distinct result{'s' * (points != 1)}, "
            f"each {len(seeds)} times (for random starts leave out agents.positions and "
            "set agents.box, as sweeps/paper_box.py does)")


def _random_start(run: Run) -> bool:
    """Whether ``run`` draws its initial positions from ``simulation.seed``."""
    agents = run.scenario.data["agents"]
    return agents["positions"] is None and agents.get("start", "box") == "box"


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
    todo = {run.run_id for run in incomplete(runs, out / "runs")}
    lines = [f"{k:>5}  {run.run_id}  "
             + " ".join(f"{p}={show_value(v)}" for p, v in run.params.items())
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
    lines.append(f"table: {out / 'results.csv'}, summary: {out / 'summary.csv'}, "
                 f"plot: {out / 'summary.png'}")
    return "\n".join(lines)
