"""What a sweep reports: ``results.csv`` (one row per run), the aggregate over the runs that
share their parameters (``summary.csv`` and the table printed at the end) and
``summary.png``.

The summary metrics (:data:`SUMMARY_METRICS`, chosen with ``pmform sweep --summary``) are
each a number per run; a point of the swept parameters shows their mean over its runs
(seeds, further parameters) with the spread: the population standard deviation, the
minimum and the maximum. The colour of a heat map shows a metric only where its cells
differ meaningfully (:func:`colour_scale`); otherwise the panel is grey and says so.
"""

from __future__ import annotations

import csv
import difflib
import io
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import SweepError
from .spec import SEED, SweepSpec
from .store import write_file

if TYPE_CHECKING:
    from collections.abc import Callable, Iterable

    from matplotlib.axes import Axes
    from matplotlib.collections import PathCollection
    from matplotlib.figure import Figure
    from matplotlib.image import AxesImage


FAILED_STATUSES = ("diverged", "stalled", "error")  # as pmform run: exit code 1
CONTACT_KINDS = ("agent_obstacle", "agent_agent", "agent_wall")
"""The kinds of contact a run counts (``metrics.json``: ``contacts_<kind>``)."""
RELATIVE_THRESHOLD = 0.05
"""Cells of a continuous metric whose means span less than this share of their mean
magnitude (or less than the metric's resolution) are drawn without a colour scale."""


@dataclass(frozen=True)
class SummaryMetric:
    """A number per run that a sweep summarises.

    Attributes
    ----------
    name : str
        The name ``--summary`` takes.
    label : str
        The panel title.
    unit : str
        The unit of the values (``""`` for counts and shares).
    value : callable
        ``value(row)``: the number of one run (a row of ``results.csv`` as a dict with
        Python values), or None when the run does not count for this metric.
    kind : str
        ``"share"`` (a 0/1 value per run: the mean is a share, colours over [0, 1]),
        ``"count"`` (colours over [0, the largest mean]) or ``"value"`` (colours over the
        smallest to the largest mean).
    resolution : float
        The smallest difference between cells worth a colour.
    relative : float
        The smallest difference worth a colour as a share of the mean magnitude (0 for
        shares and counts: any difference of those counts).
    description : str
        What is counted, for ``--summary`` and the documentation.
    """

    name: str
    label: str
    unit: str
    value: Callable[[dict], float | None]
    kind: str
    resolution: float
    relative: float
    description: str


def _ran(row: dict) -> bool:
    return row.get("status") != "error"


def _settled(row: dict) -> bool:
    return row.get("status") not in ("error", "diverged")


def total_contacts(row: dict) -> int:
    """Contact episodes of one run, of every kind (:data:`CONTACT_KINDS`)."""
    return sum(int(row.get(f"contacts_{kind}") or 0) for kind in CONTACT_KINDS)


def _success(row: dict) -> float:
    return float(_ran(row) and bool(row.get("reached_goal")) and total_contacts(row) == 0)


def _reached(row: dict) -> float:
    return float(bool(row.get("reached_goal")))


def _contacts(row: dict) -> float | None:
    return float(total_contacts(row)) if _ran(row) else None


def _contacts_of(kind: str) -> Callable[[dict], float | None]:
    def value(row: dict) -> float | None:
        return float(row.get(f"contacts_{kind}") or 0) if _ran(row) else None
    return value


def _time_to_goal(row: dict) -> float | None:
    return row.get("time_to_goal") if row.get("reached_goal") else None


def _settled_metric(key: str) -> Callable[[dict], float | None]:
    def value(row: dict) -> float | None:
        return row.get(key) if _settled(row) else None
    return value


