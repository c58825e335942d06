"""The ``pmform`` command line.

``pmform run [SCENARIO] [--out DIR] [--set key=value]... [--quiet]`` simulates a scenario
(the bundled paper scenario by default), prints a summary and writes the output folder.
``pmform render RUN_DIR [--every K] [--video out.mp4|out.gif] [--workers N]`` draws the frames
of a saved run into ``RUN_DIR/frames`` without simulating again, and optionally a video.
``pmform sweep [SWEEP_FILE | SCENARIO] [--grid key=v1,v2]... [--seeds N] [--workers N]
[--dask ADDRESS] [--pack K] [--out DIR]`` runs many scenarios in parallel, resumably (see
pmform.sweep; exit code 1 when some run diverged, stalled or raised).
``pmform check [SCENARIO] [--set key=value]...`` prints whether the graph, gains and control
period satisfy the stability conditions of the linear theory (see pmform.check; exit code 0
when all hold, 1 when one fails). ``pmform run`` refuses, with exit code 1 and one line on
stderr, a scenario that fails them unless ``--allow-unstable`` is given.
``pmform keys`` lists every scenario key with its default; ``pmform scenarios [FOLDER]`` lists
the scenario library (``scenarios/``) with a one-line description of each file.

Exit codes: 0 the run finished (goal reached or duration limit), 1 the run diverged or
stalled, or was refused as unstable, 2 bad input (one line on stderr, nothing written), 3 the
code of a Python scenario raised (one line naming the file, the line and the exception;
``--traceback`` shows the whole trace), 4 an error inside pmform itself (a bug: one line, and
the trace with ``--traceback``).

Output folders follow :mod:`pmform.output.folders`: pmform writes only new folders, empty ones and
its own earlier output, and refuses anything else before simulating.
"""

from __future__ import annotations

# The heavy modules (simulation, physics, plots, sweeps) are imported by the command that
# needs them, so that `pmform keys` or a refused input answers at once.
import argparse
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn, TypeVar

from .errors import (
    EXIT_BAD_INPUT,
    EXIT_FAILED,
    EXIT_OK,
    PmformError,
    ScenarioError,
    ScriptError,
)
from .output import folders
from .scenario import (
    LIBRARY,
    PAPER_SCENARIO,
    describe_keys,
    library,
    load_scenario,
    parse_override,
)

if TYPE_CHECKING:
    from collections.abc import Callable

    from .output.result import Result
    from .scenario import Scenario

_T = TypeVar("_T")

EXIT_INTERNAL = 4
EXIT_INTERRUPTED = 130


