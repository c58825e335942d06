"""Sweep summaries: the aggregate (mean and spread over seeds) against results.csv computed
by hand, ``--summary`` parsing, the panels and annotations of summary.png, the colour-limit
rule, the layout, and the warning when seeds cannot change anything."""

import argparse
import contextlib
import csv
import doctest
import importlib
import io
import math

import pytest

import pmform
import pmform.cli as cli
from pmform.sim.script import Script
from pmform.sweeps import SweepSpec, collect
from pmform.sweeps.command import seed_warning
from pmform.sweeps.report import (
    DEFAULT_SUMMARY,
    SUMMARY_METRICS,
    aggregate,
    colour_scale,
    parse_summary,
    summary_figure,
)

CHOSEN = ["success", "contacts", "min_clearance", "time_to_goal", "formation_error"]
GRID = {"control.detection_radius": [0.0, 10.0], "control.beta": [1.0, 2.0]}
KEYS = list(GRID)


def _registered(parser):
    return "--summary" in parser._option_string_actions


def _sweep_parser():
    parser = argparse.ArgumentParser()
    cli._sweep_arguments(parser, pmform.PAPER_SCENARIO)
    return parser


def register_summary(patch):
    """Have pmform's parser take ``--summary`` also when pmform/cli.py does not (yet)
    register it itself (pmform.sweeps.command reads ``args.summary``)."""
    original = cli._sweep_arguments

    def with_summary(parser, default):
        original(parser, default)
        if not _registered(parser):
            parser.add_argument("--summary", metavar="METRICS")

    patch.setattr(cli, "_sweep_arguments", with_summary)


@pytest.fixture
def main(monkeypatch):
    """pmform's command line, taking ``--summary``."""
    register_summary(monkeypatch)
    return cli.main


def box_base(folder):
    """A short version of the paper case with random starts in a 14 m box (so that seeds
    matter), the obstacle on the way and the target near: about 0.2 s a run."""
    data = pmform.load_scenario(pmform.PAPER_SCENARIO).data
    data["agents"]["positions"] = None
    data["agents"]["box"] = [0.0, 0.0, 14.0, 14.0]
    data["simulation"]["duration"] = 40.0
    data["obstacles"][0].update(x=22.0, y=22.0, radius=4.0)
    data["goal"].update(x=36.0, y=36.0)
    path = folder / "box.toml"
    path.write_text(pmform.Scenario.from_dict(data).to_toml())
    return path


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    """One 2 x 2 x 3-seed sweep through the command line with --summary; its folder, the
    printed output and the rows (Python values)."""
    folder = tmp_path_factory.mktemp("summary")
    base, out = box_base(folder), folder / "sweep"
    stdout, stderr = io.StringIO(), io.StringIO()
    with pytest.MonkeyPatch.context() as patch, contextlib.redirect_stdout(stdout), \
            contextlib.redirect_stderr(stderr):
        register_summary(patch)
        code = cli.main(["sweep", str(base), *(a for k, v in GRID.items() for a in (
            "--grid", f"{k}={','.join(map(str, v))}")), "--seeds", "3", "--workers", "2",
            "--summary", ",".join(CHOSEN), "--out", str(out)])
    assert code == 0, stderr.getvalue()
    spec = SweepSpec(grid=GRID, seeds=3)
    rows = collect(spec.plan(pmform.load_scenario(base)), out / "runs", spec.paths)
    return {"out": out, "stdout": stdout.getvalue(), "stderr": stderr.getvalue(),
            "rows": rows}


def read_csv(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.mark.parametrize("name", ["pmform.sweeps.report", "pmform.sweeps.command"])
def test_docstring_examples(name):
    module = importlib.import_module(name)
    assert doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE).failed == 0


# --- the aggregate ---------------------------------------------------------------------

def by_hand(results):
    """Mean, population std, min, max and count per (radius, beta) point, from the strings
    of results.csv."""
    groups = {}
    for r in results:
        groups.setdefault((r["control.detection_radius"], r["control.beta"]), []).append(r)
    expected = {}
    for point, members in groups.items():
        contacts = [int(r["contacts_agent_obstacle"]) + int(r["contacts_agent_agent"])
                    + int(r["contacts_agent_wall"]) for r in members]
        values = {
            "success": [float(r["reached_goal"] == "True" and c == 0)
                        for r, c in zip(members, contacts, strict=True)],
            "contacts": [float(c) for c in contacts],
            "min_clearance": [float(r["min_clearance"]) for r in members],
            "time_to_goal": [float(r["time_to_goal"]) for r in members
                             if r["reached_goal"] == "True"],
            "formation_error": [float(r["final_formation_error"]) for r in members],
        }
        stats = {}
        for name, v in values.items():
            mean = sum(v) / len(v)
            stats[name] = {"mean": mean,
                           "std": math.sqrt(sum((x - mean) ** 2 for x in v) / len(v)),
                           "min": min(v), "max": max(v), "n": len(v)}
        expected[(float(point[0]), float(point[1]))] = (len(members), stats)
    return expected


