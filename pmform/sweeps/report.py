"""What a sweep reports: ``results.csv``, the aggregated table printed at the end, and
``summary.png``."""

from __future__ import annotations

import csv
import io
import json
import math
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .spec import SEED, SweepSpec
from .store import write_file

if TYPE_CHECKING:
    from collections.abc import Callable

    from matplotlib.axes import Axes
    from matplotlib.collections import PathCollection
    from matplotlib.image import AxesImage


FAILED_STATUSES = ("diverged", "stalled", "error")  # as pmform run: exit code 1
SUMMARY_METRICS = (("success", "success rate", (0.0, 1.0)),  # (lower end, least upper end)
                   ("contacts", "mean agent-obstacle contacts", (0.0, 1.0)),
                   ("time_to_goal", "mean time to goal (s)", (None, None)))


def write_table(rows: list[dict], path: Path) -> None:
    names = list(dict.fromkeys(key for row in rows for key in row))
    if "error" in names:
        names.append(names.pop(names.index("error")))
    text = io.StringIO(newline="")
    writer = csv.DictWriter(text, fieldnames=names or ["run"])
    writer.writeheader()
    writer.writerows({k: _cell(v) for k, v in row.items()} for row in rows)
    write_file(path, text.getvalue().encode())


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


def plot_params(spec: SweepSpec) -> list[str]:
    """The parameters the summary is shown over: the swept ones but the seed (averaged
    over), or the seed alone when nothing else is swept."""
    return [p for p in spec.paths if p != SEED] or spec.paths


def format_table(rows: list[dict], keys: list[str], limit: int = 30) -> str:
    """The summary table printed at the end of ``pmform sweep``: one line per point of
    ``keys`` (seeds averaged over), at most ``limit`` lines."""
    table = aggregate(rows, keys)
    head = [*keys, "runs", "failed", "success", "contacts", "time_to_goal"]
    body = [[show_value(g[k]) for k in head] for g in table[:limit]]
    widths = [max(len(h), *(len(line[i]) for line in body)) if body else len(h)
              for i, h in enumerate(head)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(head, widths, strict=True))]
    lines += ["  ".join(c.ljust(w) for c, w in zip(line, widths, strict=True))
              for line in body]
    if len(table) > limit:
        lines.append(f"... {len(table) - limit} more points in results.csv")
    return "\n".join(lines)


def show_value(value: object) -> str:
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
            self.labels = list(dict.fromkeys(show_value(v) for v in values))
            self.coords = np.array([self.labels.index(show_value(v)) for v in values], dtype=float)
        self.levels = np.unique(self.coords)

    def label(self, set_ticks: Callable[..., object], *, cells: bool = False) -> None:
        """Put the value labels on the axis: at the categories, or with ``cells`` at the
        columns (rows) of a heat map."""
        if cells:
            set_ticks(range(len(self.levels)),
                      self.labels or [show_value(float(v)) for v in self.levels])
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
            ax.text(col, row, show_value(float(value)), ha="center", va="center", fontsize=8,
                    color="0.5" if math.isnan(value) else "k" if shade[row, col] > 0.6
                    else "w")
    x.label(ax.set_xticks, cells=True)
    y.label(ax.set_yticks, cells=True)
    return shown