class _Parser(argparse.ArgumentParser):
    """Usage errors exit with 2 on one line; every command also takes ``--traceback``."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        if self.prog != "pmform":  # a command: --traceback after it too, kept when absent
            self.add_argument("--traceback", action="store_true", default=argparse.SUPPRESS,
                              help="on an error, print the whole Python traceback too")

    def error(self, message: str) -> NoReturn:
        command = self.prog.removeprefix("pmform").strip()
        self.exit(EXIT_BAD_INPUT, f"pmform: error: {command + ': ' if command else ''}"
                  f"{' '.join(message.split())}\n")


def _scenario_arguments(command: argparse.ArgumentParser) -> None:
    """The SCENARIO argument and ``--set`` overrides that ``run`` and ``check`` share."""
    command.add_argument("scenario", nargs="?", default=str(PAPER_SCENARIO),
                         help="a .toml or .py scenario (default: the bundled paper scenario)")
    command.add_argument("--set", dest="overrides", action="append", default=[],
                         metavar="KEY=VALUE", help="override a scenario key by dotted path, "
                         "e.g. --set control.beta=2.5 (repeatable)")


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="pmform", description=__doc__.split("\n\n")[0])
    parser.add_argument("--traceback", action="store_true",
                        help="on an error, print the whole Python traceback too")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    run = sub.add_parser("run", help="simulate a scenario and write its output folder")
    _scenario_arguments(run)
    run.add_argument("--out", help="output folder: new, empty, or an earlier pmform run "
                     "folder, which is replaced (default: runs/<scenario name>, or "
                     "runs/<name>-2... when that holds a different run)")
    run.add_argument("--frames-every", type=_positive_int, metavar="K",
                     help="also draw every K-th recorded sample into OUT/frames/")
    run.add_argument("--quiet", action="store_true", help="no progress bar, no summary")
    run.add_argument("--max-contacts", type=_non_negative_int, metavar="N",
                     help="exit 1 when the run has more than N contact episodes of any kind "
                          "(a gate for CI jobs; the output is written either way)")
    run.add_argument("--allow-unstable", action="store_true",
                     help="run even when the scenario fails pmform check (to study instability)")

    _scenario_arguments(sub.add_parser("check", help="check the stability conditions of a "
                                       "scenario (see docs/theory.md)"))

    render = sub.add_parser("render", help="draw the frames (and a video) of a saved run")
    render.add_argument("run_dir", metavar="RUN_DIR", help="an output folder of pmform run")
    render.add_argument("--every", type=_positive_int, default=10, metavar="K",
                        help="one frame every K recorded samples (default 10)")
    render.add_argument("--video", metavar="FILE", help="also encode the frames as FILE "
                        "(.mp4 or .gif; needs pip install 'pmform[video]')")
    render.add_argument("--fps", type=_positive_float, default=20.0,
                        help="video frame rate (default 20)")
    render.add_argument("--workers", type=_positive_int, metavar="N",
                        help="worker processes (default: the usable cores)")
    render.add_argument("--no-heatmap", action="store_true",
                        help="leave out the potential heat map")
    render.add_argument("--no-graph", action="store_true",
                        help="leave out the communication graph's arrows")
    render.add_argument("--quiet", action="store_true", help="no progress bar, no summary")

    sweep = sub.add_parser("sweep", help="many runs over a parameter grid, in parallel, "
                           "resumable (locally or on Dask)")
    _sweep_arguments(sweep, PAPER_SCENARIO)

    compare = sub.add_parser("compare", help="avoidance methods side by side on random "
                             "cluttered fields and the library (parallel, resumable)")
    _compare_arguments(compare)

    sub.add_parser("keys", help="list every scenario key with its default and meaning")
    scenarios = sub.add_parser("scenarios", help="list the scenario library with one-line "
                               "descriptions")
    scenarios.add_argument("folder", nargs="?", default=str(LIBRARY),
                           help="a folder of .toml / .py scenarios (default: the library)")
    return parser


def _compare_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``pmform compare`` (see :func:`pmform.sweeps.compare.main`)."""
    from .scenario.fields import COMPARED_METHODS as methods
    from .scenario.fields import FORMATIONS
    parser.add_argument("--methods", default=",".join(methods),
                        help="comma-separated methods: a mode (paper, blended) and options "
                             "(+team, +cbf, +escape); default: " + ",".join(methods))
    parser.add_argument("--fields", type=int, default=30, metavar="N",
                        help="seeded random cluttered fields (default 30; 0 for none)")
    parser.add_argument("--seed", type=int, default=0, help="field i is drawn with seed S + i")
    parser.add_argument("--team", choices=sorted(FORMATIONS), default="hexagon",
                        help="the fields' team formation")
    parser.add_argument("--starts", choices=["formation", "random"], default="formation",
                        help="the fields' agents start on their slots or at random")
    parser.add_argument("--library", action="store_true",
                        help="also every scenario of the library")
    parser.add_argument("--duration", type=float, default=200.0,
                        help="simulated seconds at most on a field (default 200)")
    parser.add_argument("--out", default="runs/compare", help="output folder (resumable)")
    parser.add_argument("--workers", type=int, metavar="N", help="local worker processes")
    parser.add_argument("--dask", metavar="ADDRESS", help="a Dask scheduler to run on")
    parser.add_argument("--quiet", action="store_true", help="no progress bar, no table")