def test_the_aggregate_is_the_mean_and_spread_over_seeds_of_results_csv(swept):
    out = swept["out"]
    expected = by_hand(read_csv(out / "results.csv"))
    summary = read_csv(out / "summary.csv")
    assert len(summary) == len(expected) == 4
    spread = 0.0
    for row in summary:
        runs, stats = expected[(float(row["control.detection_radius"]),
                                float(row["control.beta"]))]
        assert int(row["runs"]) == runs == 3 and int(row["failed"]) == 0
        for name, values in stats.items():
            for stat, value in values.items():
                assert float(row[f"{name}_{stat}"]) == pytest.approx(value, rel=1e-9,
                                                                     abs=1e-12), (name, stat)
        spread = max(spread, float(row["min_clearance_std"]))
    assert spread > 0.1                       # random starts: the seeds do change the runs
    # the Python aggregate of the rows gives the same numbers as the file
    table = aggregate(swept["rows"], KEYS, CHOSEN)
    assert [g["min_clearance_mean"] for g in table] == pytest.approx(
        [float(r["min_clearance_mean"]) for r in summary])


def test_success_needs_the_goal_and_no_contact_of_any_kind():
    base = {"status": "goal_reached", "reached_goal": True, "time_to_goal": 10.0,
            "contacts_agent_obstacle": 0, "contacts_agent_agent": 0, "contacts_agent_wall": 0}
    rows = [{**base, "p": 1}, {**base, "p": 1, "contacts_agent_agent": 2},
            {**base, "p": 1, "contacts_agent_wall": 1},
            {**base, "p": 1, "reached_goal": False, "time_to_goal": None},
            {"status": "error", "error": "boom", "p": 1}]
    (group,) = aggregate(rows, ["p"], ["success", "reached", "contacts", "time_to_goal",
                                       "contacts_agent_agent"])
    assert group["runs"] == 5 and group["failed"] == 1
    assert group["success_mean"] == pytest.approx(1 / 5) and group["success_n"] == 5
    assert group["reached_mean"] == pytest.approx(3 / 5)
    assert (group["contacts_mean"], group["contacts_n"]) == (0.75, 4)   # total, no error run
    assert (group["contacts_agent_agent_max"], group["time_to_goal_n"]) == (2.0, 3)


def test_the_printed_table_shows_the_chosen_metrics_with_their_spread(swept):
    head, *lines = swept["stdout"].splitlines()
    assert head.split() == [*KEYS, "runs", "failed", *CHOSEN]
    assert "0/3" in lines[0] and "±" in lines[0]
    assert "summary.csv" in swept["stdout"]
    assert "warning" not in swept["stderr"]         # random starts: no seed warning


# --- --summary --------------------------------------------------------------------------

def test_summary_names_parse_in_order_each_once():
    assert parse_summary("success,contacts,formation_error,min_clearance") == (
        "success", "contacts", "formation_error", "min_clearance")
    assert parse_summary(" time_to_goal , success,time_to_goal") == ("time_to_goal",
                                                                     "success")
    assert set(DEFAULT_SUMMARY) <= set(SUMMARY_METRICS)
    with pytest.raises(pmform.SweepError, match=r"--summary = 'clearance'.*min_clearance"):
        parse_summary("success,clearance")


@pytest.mark.parametrize("text, shown", [("success,bogus", "'bogus'"),
                                         ("min_clearence", "did you mean min_clearance?"),
                                         ("", "--summary = ''")])
