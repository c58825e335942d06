"""``pmform sweep``: plan, run and summarize from the command line."""

from __future__ import annotations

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
from .report import FAILED_STATUSES, format_table, plot_params, show_value
from .runner import Tally, execute
from .spec import Run, SweepSpec, is_sweep_file, load_sweep, parse_values
from .store import incomplete

if TYPE_CHECKING:
    import argparse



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
        print(format_table(rows, plot_params(spec)))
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
    lines.append(f"table: {out / 'results.csv'}, plot: {out / 'summary.png'}")
    return "\n".join(lines)