def _sweep_arguments(parser: argparse.ArgumentParser, default_scenario: Path) -> None:
    """The arguments of ``pmform sweep`` (see :func:`pmform.sweeps.command.main`)."""
    parser.add_argument("spec", nargs="?", default=str(default_scenario), metavar="FILE",
                        help="a sweep file, or the base scenario (.toml or .py) of a sweep "
                             "given by the options (default: the bundled paper scenario)")
    sweep_args = parser.add_argument_group("what to sweep (added to a sweep file's spec)")
    for flag, meta, text in (
            ("--grid", "KEY=V1,V2,...", "every combination of these values"),
            ("--zip", "KEY=V1,V2,...", "lists of one length taken together row by row"),
            ("--random", "KEY=LOW,HIGH", "a range of --samples seeded random points")):
        sweep_args.add_argument(flag, action="append", default=[], metavar=meta,
                                help=f"{text} (repeatable)")
    sweep_args.add_argument("--samples", type=int, metavar="N",
                            help="number of random points of the --random ranges")
    sweep_args.add_argument("--sample-seed", type=int, metavar="S",
                            help="seed of the random points (default 0)")
    sweep_args.add_argument("--seeds", type=int, metavar="N",
                            help="repeat every point with simulation.seed = 0..N-1 (changes "
                                 "the random initial positions of agents.box scenarios)")
    parser.add_argument("--summary", metavar="M1,M2,...",
                        help="metrics of summary.png, summary.csv and the table, e.g. "
                             "success,contacts,formation_error,min_clearance "
                             "(default: success,contacts,min_clearance,time_to_goal)")
    sweep_args.add_argument("--set", dest="overrides", action="append", default=[],
                            metavar="KEY=VALUE", help="a fixed override of every run")
    parser.add_argument("--out", help="output folder (default: the sweep file's out, or "
                                      "runs/<name>)")
    parser.add_argument("--workers", type=int, metavar="N",
                        help="local worker processes, or workers of --dask local "
                             "(default: the usable cores)")
    parser.add_argument("--dask", metavar="ADDRESS",
                        help='run on Dask: "local" for a local cluster, or a scheduler '
                             "address such as tcp://host:8786")
    parser.add_argument("--full", action="store_true",
                        help="also write each run's arrays (result.npz) and plots")
    parser.add_argument("--pack", type=int, default=1, metavar="K",
                        help="simulate up to K runs of one structure together in one "
                             "pymunk space, each as alone (default 1: every run alone)")
    parser.add_argument("--dry-run", action="store_true",
                        help="list the runs (and which are already complete), run nothing")
    parser.add_argument("--quiet", action="store_true", help="no progress bar, no summary")


