"""Regenerate the report's figure sequence from the bundled paper scenario.

Usage::

    python scripts/reproduce_paper.py OUTDIR

Simulates ``pmform.PAPER_SCENARIO`` and saves, in OUTDIR, one frame at each of the five
moments the report shows, each picked from the run's own events rather than from fixed times:

    1_start.png      start of formation: the first sample
    2_formed.png     formation completed: the first sample, before any agent avoids, with the
                     formation error below goal.formation_tolerance
    3_avoiding.png   avoiding the obstacle: the closest approach to an obstacle among the
                     samples in which some agent is in avoid mode
    4_reformed.png   back in formation: the first sample after the last avoiding one with the
                     formation error below the tolerance again
    5_goal.png       goal reached: the sample at metrics["time_to_goal"]

plus ``sequence.png`` (all five on one sheet), ``instants.json`` (name, caption, sample and
time of each) and the run's output folder ``run/``. Exits with 1 and says which moment is
missing when the run lacks one of them. OUTDIR must be new, empty, or an earlier OUTDIR of
this script (which is then replaced): anything else is refused with exit code 2 before the
simulation starts (see ``pmform.output.folders``).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

import pmform
from pmform import folders
from pmform.core.modes import AVOIDING
from pmform.output.render import FrameRenderer, contact_sheet


@dataclass(frozen=True)
class Instant:
    """One moment of the sequence: ``name`` (file stem), ``caption``, recorded ``sample``
    and its ``time`` (s)."""

    name: str
    caption: str
    sample: int
    time: float


def pick_instants(result: pmform.Result) -> list[Instant]:
    """The five moments of the report's sequence, in time order (see the module docstring).

    Raises
    ------
    ValueError
        Naming the moment the run does not have.
    """
    t, error = result.t, result.formation_error
    tolerance = result.scenario.data["goal"]["formation_tolerance"]
    avoiding = (result.modes == AVOIDING).any(axis=1)
    formed = (error < tolerance) & ~avoiding
    if not avoiding.any():
        raise ValueError("no agent ever enters avoid mode: no 'avoiding the obstacle' moment")
    during = np.flatnonzero(avoiding)
    first_avoid, last_avoid = during[0], during[-1]

    def first(mask: np.ndarray, what: str) -> int:
        hits = np.flatnonzero(mask)
        if not len(hits):
            raise ValueError(f"the run has no '{what}' moment")
        return int(hits[0])

    before = np.arange(len(t)) < first_avoid
    after = np.arange(len(t)) > last_avoid
    if not result.metrics.get("reached_goal"):
        raise ValueError(f"the goal was not reached ({result.metrics.get('reason')}): "
                         f"no 'goal reached' moment")
    samples = {
        "start": 0,
        "formed": first(formed & before, "formation completed before the obstacle"),
        "avoiding": int(during[np.argmin(result.clearance_obstacle[during])]),
        "reformed": first(formed & after, "back in formation"),
        "goal": int(np.searchsorted(t, result.metrics["time_to_goal"] - 1e-9)),
    }
    captions = {"start": "start of formation", "formed": "formation completed",
                "avoiding": "avoiding the obstacle", "reformed": "back in formation",
                "goal": "goal reached"}
    return [Instant(f"{number}_{name}", captions[name], k, float(t[k]))
            for number, (name, k) in enumerate(samples.items(), start=1)]


def reproduce(outdir: str | Path) -> list[Instant]:
    """Simulate the paper scenario and write the sequence into ``outdir`` (written complete
    under a temporary name, then renamed into place)."""
    folders.check_target(outdir, "figures", field="OUTDIR")
    result = pmform.simulate(pmform.load_scenario(pmform.PAPER_SCENARIO))
    instants = pick_instants(result)

    def fill(tmp: Path) -> None:
        result.save(tmp / "run")
        renderer = FrameRenderer(result)
        images = [renderer.save(i.sample, tmp / f"{i.name}.png", title=i.caption)
                  for i in instants]
        contact_sheet(images, [f"{i.caption}, t = {i.time:.1f} s" for i in instants],
                      tmp / "sequence.png", columns=3)
        (tmp / "instants.json").write_text(
            json.dumps([asdict(i) for i in instants], indent=2) + "\n", encoding="utf-8")

    folders.write_folder(outdir, "figures", fill, field="OUTDIR")
    return instants


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("outdir", help="folder for the five PNGs, sequence.png and run/")
    args = parser.parse_args(argv)
    try:
        instants = reproduce(args.outdir)
    except pmform.ScenarioError as exc:
        print(f"reproduce_paper: error: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"reproduce_paper: {exc}", file=sys.stderr)
        return 1
    for i in instants:
        print(f"{i.name + '.png':<16} t = {i.time:6.2f} s   {i.caption}")
    print(f"{'sequence.png':<16} all five")
    return 0


if __name__ == "__main__":
    sys.exit(main())
