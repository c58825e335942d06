"""``pmform compare``: avoidance methods side by side, on the scenario library and on seeded
random cluttered fields (:func:`pmform.scenario.fields.random_field`).

A method is a name built from a mode and options, each a set of scenario overrides
(:func:`method_overrides`): ``paper`` (the report's switching scheme, §IV) or ``blended``,
then ``+team`` (teammates avoid one another), ``+cbf`` (the control-barrier-function filter)
and ``+escape`` (boundary following out of local minima); a part a name leaves out is off,
so a mode alone is the report's law, which avoids obstacles only, and ``paper+team+escape``
is the switching scheme as a scenario gives it by default (team avoidance on, and with it
``control.escape = "auto"``). Every method runs on every case through the
sweep machinery: worker processes or a Dask cluster, one run folder per resolved scenario
(named by its digest, so an interrupted comparison resumes), and the table rebuilt from the
run folders: ``comparison.csv`` (every run), ``comparison.md`` (per method: the cases crossed
without any contact, contact episodes by kind, clearance, time to goal, formation error,
safety interventions and infeasible periods, with their spread over the cases) and
``comparison.png``.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import SweepError
from ..output.folders import check_target, make_folder
from ..scenario import Scenario, library, load_scenario
from ..scenario.fields import FieldSpec, random_field
from .executors import default_workers, open_executor
from .runner import Tally, submit_all
from .spec import Run
from .store import exclusive, incomplete, remove_stale, write_file

MODES = ("paper", "blended")
OPTIONS = {
    "team": {"control.team_avoidance": True},
    "cbf": {"control.safety": "cbf"},
    "escape": {"control.escape": "boundary"},
}
"""What each ``+option`` of a method name sets."""

COLUMNS = ["case", "method", "run", "status", "reached_goal", "time_to_goal",
           "contacts_agent_agent", "contacts_agent_obstacle", "contacts_agent_wall",
           "min_clearance", "final_formation_error", "max_formation_error",
           "safety_interventions", "safety_infeasible_periods", "escape_episodes",
           "wall_time"]


def method_overrides(name: str) -> dict[str, Any]:
    """The scenario overrides of the method ``name`` (``"paper+team+cbf"``).

    Raises
    ------
    ValueError
        For an unknown mode or option, naming what is accepted.

    Examples
    --------
    >>> method_overrides("blended+cbf")
    {'control.mode': 'blended', 'control.team_avoidance': False, 'control.escape': 'none', \
'control.safety': 'cbf'}
    """
    mode, *options = name.split("+")
    if mode not in MODES or len(set(options)) != len(options) or not set(options) <= set(
            OPTIONS):
        raise ValueError(f"method {name!r}: expected a mode ({', '.join(MODES)}) followed by "
                         f"options among {', '.join('+' + o for o in OPTIONS)}, each once")
    overrides: dict[str, Any] = {"control.mode": mode, "control.team_avoidance": False,
                                 "control.escape": "none"}
    for option in options:
        overrides.update(OPTIONS[option])
    return overrides


@dataclass(frozen=True)
class Comparison:
    """The runs of a comparison: ``runs`` in case-major order, by ``(case, method)``."""

    cases: list[str]
    methods: list[str]
    runs: list[Run]


def plan(cases: dict[str, Scenario], methods: Sequence[str]) -> Comparison:
    """Every method on every case, as sweep runs (id: the resolved scenario's digest)."""
    runs = []
    for case, base in cases.items():
        for name in methods:
            scenario = base.with_overrides(method_overrides(name))
            runs.append(Run(run_id=scenario.digest(), params={"case": case, "method": name},
                            scenario=scenario))
    return Comparison(list(cases), list(methods), runs)


def rows_of(comparison: Comparison, folder: Path) -> list[dict[str, Any]]:
    """One row per completed run, read back from its folder."""
    rows = []
    for run in comparison.runs:
        try:
            metrics = json.loads((folder / run.run_id / "metrics.json").read_text("utf-8"))
        except FileNotFoundError:
            continue
        rows.append({**run.params, "run": run.run_id, **metrics})
    return rows


def _spread(values: list[float]) -> str:
    """``median [min, max]`` of finite values, or ``—``."""
    finite = [v for v in values if v is not None and np.isfinite(v)]
    if not finite:
        return "—"
    return f"{np.median(finite):.2f} [{min(finite):.2f}, {max(finite):.2f}]"


def summarize(rows: list[dict[str, Any]], methods: Sequence[str]) -> list[dict[str, Any]]:
    """Per method: ``success`` (goal reached with no contact of any kind) and ``runs``,
    contact episodes by kind (sums), and the spread over the cases of the smallest
    clearance, the time to goal, the final formation error, the safety filter's
    interventions and infeasible periods; ``errors``, the runs that ended in an error
    (status ``"error"``), count among the runs but in nothing else."""
    out = []
    for name in methods:
        ran = [r for r in rows if r["method"] == name]
        mine = [r for r in ran if r.get("status") != "error"]
        total = [r["contacts_agent_agent"] + r["contacts_agent_obstacle"]
                 + r["contacts_agent_wall"] for r in mine]
        out.append({
            "method": name, "runs": len(ran), "errors": len(ran) - len(mine),
            "success": sum(1 for r, c in zip(mine, total, strict=True)
                           if r["reached_goal"] and c == 0),
            "reached": sum(1 for r in mine if r["reached_goal"]),
            **{kind: sum(r[f"contacts_{kind}"] for r in mine)
               for kind in ("agent_agent", "agent_obstacle", "agent_wall")},
            "clearance": _spread([r["min_clearance"] for r in mine]),
            "time": _spread([r["time_to_goal"] for r in mine if r["reached_goal"]]),
            "error": _spread([r["final_formation_error"] for r in mine]),
            "interventions": (_spread([r["safety_interventions"] for r in mine])
                              if mine and "safety_interventions" in mine[0] else "—"),
            "infeasible": (sum(r["safety_infeasible_periods"] for r in mine)
                           if mine and "safety_infeasible_periods" in mine[0] else None),
        })
    return out


def markdown_table(summary: list[dict[str, Any]]) -> str:
    """The summary as a Markdown table (spreads as ``median [min, max]`` over the cases)."""
    head = ["method", "success", "goal reached", "agent–agent", "agent–obstacle", "agent–wall",
            "min clearance (m)", "time to goal (s)", "final formation error (m)",
            "filter interventions (periods)", "infeasible periods"]
    lines = ["| " + " | ".join(head) + " |", "| --- |" + " ---: |" * (len(head) - 1)]
    for s in summary:
        n, errors = s["runs"], s.get("errors", 0)
        cells = [f"`{s['method']}`" + (f" ({errors} failed with an error)" if errors else ""),
                 f"{s['success']}/{n}", f"{s['reached']}/{n}",
                 str(s["agent_agent"]), str(s["agent_obstacle"]), str(s["agent_wall"]),
                 s["clearance"], s["time"], s["error"], s["interventions"],
                 "—" if s["infeasible"] is None else str(s["infeasible"])]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def csv_bytes(rows: list[dict[str, Any]]) -> bytes:
    """Every run as CSV (:data:`COLUMNS`; empty cells for what a run lacks)."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=COLUMNS, extrasaction="ignore",
                            lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: "" if row.get(k) is None else row[k] for k in COLUMNS})
    return buffer.getvalue().encode()


def chart_png(summary: list[dict[str, Any]], title: str) -> bytes:
    """Success per method, and contact episodes by kind (symmetric log scale)."""
    from matplotlib.figure import Figure

    names = [s["method"] for s in summary]
    x = np.arange(len(names))
    fig = Figure(figsize=(12, 4.6), layout="constrained")
    left, right = fig.subplots(1, 2)
    n = max((s["runs"] for s in summary), default=0)
    for k, (key, label, colour) in enumerate((("reached", "goal reached", "#4c72b0"),
                                              ("success", "no contact of any kind",
                                               "#55a868"))):
        bars = left.bar(x + (k - 0.5) * 0.38, [s[key] for s in summary], 0.38, label=label,
                        color=colour)
        left.bar_label(bars, fontsize=7, padding=1)
    kinds = (("agent_agent", "agent–agent", "#c44e52"),
             ("agent_obstacle", "agent–obstacle", "#dd8452"),
             ("agent_wall", "agent–wall", "#8172b3"))
    for k, (key, label, colour) in enumerate(kinds):
        bars = right.bar(x + (k - 1) * 0.27, [s[key] for s in summary], 0.27, label=label,
                         color=colour)
        right.bar_label(bars, fontsize=7, padding=1)
    for axis, ylabel in ((left, f"cases (of {n})"), (right, "contact episodes (sum)")):
        axis.set_xticks(x, names, rotation=30, ha="right", fontsize=8)
        axis.set_ylabel(ylabel)
        axis.legend(fontsize=8)
        axis.grid(axis="y", alpha=0.3)
    left.set_ylim(0, max(n, 1) * 1.15)
    right.set_yscale("symlog", linthresh=10)
    right.set_ylim(0, max([1] + [s[key] for s in summary for key, _, _ in kinds]) * 3)
    fig.suptitle(title, fontsize=10)
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110)
    return buffer.getvalue()


def compare(cases: dict[str, Scenario], methods: Sequence[str], out: str | Path, *,
            workers: int | None = None, dask: str | None = None, progress: bool = False,
            title: str = "") -> tuple[list[dict[str, Any]], Tally]:
    """Run every method on every case into ``out`` (resuming what is there) and write
    ``comparison.csv``, ``comparison.md`` and ``comparison.png``.

    Returns
    -------
    rows : list of dict
        One per completed run: ``case``, ``method``, ``run`` and its metrics.
    tally : Tally
    """
    out = Path(out)
    comparison = plan(cases, methods)
    folder = out / "runs"
    check_target(out, "sweep", source="compare")
    tally = Tally(total=len(comparison.runs))
    started = time.perf_counter()
    pending = incomplete(comparison.runs, folder)
    with open_executor(min(workers or default_workers(), max(len(pending), 1)), dask) as pool:
        make_folder(out, "sweep", source="compare")
        make_folder(folder, "sweep-runs", source="compare", field="runs folder")
        with exclusive(out):
            remove_stale(folder)
            pending = incomplete(pending, folder)
            tally.skipped = len(comparison.runs) - len(pending)
            try:
                if pending:
                    submit_all(pool, pending, folder, tally, full=False, progress=progress)
            finally:
                tally.seconds = time.perf_counter() - started
                rows = rows_of(comparison, folder)
                summary = summarize(rows, comparison.methods)
                write_file(out / "comparison.csv", csv_bytes(rows))
                write_file(out / "comparison.md",
                           f"# {title or 'pmform compare'}\n\n{markdown_table(summary)}"
                           .encode())
                write_file(out / "comparison.png", chart_png(summary, title))
    return rows, tally


def main(args: argparse.Namespace) -> bool:
    """``pmform compare``; True when every run completed."""
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    for name in methods:
        try:
            method_overrides(name)
        except ValueError as exc:
            raise SweepError("command line", "--methods", args.methods, str(exc)) from None
    if not methods:
        raise SweepError("command line", "--methods", args.methods, "at least one method")
    if args.fields < 0:
        raise SweepError("command line", "--fields", args.fields, "a number >= 0")
    if not args.duration > 0:
        raise SweepError("command line", "--duration", args.duration, "a positive number")
    spec = FieldSpec(team=args.team, starts=args.starts)
    cases: dict[str, Scenario] = {}
    if args.library:
        cases.update({path.name: load_scenario(path) for path, _ in library()})
    for i in range(args.fields):
        cases[f"field-{args.seed + i}"] = random_field(args.seed + i, spec,
                                                      duration=args.duration)
    if not cases:
        raise SweepError("command line", "--fields", args.fields,
                         "at least one field, or --library")
    title = (f"{len(methods)} methods on {args.fields} random fields ({args.team}, starts "
             f"{args.starts})" + (" and the library" if args.library else ""))
    rows, tally = compare(cases, methods, args.out, workers=args.workers, dask=args.dask,
                          progress=not args.quiet and sys.stderr.isatty(), title=title)
    errors = [r for r in rows if r.get("status") == "error"]
    if not args.quiet:
        print(markdown_table(summarize(rows, methods)), end="")
        print(f"{tally.done} runs done, {tally.skipped} already there, {len(tally.lost)} "
              f"lost, in {tally.seconds:.1f} s: {args.out}")
    for r in errors:
        print(f"pmform compare: {r['method']} on {r['case']} failed: {r.get('error')} "
              f"(its folder: {Path(args.out) / 'runs' / r['run']})", file=sys.stderr)
    return not tally.lost and not errors and len(rows) == len(methods) * len(cases)