def _int_at_least(low: int) -> Callable[[str], int]:
    """An argument type: an integer ``>= low``."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r}: expected an integer >= {low}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"{text!r}: expected an integer >= {low}")
        return value
    return parse


_positive_int = _int_at_least(1)
_non_negative_int = _int_at_least(0)


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not 0 < value <= 1000:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a number in (0, 1000]")
    return value


def format_summary(result: Result, folder: Path | None = None) -> str:
    """The short human summary ``pmform run`` prints."""
    m = result.metrics
    goal = (f"reached at t = {m['time_to_goal']:.2f} s" if m["reached_goal"]
            else "NOT reached")
    walls = m.get("min_clearance_walls")
    lines = [
        f"status            {m['status']} ({m['reason']})",
        f"goal              {goal}",
        f"contacts          agent-obstacle {m['contacts_agent_obstacle']}, "
        f"agent-agent {m['contacts_agent_agent']}, agent-wall {m['contacts_agent_wall']}",
        f"min clearance     {m['min_clearance']:.3f} m "
        f"(obstacles {m['min_clearance_obstacle']:.3f} m, agents "
        f"{m['min_clearance_agents']:.3f} m"
        + ("" if walls is None else f", walls {walls:.3f} m") + ")",
        f"formation error   final {m['final_formation_error']:.3f} m, "
        f"max {m['max_formation_error']:.3f} m",
        f"steps             {m['steps']} ({m['sim_time']:.2f} s simulated in "
        f"{m['wall_time']:.2f} s)",
    ]
    if "safety_periods" in m:
        lines.append(f"safety filter     changed inputs in {m['safety_interventions']} of "
                     f"{m['safety_periods']} periods (largest change "
                     f"{m['safety_largest_change']:.3f} m/s^2), infeasible in "
                     f"{m['safety_infeasible_periods']}, smallest barrier "
                     f"{m['safety_smallest_barrier']:.4g} m^2")
    if "escape_episodes" in m:
        lines.append(f"escape            {m['escape_episodes']} boundary followings")
    if folder is not None:
        lines.append(f"output            {folder}")
        if (folder / "frames").is_dir():
            lines.append(f"frames            {folder / 'frames'}")
    return "\n".join(lines)


def _load(args: argparse.Namespace) -> Scenario:
    from .scenario.load import library_file

    args.scenario = str(library_file(args.scenario))     # a library name: its file
    scenario = load_scenario(args.scenario)
    if args.overrides:
        scenario = scenario.with_overrides(dict(parse_override(o) for o in args.overrides))
    return scenario


def _check(args: argparse.Namespace) -> int:
    from .scenario.stability import check

    report = check(_load(args))
    print(report)
    return EXIT_OK if report.ok else EXIT_FAILED


def _run(args: argparse.Namespace) -> int:
    from .scenario.stability import check
    from .sim.loop import simulate

    scenario = _load(args)
    failed = [] if args.allow_unstable else check(scenario).failures
    if failed:
        print(f"pmform: refusing to run {args.scenario}: {failed[0].name} fails "
              f"({failed[0].detail}); details: pmform check; run anyway: --allow-unstable",
              file=sys.stderr)
        return EXIT_FAILED
    out = _run_folder(args, scenario)
    progress = not args.quiet and sys.stderr.isatty()
    if not args.quiet:
        from .sim.kernels import announce_compilation

        announce_compilation()
    result = _user_code(args.scenario, lambda: simulate(scenario, progress=progress))
    result.save(out, frames_every=args.frames_every, progress=progress)
    if not args.quiet:
        print(format_summary(result, out))
    contacts = result.contact_count()
    if args.max_contacts is not None and contacts > args.max_contacts:
        print(f"pmform: {contacts} contact episodes, more than --max-contacts "
              f"{args.max_contacts}", file=sys.stderr)
        return EXIT_FAILED
    return EXIT_FAILED if result.metrics["status"] in ("diverged", "stalled") else EXIT_OK


def _run_folder(args: argparse.Namespace, scenario: Scenario) -> Path:
    """Where ``pmform run`` writes, checked before simulating: ``--out``, or the first of
    ``runs/<stem>``, ``runs/<stem>-2``... that is free or holds this same run."""
    if args.out is not None:
        if not args.out.strip():
            raise ScenarioError("command line", "--out", args.out, "a folder name")
        folders.check_target(args.out, "run")
        return Path(args.out)
    digest = scenario.digest()
    out = folders.free_folder("runs", Path(args.scenario).stem, "run",
                              lambda marker: marker.get("scenario") == digest)
    first = Path("runs") / folders.safe_name(Path(args.scenario).stem)
    if out != first and not args.quiet:
        print(f"pmform: {first} holds another run; writing {out}", file=sys.stderr)
    return out


def _user_code(file: str, work: Callable[[], _T]) -> _T:
    """``work()``; an exception raised from the code of the scenario file ``file`` (a
    ``.py`` file: its hooks, events, controllers) is that code's error (exit code 3), not
    pmform's."""
    try:
        return work()
    except PmformError:
        raise
    except Exception as exc:
        if _raised_in(exc, file):
            raise ScriptError(file, exc, "during the run") from exc
        raise