def test_unknown_summary_metrics_exit_2_with_one_line(tmp_path, capsys, main, text, shown):
    out = tmp_path / "out"
    assert main(["sweep", "--grid", "control.beta=1,2", "--summary", text,
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("pmform: error: command line: --summary")
    assert shown in err[0] and "success, reached, contacts" in err[0]
    assert not out.exists()


@pytest.mark.xfail(not _registered(_sweep_parser()), strict=True,
                   reason="pmform/cli.py does not register --summary yet (one add_argument "
                          "in _sweep_arguments; pmform.sweeps.command reads args.summary)")
def test_the_command_line_itself_takes_summary():
    assert _registered(_sweep_parser())


# --- the plot ---------------------------------------------------------------------------

def panels(fig):
    return {ax.get_label(): ax for ax in fig.axes if ax.get_label() in SUMMARY_METRICS}


def parse_cell(text):
    """The mean a cell's annotation shows: ``k/n`` or the number before ``±``."""
    first = text.split("\n")[0].split(" (")[0]
    if "/" in first:
        k, n = first.split("/")
        return int(k) / int(n)
    return float(first)


def test_one_panel_per_metric_annotated_with_the_aggregated_numbers(swept):
    rows = swept["rows"]
    fig = summary_figure(rows, KEYS, CHOSEN)
    shown = panels(fig)
    assert list(shown) == CHOSEN                      # one panel each, in the order chosen
    table = aggregate(rows, KEYS, CHOSEN)
    radii, betas = GRID["control.detection_radius"], GRID["control.beta"]
    for name, ax in shown.items():
        texts = {(round(t.get_position()[0]), round(t.get_position()[1])): t.get_text()
                 for t in ax.texts}
        assert len(texts) == 4
        for group in table:
            cell = (radii.index(group[KEYS[0]]), betas.index(group[KEYS[1]]))
            assert parse_cell(texts[cell]) == pytest.approx(group[f"{name}_mean"], rel=5e-4,
                                                            abs=1e-9)
            if SUMMARY_METRICS[name].kind != "share":
                std = texts[cell].split("±")[1].split(" ")[0]
                assert float(std) == pytest.approx(group[f"{name}_std"], rel=0.05, abs=1e-9)
    # summary.png is this figure: one panel per chosen metric (two rows of three)
    from matplotlib.image import imread
    image = imread(swept["out"] / "summary.png")
    assert image.shape[1] > image.shape[0] > 600


def test_the_colour_limits_follow_the_rule_in_the_plot(swept):
    fig = summary_figure(swept["rows"], KEYS, CHOSEN)
    shown = panels(fig)
    table = aggregate(swept["rows"], KEYS, CHOSEN)
    colourbars = [ax for ax in fig.axes if ax.get_label() == "<colorbar>"]
    coloured = 0
    for name, ax in shown.items():
        means = [g[f"{name}_mean"] for g in table]
        scale = colour_scale(SUMMARY_METRICS[name], means)
        (image,) = ax.images
        assert (image.norm.vmin, image.norm.vmax) == pytest.approx((scale.low, scale.high))
        if scale.uniform:
            assert image.get_cmap().N == 1 and "uniform" in ax.get_title()
        else:
            coloured += 1
            assert image.get_cmap().name == "viridis" and "uniform" not in ax.get_title()
    assert len(colourbars) == coloured
    # in this sweep: success over [0, 1], contacts over [0, max], clearance over its range;
    # times within 5 % of one another are grey
    assert colour_scale(SUMMARY_METRICS["success"],
                        [g["success_mean"] for g in table]).low == 0.0
    assert not colour_scale(SUMMARY_METRICS["min_clearance"],
                            [g["min_clearance_mean"] for g in table]).uniform
    assert colour_scale(SUMMARY_METRICS["time_to_goal"],
                        [g["time_to_goal_mean"] for g in table]).uniform


@pytest.mark.parametrize("name, means, limits, uniform", [
    ("time_to_goal", [71.16, 71.45, 71.52], None, True),        # 0.5 % of the mean: grey
    ("time_to_goal", [60.0, 71.0, 80.0], (60.0, 80.0), False),   # from the least to the most
    ("min_clearance", [0.01, 0.03, 0.04], None, True),          # below the 5 cm resolution
    ("min_clearance", [-0.02, 0.9, 1.01, math.nan], (-0.02, 1.01), False),   # NaN: no run
    ("success", [0.0, 0.75, 1.0], (0.0, 1.0), False),           # shares: always [0, 1]
    ("success", [0.9, 1.0], (0.0, 1.0), False),                 # any difference counts
    ("success", [1.0, 1.0, 1.0], None, True),
    ("contacts", [0.0, 0.25, 0.0], (0.0, 0.25), False),         # counts: [0, the most]
    ("contacts", [0.0, 0.0], None, True),
    ("formation_error", [math.nan, math.nan], None, True),
])
def test_the_colour_limit_rule(name, means, limits, uniform):
    scale = colour_scale(SUMMARY_METRICS[name], means)
    assert scale.uniform == uniform
    if limits is not None:
        assert (scale.low, scale.high) == pytest.approx(limits)
    assert bool(scale.note) == uniform


@pytest.mark.parametrize("params, metrics", [(KEYS, CHOSEN), (KEYS[:1], ["success"]),
                                             ([*KEYS, "simulation.seed"], ["time_to_goal"])])
def test_the_titles_overlap_no_panel(swept, params, metrics):
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig = summary_figure(swept["rows"], params, metrics)
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    title = fig._suptitle.get_window_extent(renderer)
    boxes = [ax.get_tightbbox(renderer) for ax in fig.axes]
    assert fig.get_layout_engine() is not None
    for box in boxes:                           # the suptitle lies above every panel
        assert not title.overlaps(box) and title.y0 >= box.y1 - 1
    for name, ax in panels(fig).items():        # each panel title above its own axes
        inner = ax.get_window_extent(renderer)
        assert ax.title.get_window_extent(renderer).y0 >= inner.y1 - 1, name
    limits = fig.bbox                           # and nothing, the title neither, is cut off
    assert all(limits.x0 - 1 <= b.x0 and b.x1 <= limits.x1 + 1 for b in [*boxes, title])


def test_a_line_over_one_parameter_shows_the_spread(swept):
    rows = swept["rows"]
    fig = summary_figure(rows, ["control.detection_radius"], ["min_clearance", "success"])
    ax = panels(fig)["min_clearance"]
    table = aggregate(rows, ["control.detection_radius"], ["min_clearance"])
    assert len(ax.collections) >= 2                  # the min-max band and the error bars
    assert sorted(parse_cell(t.get_text()) for t in ax.texts) == pytest.approx(
        sorted(g["min_clearance_mean"] for g in table), rel=5e-4)
    assert panels(fig)["success"].get_ylim() == pytest.approx((-0.05, 1.05))


# --- the seed warning -------------------------------------------------------------------

def warnings_of(capsys):
    return [line for line in capsys.readouterr().err.splitlines() if "warning" in line]


@pytest.mark.parametrize("args, warned", [
    (["--seeds", "3"], True),                                   # paper.toml: fixed starts
    (["--grid", "control.beta=1,2", "--seeds", "2"], True),
    (["--grid", "simulation.seed=4,5"], True),                  # seeds in a grid, too
    (["--seeds", "1"], False),                                  # one seed: nothing repeated
    (["--grid", "control.beta=1,2"], False),                    # no seeds swept
])
def test_the_seed_warning_on_fixed_starts(tmp_path, capsys, main, args, warned):
    code = main(["sweep", *args, "--dry-run", "--out", str(tmp_path / "out")])
    lines = warnings_of(capsys)
    assert code == 0
    assert len(lines) == (1 if warned else 0)
    if warned:
        assert lines[0].startswith("pmform: warning: ") and "change nothing" in lines[0]
        assert "agents.box" in lines[0]


def test_no_seed_warning_when_starts_are_drawn_or_a_script_may_read_the_seed(tmp_path,
                                                                             capsys, main):
    box = box_base(tmp_path)
    assert main(["sweep", str(box), "--seeds", "3", "--dry-run",
                 "--out", str(tmp_path / "a")]) == 0
    assert warnings_of(capsys) == []
    # on its slots (agents.start = "formation"): no draw, so the seeds repeat one run
    assert main(["sweep", str(box), "--seeds", "3", "--set", "agents.start=formation",
                 "--dry-run", "--out", str(tmp_path / "b")]) == 0
    (line,) = warnings_of(capsys)
    assert "3 runs give 1 distinct result, each 3 times" in line
    # a script may read simulation.seed: pmform cannot tell, so it does not warn
    paper = pmform.load_scenario(pmform.PAPER_SCENARIO)
    scripted = paper.with_script(Script(hooks=[lambda view: None]))
    spec = SweepSpec(seeds=3)
    assert seed_warning(spec.plan(scripted)) is None
    assert "6 runs give 3 distinct results, each 2 times" in seed_warning(
        SweepSpec(grid={"control.beta": [1.0, 2.0, 3.0]}, seeds=2).plan(paper))