def _metrics() -> dict[str, SummaryMetric]:
    share, count, value = "share", "count", "value"
    rows = [
        ("success", "success (goal, no contact)", "", _success, share, 1e-9, 0.0,
         "share of runs that reached the goal with no contact of any kind"),
        ("reached", "goal reached", "", _reached, share, 1e-9, 0.0,
         "share of runs that reached the goal, contacts or not"),
        ("contacts", "contacts (all kinds)", "", _contacts, count, 1e-9, 0.0,
         "contact episodes per run, agent-obstacle + agent-agent + agent-wall"),
        *((f"contacts_{kind}", f"{kind.replace('_', '-')} contacts", "", _contacts_of(kind),
           count, 1e-9, 0.0, f"{kind.replace('_', '-')} contact episodes per run")
          for kind in CONTACT_KINDS),
        ("time_to_goal", "time to goal", "s", _time_to_goal, value, 0.1, RELATIVE_THRESHOLD,
         "time to goal, over the runs that reached it"),
        ("min_clearance", "min clearance", "m", _settled_metric("min_clearance"), value, 0.05,
         RELATIVE_THRESHOLD, "smallest gap to an obstacle, a wall or a teammate "
         "(negative: overlap)"),
        ("min_clearance_obstacle", "min clearance to obstacles", "m",
         _settled_metric("min_clearance_obstacle"), value, 0.05, RELATIVE_THRESHOLD,
         "smallest agent-obstacle gap"),
        ("min_clearance_agents", "min clearance between agents", "m",
         _settled_metric("min_clearance_agents"), value, 0.05, RELATIVE_THRESHOLD,
         "smallest agent-agent gap"),
        ("min_clearance_walls", "min clearance to walls", "m",
         _settled_metric("min_clearance_walls"), value, 0.05, RELATIVE_THRESHOLD,
         "smallest agent-wall gap (scenarios with walls)"),
        ("formation_error", "final formation error", "m",
         _settled_metric("final_formation_error"), value, 0.01, RELATIVE_THRESHOLD,
         "formation error at the end of the run (final_formation_error)"),
        ("max_formation_error", "max formation error", "m",
         _settled_metric("max_formation_error"), value, 0.01, RELATIVE_THRESHOLD,
         "largest formation error of the run, the start included"),
        ("goal_distance", "final distance to goal", "m",
         _settled_metric("final_goal_distance"), value, 0.05, RELATIVE_THRESHOLD,
         "distance of the formation to the target at the end"),
        ("avoiding_fraction", "time spent avoiding", "", _settled_metric("avoiding_fraction"),
         value, 0.01, 0.0, "share of agent-time in an avoiding mode"),
    ]
    return {row[0]: SummaryMetric(*row) for row in rows}


SUMMARY_METRICS: dict[str, SummaryMetric] = _metrics()
"""Every metric ``--summary`` can choose, by name. Runs that raised count for ``success``
and ``reached`` (as failures) only; diverged runs count for neither clearances nor
formation errors."""
DEFAULT_SUMMARY = ("success", "contacts", "min_clearance", "time_to_goal")
"""The metrics summarised when none are chosen."""


def parse_summary(text: str, source: str = "command line") -> tuple[str, ...]:
    """The metric names of ``--summary``: names of :data:`SUMMARY_METRICS` separated by
    commas, in order, each once.

    Raises
    ------
    SweepError
        Naming the first unknown name (with a guess when one is close), or an empty list.

    Examples
    --------
    >>> parse_summary("success, contacts,min_clearance")
    ('success', 'contacts', 'min_clearance')
    """
    names = [name.strip() for name in text.split(",")]
    expected = "metric names separated by commas, from " + ", ".join(SUMMARY_METRICS)
    if not any(names):
        raise SweepError(source, "--summary", text, expected)
    for name in names:
        if name not in SUMMARY_METRICS:
            close = difflib.get_close_matches(name, list(SUMMARY_METRICS), n=1, cutoff=0.6)
            raise SweepError(source, "--summary", name, expected,
                             f"did you mean {close[0]}?" if close else "")
    return tuple(dict.fromkeys(names))