def _raised_in(exc: BaseException, file: str) -> bool:
    """Whether ``file`` (a ``.py`` scenario file) is among the frames of ``exc``."""
    import traceback

    if not file.endswith(".py"):
        return False
    target = Path(file).resolve()
    return any(Path(f.filename).resolve() == target
               for f in traceback.extract_tb(exc.__traceback__))


def _render(args: argparse.Namespace) -> int:
    from .output import render
    from .output.result import Result

    problem = args.video and render.video_support(args.video)
    if problem:
        print(f"pmform: error: {problem}", file=sys.stderr)
        return EXIT_BAD_INPUT
    result = Result.load(args.run_dir)
    folder = Path(args.run_dir) / "frames"
    folders.check_target(folder, "frames", field="frames folder")
    if args.video:
        folders.check_file(args.video, owner=args.run_dir)
    frames = render.render_frames(
        result, folder, every=args.every, workers=args.workers,
        style=render.FrameStyle(heatmap=not args.no_heatmap), graph=not args.no_graph,
        progress=not args.quiet and sys.stderr.isatty())
    if args.video:
        render.write_video(frames, args.video, fps=args.fps, owner=args.run_dir)
    if not args.quiet:
        print(f"{len(frames)} frames in {folder}" + (f", video {args.video}" if args.video
                                                      else ""))
    return EXIT_OK


def _resumable(work: Callable[[argparse.Namespace], bool], args: argparse.Namespace) -> int:
    """Exit code of a command of many runs (``work(args)``: True when all completed); an
    interruption keeps the finished runs, and the same command resumes."""
    try:
        return EXIT_OK if work(args) else EXIT_FAILED
    except KeyboardInterrupt:
        print("pmform: interrupted; finished runs are kept, the same command resumes",
              file=sys.stderr)
        return EXIT_INTERRUPTED


def _sweep(args: argparse.Namespace) -> int:
    from .sweeps.command import main

    return _resumable(main, args)


def _compare(args: argparse.Namespace) -> int:
    from .sweeps.compare import main

    return _resumable(main, args)


def _scenarios(args: argparse.Namespace) -> int:
    folder = Path(args.folder)
    if not folder.is_dir():
        print(f"pmform: error: {folder}: no such folder of scenarios", file=sys.stderr)
        return EXIT_BAD_INPUT
    for path, description in library(folder):
        print(f"{path.name:<24} {description}")
    return EXIT_OK


_COMMANDS = {"run": _run, "check": _check, "render": _render, "sweep": _sweep,
             "compare": _compare, "scenarios": _scenarios}


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``pmform`` console script."""
    args = _parser().parse_args(argv)
    try:
        if args.command == "keys":
            print(describe_keys())
            return EXIT_OK
        return _COMMANDS[args.command](args)
    except PmformError as exc:
        _report(args, exc, str(exc))
        return exc.exit_code
    except KeyboardInterrupt:
        print("pmform: interrupted; nothing half-written was left", file=sys.stderr)
        return EXIT_INTERRUPTED
    except RecursionError as exc:  # input nested so deep that no check could see it
        _report(args, exc, f"input nested too deeply to read ({exc})")
        return EXIT_BAD_INPUT
    except Exception as exc:
        _report(args, exc, f"internal error, please report it: {type(exc).__name__}: "
                f"{' '.join(str(exc).split())}")
        return EXIT_INTERNAL


def _report(args: argparse.Namespace, exc: BaseException, line: str) -> None:
    """One line on stderr; with ``--traceback`` the trace first (of the user's own error
    when pmform wrapped one)."""
    if getattr(args, "traceback", False):
        import traceback

        cause = exc.error if isinstance(exc, ScriptError) else exc
        traceback.print_exception(cause, file=sys.stderr)
    print(f"pmform: error: {line}", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
