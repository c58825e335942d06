"""The outcome of a run: recorded arrays, contact episodes and metrics, saved to a folder.

An output folder holds::

    scenario.toml   the resolved scenario (the run can be repeated from it exactly; for a
                    scripted scenario, its data part, whose first line names the script file)
    result.npz      the recorded arrays (NumPy, no pickles)
    contacts.csv    one row per contact episode
    metrics.json    the summary metrics (see pmform.metrics); non-finite numbers as null
    trajectory.png  paths, obstacles and target
    metrics.png     formation error, clearance, speeds and modes against time
    frames/         frame_00000.png... when asked for (see pmform.output.render.render_frames)

    .pmform.json    the marker listing what pmform wrote (see pmform.folders)

Folders are written under a temporary name and renamed into place when complete, so a folder
with the final name is never half-written; ``save`` replaces only an earlier run folder of
pmform's own, never a folder holding anything else.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core.contacts import CONTACT_KINDS, ContactEpisode
from ..errors import RunFolderError
from ..scenario import Scenario, load_scenario
from . import folders

ARRAYS = ("t", "positions", "velocities", "modes", "formation_error", "clearance_obstacle",
          "clearance_agents")
OPTIONAL_ARRAYS = ("obstacle_positions", "obstacle_radii", "clearance_walls", "headings",
                   "wheel_speeds")
"""Arrays a run records only when its scenario has moving obstacles, obstacle events, walls
or unicycle robots; None (and absent from result.npz) otherwise."""
CONTACT_FIELDS = tuple(f.name for f in dataclasses.fields(ContactEpisode))


@dataclass(eq=False)
class Result:
    """Recorded run.

    Attributes
    ----------
    scenario : Scenario
    t : (T,) array
        Times of the recorded samples (s).
    positions, velocities : (T, N, 2) arrays
    modes : (T, N) int8 array
        ``control.FORMATION``, ``control.AVOIDING`` or ``control.LEADER``.
    formation_error : (T,) array
        RMS formation error (m), see :func:`pmform.core.formation.formation_error`; for
        unicycle robots, of their points ahead (eq. U1 of :mod:`pmform.core.unicycle`),
        which the controller steers.
    clearance_obstacle, clearance_agents : (T,) arrays
        Smallest surface distance over the physics steps since the previous sample (m).
    contacts : list of ContactEpisode
    metrics : dict
    obstacle_positions : (T, M, 2) array or None
        Where every obstacle was at each sample (nan while absent), when obstacles move or
        script events add, move or remove them; None when they all stand where the
        scenario puts them.
    obstacle_radii : (M,) array or None
        The radii of those M obstacles (the scenario's, then the ones events add).
    clearance_walls : (T,) array or None
        As ``clearance_obstacle``, for agent-wall distances; None without walls.
    headings : (T, N) array or None
        The headings of unicycle robots (rad, as pymunk's body angle: not wrapped); None
        for point masses.
    wheel_speeds : (T, N, 2) array or None
        Their right and left wheel speeds (m/s, eq. U4 of :mod:`pmform.core.unicycle`);
        None for point masses.
    """

    scenario: Scenario
    t: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    modes: np.ndarray
    formation_error: np.ndarray
    clearance_obstacle: np.ndarray
    clearance_agents: np.ndarray
    contacts: list[ContactEpisode] = field(default_factory=list)
    metrics: dict = field(default_factory=dict)
    obstacle_positions: np.ndarray | None = None
    obstacle_radii: np.ndarray | None = None
    clearance_walls: np.ndarray | None = None
    headings: np.ndarray | None = None
    wheel_speeds: np.ndarray | None = None

    def __repr__(self) -> str:
        """One short line: status, agents, simulated time and contacts by kind, e.g.
        ``<Result goal_reached, N=4, 71.52 s, contacts 0 (obstacle 0, agent 0, wall 0)>``."""
        status = str(self.metrics.get("status", "unknown"))[:40]
        end = float(self.t[-1]) if len(self.t) else 0.0
        counts = [self.contact_count(kind) for kind in CONTACT_KINDS]
        kinds = ", ".join(f"{kind.split('-')[1]} {n}"
                          for kind, n in zip(CONTACT_KINDS, counts, strict=True))
        return (f"<Result {status}, N={self.scenario.n_agents}, {end:.2f} s, "
                f"contacts {sum(counts)} ({kinds})>")

    def _repr_html_(self) -> str:
        """The summary a notebook shows: a table of the status, time to goal, contacts by
        kind, minimum clearance and formation error, beside the trajectory plot (a PNG of
        5 x 5 inches at 80 dpi, inline as base64)."""
        import base64
        import html
        import io

        from .render import plot_trajectory

        picture = io.BytesIO()
        figure = plot_trajectory(self, dpi=80, figsize=(5.0, 5.0))
        figure.savefig(picture, format="png", metadata={"Software": None})
        figure.clear()
        image = base64.b64encode(picture.getvalue()).decode("ascii")
        rows = "".join(f"<tr><th style='text-align:left'>{html.escape(name)}</th>"
                       f"<td style='text-align:left'>{html.escape(value)}</td></tr>"
                       for name, value in self._summary_rows())
        return ("<div style='display:flex;gap:1em;align-items:flex-start'>"
                f"<table><caption style='text-align:left'>{html.escape(repr(self))}"
                f"</caption>{rows}</table>"
                f"<img src='data:image/png;base64,{image}' alt='trajectory' width='400'/>"
                "</div>")

    def _summary_rows(self) -> list[tuple[str, str]]:
        """The rows of :meth:`_repr_html_`, from the metrics, or from the arrays for a metric
        that is missing (a Result built by hand)."""
        m = self.metrics
        horizon = float(self.scenario.data["simulation"].get("clearance_horizon", math.inf))

        def value(key: str, fallback: float) -> float:
            found = m.get(key)
            return fallback if found is None else float(found)

        def metres(gap: float) -> str:
            if not math.isfinite(gap):
                return "none"
            return f">= {horizon:.3f} m" if gap >= horizon else f"{gap:.3f} m"

        reason = m.get("reason")
        status = str(m.get("status", "unknown")) + (f" ({reason})" if reason else "")
        to_goal = m.get("time_to_goal")
        gaps = {"obstacles": value("min_clearance_obstacle", self.clearance_obstacle.min()),
                "agents": value("min_clearance_agents", self.clearance_agents.min())}
        if self.clearance_walls is not None:
            gaps["walls"] = value("min_clearance_walls", self.clearance_walls.min())
        clearance = (f"{metres(min(gaps.values()))} ("
                     + ", ".join(f"{name} {metres(gap)}" for name, gap in gaps.items()) + ")")
        error = (f"final {value('final_formation_error', self.formation_error[-1]):.3f} m, "
                 f"max {value('max_formation_error', self.formation_error.max()):.3f} m")
        contacts = ", ".join(f"{kind} {self.contact_count(kind)}" for kind in CONTACT_KINDS)
        return [("status", status),
                ("time to goal", "not reached" if to_goal is None else f"{to_goal:.2f} s"),
                ("contacts", f"{self.contact_count()} ({contacts})"),
                ("min clearance", clearance),
                ("formation error", error),
                ("agents", str(self.scenario.n_agents)),
                ("simulated", f"{float(self.t[-1]):.2f} s, {len(self.t)} samples")]

    def contact_count(self, kind: str | None = None) -> int:
        """Number of contact episodes of ``kind`` ("agent-obstacle", "agent-agent",
        "agent-wall") or all."""
        if kind is not None and kind not in CONTACT_KINDS:
            raise ValueError(f"contact kind {kind!r}: expected one of {CONTACT_KINDS} or None")
        return sum(1 for c in self.contacts if kind is None or c.kind == kind)

    def save(self, folder: str | Path, *, plots: bool = True, frames_every: int | None = None,
             progress: bool = False, arrays: bool = True) -> Path:
        """Write the output folder and return its path.

        ``folder`` may be new, empty, or an earlier run folder pmform wrote (which is then
        replaced); anything else raises :class:`~pmform.errors.OutputError` before anything
        is written (see :mod:`pmform.output.folders`). ``plots`` writes ``trajectory.png`` and
        ``metrics.png``; ``frames_every = K`` also renders every K-th recorded sample into
        ``frames/`` (``progress``: a progress bar). ``arrays=False`` leaves out
        ``result.npz``, the bulk of the folder (as sweeps do by default); such a folder keeps
        scenario, contacts and metrics but :meth:`load` cannot read it.
        """
        def fill(tmp: Path) -> None:
            (tmp / "scenario.toml").write_text(self.scenario.to_toml(), encoding="utf-8")
            if arrays:
                np.savez_compressed(tmp / "result.npz", **{
                    k: getattr(self, k) for k in ARRAYS + OPTIONAL_ARRAYS
                    if getattr(self, k) is not None})
            with open(tmp / "contacts.csv", "w", newline="", encoding="utf-8") as fh:
                writer = csv.writer(fh)
                writer.writerow(CONTACT_FIELDS)
                writer.writerows(dataclasses.astuple(c) for c in self.contacts)
            (tmp / "metrics.json").write_text(
                json.dumps(_finite_or_none(self.metrics), indent=2) + "\n", encoding="utf-8")
            if plots:
                from .render import plot_metrics, plot_trajectory

                plot_trajectory(self, tmp / "trajectory.png")
                plot_metrics(self, tmp / "metrics.png")
            if frames_every is not None:
                from .render import render_frames

                render_frames(self, tmp / "frames", every=frames_every, progress=progress)

        return folders.write_folder(folder, "run", fill, source="Result.save", field="folder",
                                    scenario=self.scenario.digest())

    @classmethod
    def load(cls, folder: str | Path) -> Result:
        """Read an output folder written by :meth:`save`.

        Raises
        ------
        RunFolderError
            When a file is missing, truncated or corrupt, or the arrays do not fit together
            (the message names the file and what is wrong).
        ScenarioError
            When ``scenario.toml`` is not a valid scenario.
        """
        folder = Path(folder)
        if not folder.is_dir():
            raise RunFolderError(str(folder), "(folder)", str(folder),
                                 "a pmform run folder (written by pmform run)")
        missing = [name for name in ("scenario.toml", "result.npz", "contacts.csv",
                                     "metrics.json") if not (folder / name).is_file()]
        if missing:
            raise RunFolderError(str(folder), "(folder)", str(folder),
                                 "a pmform run folder with its arrays", "missing "
                                 + ", ".join(missing) + ("; a sweep writes them with --full"
                                                         if "result.npz" in missing else ""))
        scenario = load_scenario(folder / "scenario.toml")
        arrays = _read_arrays(folder / "result.npz", scenario.n_agents)
        contacts = _read_contacts(folder / "contacts.csv")
        where = folder / "metrics.json"
        try:
            metrics = json.loads(where.read_text(encoding="utf-8"))
        except (ValueError, OSError) as exc:
            raise RunFolderError(str(where), "(file)", where.name,
                                 f"the JSON pmform wrote ({type(exc).__name__}: {exc})"
                                 ) from None
        if not isinstance(metrics, dict) or not isinstance(metrics.get("status"), str):
            raise RunFolderError(str(where), "(file)", metrics,
                                 "a JSON table of metrics with a status")
        return cls(scenario=scenario, contacts=contacts, metrics=metrics, **arrays)


def _read_arrays(path: Path, n: int) -> dict[str, np.ndarray]:
    """The arrays of ``result.npz``, checked to fit together (T samples of N agents)."""
    try:
        with np.load(path, allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in ARRAYS + OPTIONAL_ARRAYS if k in npz}
    except Exception as exc:  # a damaged file can fail in zipfile, zlib or numpy
        raise RunFolderError(str(path), "(file)", path.name, "the arrays pmform wrote "
                             f"({type(exc).__name__}: {exc})") from None
    missing = [k for k in ARRAYS if k not in arrays]
    if missing:
        raise RunFolderError(str(path), "(file)", path.name,
                             f"the arrays {', '.join(ARRAYS)}", f"missing {', '.join(missing)}")
    t = arrays["t"]
    shapes = {"t": (len(t),), "positions": (len(t), n, 2), "velocities": (len(t), n, 2),
              "modes": (len(t), n), **{k: (len(t),) for k in ARRAYS[4:]}}
    if "clearance_walls" in arrays:
        shapes["clearance_walls"] = (len(t),)
    if ("headings" in arrays) != ("wheel_speeds" in arrays):
        raise RunFolderError(str(path), "(file)", path.name, "headings and wheel_speeds "
                             "together, or neither")
    if "headings" in arrays:
        shapes["headings"] = (len(t), n)
        shapes["wheel_speeds"] = (len(t), n, 2)
    if ("obstacle_positions" in arrays) != ("obstacle_radii" in arrays):
        raise RunFolderError(str(path), "(file)", path.name, "obstacle_positions and "
                             "obstacle_radii together, or neither")
    if "obstacle_radii" in arrays:
        m = arrays["obstacle_radii"].shape[:1]
        shapes["obstacle_radii"] = m
        shapes["obstacle_positions"] = (len(t), *m, 2)
    for name, shape in shapes.items():
        array = arrays[name]
        if array.shape != shape or not np.issubdtype(array.dtype, np.number):
            raise RunFolderError(str(path), name, f"{array.dtype} array of shape "
                                 f"{array.shape}", f"numbers of shape {shape} ({len(t)} "
                                 f"samples of the scenario's {n} agents)")
    if len(t) == 0:
        raise RunFolderError(str(path), "t", "(no samples)", "at least one recorded sample")
    return arrays


def _read_contacts(path: Path) -> list[ContactEpisode]:
    """The contact episodes of ``contacts.csv``."""
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            reader = csv.DictReader(fh)
            if tuple(reader.fieldnames or ()) != CONTACT_FIELDS:
                raise ValueError(f"columns {reader.fieldnames}")
            episodes = [ContactEpisode(kind=r["kind"], a=int(r["a"]), b=int(r["b"]),
                                       **{k: float(r[k]) for k in CONTACT_FIELDS[3:]})
                        for r in reader]
        unknown = [e.kind for e in episodes if e.kind not in CONTACT_KINDS]
        if unknown:
            raise ValueError(f"contact kind {unknown[0]!r}")
        return episodes
    except (ValueError, TypeError, OSError, csv.Error) as exc:
        raise RunFolderError(str(path), "(file)", path.name, "the CSV pmform wrote, columns "
                             f"{', '.join(CONTACT_FIELDS)} ({type(exc).__name__}: {exc})"
                             ) from None


def _finite_or_none(metrics: dict) -> dict:
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
            for k, v in metrics.items()}