def write_table(rows: list[dict], path: Path) -> None:
    names = list(dict.fromkeys(key for row in rows for key in row))
    if "error" in names:
        names.append(names.pop(names.index("error")))
    _write_csv(rows, names or ["run"], path)


def _write_csv(rows: list[dict], names: list[str], path: Path) -> None:
    text = io.StringIO(newline="")
    writer = csv.DictWriter(text, fieldnames=names)
    writer.writeheader()
    writer.writerows({k: _cell(v) for k, v in row.items()} for row in rows)
    write_file(path, text.getvalue().encode())


def _cell(value: Any) -> Any:
    return json.dumps(value) if isinstance(value, list | dict) else value


STATISTICS = ("mean", "std", "min", "max", "n")
"""The columns of each metric in the aggregate: ``<metric>_mean`` and so on; ``n`` is the
number of runs counted (time to goal: the runs that reached it), the others are NaN when
it is 0."""


def aggregate(rows: list[dict], keys: list[str],
              metrics: Iterable[str] = DEFAULT_SUMMARY) -> list[dict]:
    """Group ``rows`` by the values of ``keys`` (first appearance order).

    Parameters
    ----------
    rows : list of dict
        The rows of ``results.csv``, with Python values (as :func:`pmform.sweep` returns).
    keys : list of str
        The parameters that make a point; the rows sharing them (other seeds, further
        parameters) are pooled.
    metrics : iterable of str
        Names of :data:`SUMMARY_METRICS`.

    Returns
    -------
    list of dict
        Per group: the values of ``keys``, ``runs``, ``failed`` (diverged, stalled or
        raised) and for every metric ``m`` its :data:`STATISTICS` over the runs counted:
        ``m_mean``, ``m_std`` (population standard deviation, ``ddof = 0``), ``m_min``,
        ``m_max`` and ``m_n``.
    """
    chosen = [SUMMARY_METRICS[m] for m in metrics]
    groups: dict[str, list[dict]] = {}
    for row in rows:
        groups.setdefault(json.dumps([row.get(k) for k in keys]), []).append(row)
    table = []
    for members in groups.values():
        group = {**{k: members[0].get(k) for k in keys}, "runs": len(members),
                 "failed": sum(r.get("status") in FAILED_STATUSES for r in members)}
        for metric in chosen:
            values = [metric.value(r) for r in members]
            group.update(_statistics(metric.name, [float(v) for v in values if v is not None
                                                   and math.isfinite(v)]))
        table.append(group)
    return table


def _statistics(name: str, values: list[float]) -> dict[str, float]:
    if not values:
        return {f"{name}_{s}": (0 if s == "n" else math.nan) for s in STATISTICS}
    array = np.array(values)
    return {f"{name}_mean": float(array.mean()), f"{name}_std": float(array.std()),
            f"{name}_min": float(array.min()), f"{name}_max": float(array.max()),
            f"{name}_n": len(values)}


def write_summary(table: list[dict], keys: list[str], metrics: Iterable[str],
                  path: Path) -> None:
    """Write the aggregate ``table`` (of :func:`aggregate`) as ``summary.csv``: the columns
    ``keys``, ``runs``, ``failed`` and ``<metric>_<statistic>`` per metric; lists as JSON,
    missing statistics as ``nan``."""
    names = [*keys, "runs", "failed",
             *(f"{m}_{s}" for m in metrics for s in STATISTICS)]
    _write_csv(table, names, path)


def plot_params(spec: SweepSpec) -> list[str]:
    """The parameters the summary is shown over: the swept ones but the seed (averaged
    over), or the seed alone when nothing else is swept."""
    return [p for p in spec.paths if p != SEED] or spec.paths


def format_table(rows: list[dict], keys: list[str], limit: int = 30,
                 metrics: Iterable[str] = DEFAULT_SUMMARY) -> str:
    """The summary table printed at the end of ``pmform sweep``: one line per point of
    ``keys`` (seeds pooled) with runs, failed and each metric as ``mean ± std`` (shares as
    ``k/n``), at most ``limit`` lines."""
    metrics = list(metrics)
    table = aggregate(rows, keys, metrics)
    head = [*keys, "runs", "failed", *metrics]
    body = [[show_value(g[k]) for k in [*keys, "runs", "failed"]]
            + [cell_text(SUMMARY_METRICS[m], g, sep=" ") for m in metrics]
            for g in table[:limit]]
    widths = [max(len(h), *(len(line[i]) for line in body)) if body else len(h)
              for i, h in enumerate(head)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(head, widths, strict=True)).rstrip()]
    lines += ["  ".join(c.ljust(w) for c, w in zip(line, widths, strict=True)).rstrip()
              for line in body]
    if len(table) > limit:
        lines.append(f"... {len(table) - limit} more points in summary.csv")
    return "\n".join(lines)


def show_value(value: object) -> str:
    if isinstance(value, float):
        return "-" if math.isnan(value) else f"{value:.4g}"
    return json.dumps(value) if isinstance(value, list) else str(value)


def cell_text(metric: SummaryMetric, group: dict, sep: str = "\n") -> str:
    """One point of ``metric`` as the table and the plot show it: ``k/n`` for a share,
    else the mean and, over more than one run, ``± std`` (with ``(n of runs)`` when fewer
    runs counted than the point has); ``-`` when no run counted."""
    n, runs = group[f"{metric.name}_n"], group["runs"]
    mean = group[f"{metric.name}_mean"]
    if not n:
        return "-"
    if metric.kind == "share":
        return f"{round(mean * n)}/{n}"
    text = show_value(mean)
    if n > 1:
        text += f"{sep}±{_spread(group[f'{metric.name}_std'])}"
    return text + (f" ({n} of {runs})" if n < runs else "")


def _spread(value: float) -> str:
    """Two significant digits, without an exponent from 1e-6 to 1e6."""
    if value == 0 or not 1e-6 <= abs(value) < 1e6:
        return f"{value:.2g}"
    return np.format_float_positional(value, precision=2, unique=False, fractional=False,
                                      trim="-")


@dataclass(frozen=True)
class ColourScale:
    """The colour limits of one metric's panel.

    Attributes
    ----------
    low, high : float
        The values at the ends of the colour map.
    uniform : bool
        The cells do not differ meaningfully: the panel is drawn in one neutral colour,
        without a colour bar, and ``note`` says why.
    note : str
        What the panel title adds (empty when the colours are shown).
    """

    low: float
    high: float
    uniform: bool
    note: str = ""


def colour_scale(metric: SummaryMetric, means: Iterable[float]) -> ColourScale:
    """The colour limits of ``metric`` over the cell ``means``.

    The rule: the cells differ meaningfully when their means span at least
    ``max(metric.relative * mean magnitude, metric.resolution)`` (5 % of the mean for
    times, clearances and formation errors, with a floor of 0.1 s, 5 cm and 1 cm; any
    difference for shares and counts). Then the colours run over [0, 1] for a share,
    [0, the largest mean] for a count and the smallest to the largest mean otherwise.
    Otherwise the scale is ``uniform``: one neutral colour and a note giving the spread.

    Examples
    --------
    >>> colour_scale(SUMMARY_METRICS["time_to_goal"], [71.16, 71.45, 71.52]).note
    'uniform: cells within 0.36 s (0.5 % of the mean)'
    >>> colour_scale(SUMMARY_METRICS["success"], [0.0, 0.75, 1.0])
    ColourScale(low=0.0, high=1.0, uniform=False, note='')
    """
    values = np.array([v for v in means if math.isfinite(v)], dtype=float)
    if not values.size:
        return ColourScale(0.0, 1.0, True, "no run counted")
    low, high = float(values.min()), float(values.max())
    spread, centre = high - low, float(np.abs(values).mean())
    threshold = max(metric.relative * centre, metric.resolution)
    if spread < threshold:
        unit = f" {metric.unit}" if metric.unit else ""
        if spread == 0:
            shown = f"{100 * low:.0f} %" if metric.kind == "share" else show_value(low) + unit
            note = f"uniform: every cell {shown}"
        else:
            share = f" ({100 * spread / centre:.1f} % of the mean)" if centre > 0 else ""
            note = f"uniform: cells within {spread:.2g}{unit}{share}"
        return ColourScale(low - threshold / 2, high + threshold / 2, True, note)
    if metric.kind == "share":
        return ColourScale(0.0, 1.0, False)
    if metric.kind == "count":
        return ColourScale(0.0, high, False)
    return ColourScale(low, high, False)


_NEUTRAL = "#e3e3e3"


def plot_summary(rows: list[dict], params: list[str], path: Path, *,
                 metrics: Iterable[str] = DEFAULT_SUMMARY, dpi: int = 110) -> None:
    """Save ``summary.png`` (:func:`summary_figure`) and, beside it, ``summary.csv``: the
    aggregate of ``metrics`` over the points of all ``params`` (:func:`write_summary`).
    Nothing is written without rows or parameters."""
    if not rows or not params:
        return
    metrics = list(metrics)
    write_summary(aggregate(rows, params, metrics), params, metrics,
                  path.with_name("summary.csv"))
    fig = summary_figure(rows, params, metrics)
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=dpi)
    os.replace(tmp, path)


def summary_figure(rows: list[dict], params: list[str],
                   metrics: Iterable[str] = DEFAULT_SUMMARY) -> Figure:
    """The figure of ``summary.png``: one panel per metric (its axes labelled with the
    metric's name, ``Axes.get_label()``), a heat map over the first two ``params`` (a
    scatter when their values do not form a full grid) or a line over one, each point the
    mean over the runs that share its values, annotated with its :func:`cell_text` (up to
    100 cells; 30 points of a scatter) and coloured by :func:`colour_scale`. A line shows
    ± std as error bars and the minimum to maximum as a band."""
    from matplotlib.figure import Figure  # the Agg canvas, no pyplot state

    metrics = list(metrics)
    keys = params[:2]
    table = aggregate(rows, keys, metrics)
    columns = len(metrics) if len(metrics) <= 3 else 2 if len(metrics) == 4 else 3
    lines = -(-len(metrics) // columns)
    fig = Figure(figsize=(5.0 * columns, 4.2 * lines + 0.4), layout="constrained")
    axes = fig.subplots(lines, columns, squeeze=False).ravel()
    for ax in axes[len(metrics):]:
        ax.remove()
    grey = False
    for ax, name in zip(axes, metrics, strict=False):
        metric = SUMMARY_METRICS[name]
        means = np.array([g[f"{name}_mean"] for g in table], dtype=float)
        scale = colour_scale(metric, means)
        grey |= scale.uniform and len(keys) == 2
        unit = f" ({metric.unit})" if metric.unit else ""
        ax.set_label(name)
        ax.set_title(metric.label + unit + (f"\n{scale.note}" if scale.note else ""),
                     fontsize=10)
        ax.set_xlabel(keys[0])
        texts = [cell_text(metric, g) for g in table]
        x = _Axis([g[keys[0]] for g in table])
        if len(keys) == 1:
            _line(ax, x, metric, table, scale, texts)
            continue
        ax.set_ylabel(keys[1])
        shown = _heat_map(ax, x, _Axis([g[keys[1]] for g in table]), means, scale, texts)
        if not scale.uniform:
            fig.colorbar(shown, ax=ax)
    varied = [p for p in dict.fromkeys([*params[2:], SEED]) if p not in keys
              and len(aggregate(rows, [*keys, p], ())) > len(table)]
    parts = [f"{len(rows)} runs",
             *([f"each point: mean ± std over {', '.join(varied)}"] if varied else []),
             *(["grey: no meaningful difference between points"] if grey else [])]
    fig.suptitle(_wrap(parts, int(11 * fig.get_figwidth())), fontsize=11)
    return fig


def _wrap(parts: list[str], width: int) -> str:
    """``parts`` joined by ``"; "``, a new line wherever a line would pass ``width``
    characters (a title no wider than its figure)."""
    lines = [parts[0]]
    for part in parts[1:]:
        if len(lines[-1]) + 2 + len(part) > width:
            lines.append(part)
        else:
            lines[-1] += f"; {part}"
    return "\n".join(lines)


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


def _line(ax: Axes, x: _Axis, metric: SummaryMetric, table: list[dict], scale: ColourScale,
          texts: list[str]) -> None:
    """A metric over one parameter: means with ± std error bars, the min-max band, and
    y-limits that do not stretch a uniform line."""
    order = np.argsort(x.coords, kind="stable")
    stat = {s: np.array([g[f"{metric.name}_{s}"] for g in table], dtype=float)[order]
            for s in ("mean", "std", "min", "max")}
    coords = x.coords[order]
    ax.fill_between(coords, stat["min"], stat["max"], color="C0", alpha=0.15, lw=0,
                    label="min-max")
    ax.errorbar(coords, stat["mean"], yerr=stat["std"], fmt="o-", capsize=3,
                label="mean ± std")
    if len(coords) <= 30:
        for cx, cy, text in zip(coords, stat["mean"], [texts[i] for i in order], strict=True):
            if math.isfinite(cy):
                ax.annotate(text, (cx, cy), textcoords="offset points", xytext=(4, 4),
                            fontsize=8)
    if metric.kind == "share":
        ax.set_ylim(-0.05, 1.05)
    elif scale.uniform:
        spread = np.concatenate([stat["min"], stat["max"], [scale.low, scale.high]])
        spread = spread[np.isfinite(spread)]
        pad = 0.1 * (spread.max() - spread.min())
        ax.set_ylim(spread.min() - pad, spread.max() + pad)
    ax.margins(x=0.08)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    x.label(ax.set_xticks)


def _heat_map(ax: Axes, x: _Axis, y: _Axis, values: np.ndarray, scale: ColourScale,
              texts: list[str]) -> PathCollection | AxesImage:
    from matplotlib.colors import ListedColormap

    cmap = ListedColormap([_NEUTRAL]) if scale.uniform else "viridis"
    if len(x.levels) * len(y.levels) != len(values):  # not a full grid: random or zipped
        x.label(ax.set_xticks)
        y.label(ax.set_yticks)
        shown = ax.scatter(x.coords, y.coords, c=values, cmap=cmap, s=36, edgecolors="0.3",
                           vmin=scale.low, vmax=scale.high)
        if len(values) <= 30:
            for cx, cy, text in zip(x.coords, y.coords, texts, strict=True):
                ax.annotate(text, (cx, cy), textcoords="offset points", xytext=(4, 4),
                            fontsize=7)
        return shown
    rows, cols = np.searchsorted(y.levels, y.coords), np.searchsorted(x.levels, x.coords)
    grid = np.full((len(y.levels), len(x.levels)), np.nan)
    grid[rows, cols] = values
    shown = ax.imshow(grid, origin="lower", aspect="auto", cmap=cmap, vmin=scale.low,
                      vmax=scale.high)
    if grid.size <= 100:
        shade = shown.norm(grid)
        for row, col, value, text in zip(rows, cols, values, texts, strict=True):
            dark = not scale.uniform and math.isfinite(value) and shade[row, col] < 0.6
            ax.text(col, row, text, ha="center", va="center", fontsize=8,
                    color="0.5" if not math.isfinite(value) else "w" if dark else "k")
    x.label(ax.set_xticks, cells=True)
    y.label(ax.set_yticks, cells=True)
    return shown
