"""Pictures that show everything: obstacles of the whole run in trajectory.png, detection
rings, the avoiding leader, the heat map's colour bar and --no-graph in frames, axes that
fit the data, one-legend contact sheets, and the labelled clearance horizon in metrics.png.

Each test checks artists or pixels against facts computed here from the recorded arrays,
not against what the drawing code computed."""

import re
from pathlib import Path

import numpy as np
import pytest
from matplotlib.collections import EllipseCollection
from matplotlib.colors import to_rgba
from matplotlib.patches import Circle
from matplotlib.path import Path as MplPath
from PIL import Image

import pmform
from pmform import Result, Scenario, render
from pmform.cli import main
from pmform.core.modes import AVOIDING, FORMATION, LEADER
from pmform.sim.events import AddObstacle, Event, MoveObstacle, RemoveObstacle
from pmform.sim.script import Script

DETECTION = 4.0
ADDED_AT, REMOVED_AT, MOVED_AT = 5.0, 8.0, 10.0


@pytest.fixture(scope="module")
def scripted():
    """A lone leader for 30 s past four obstacles: 0 moves down at 1 m/s, 1 is removed at
    8 s, 2 is moved at 10 s, 3 is added at 5 s."""
    raw = {"simulation": {"duration": 30.0},
           "agents": {"count": 1, "leader": 0, "positions": [[0.0, 0.0]]},
           "graph": {"kind": "complete"}, "formation": {"shape": "line"},
           "control": {"detection_radius": DETECTION},
           "obstacles": [{"x": 30.0, "y": 20.0, "radius": 2.0, "velocity": [0.0, -1.0]},
                         {"x": 12.0, "y": 8.0, "radius": 2.0},
                         {"x": 20.0, "y": -9.0, "radius": 1.5}],
           "goal": {"x": 60.0, "y": 0.0}}
    script = Script(events=[Event(at=ADDED_AT, do=AddObstacle(40.0, 6.0, 2.0)),
                            Event(at=REMOVED_AT, do=RemoveObstacle(1)),
                            Event(at=MOVED_AT, do=MoveObstacle(2, 25.0, -12.0))])
    result = pmform.simulate(Scenario.from_dict(raw, script=script))
    assert result.obstacle_positions is not None and len(result.obstacle_radii) == 4
    return result


def team(n=3, leader=2, samples=6, graph="complete", obstacles=True) -> Result:
    """``n`` agents in a row moving right (hand-made arrays), all in formation."""
    sc = Scenario.from_dict({
        "agents": {"count": n, "positions": [[0.0, 6.0 * i] for i in range(n)],
                   "leader": "none" if leader is None else leader},
        "graph": {"kind": graph},
        "obstacles": [{"x": 30.0, "y": 6.0, "radius": 2.0}] if obstacles else [],
        "goal": {"x": 60.0, "y": 6.0},
    })
    t = 0.5 * np.arange(samples)
    positions = sc.positions[None] + np.stack([t, 0 * t], axis=1)[:, None, :]
    modes = np.full((samples, n), FORMATION, dtype=np.int8)
    if leader is not None:
        modes[:, leader] = LEADER
    return Result(scenario=sc, t=t, positions=positions, velocities=np.ones((samples, n, 2)),
                  modes=modes, formation_error=np.zeros(samples),
                  clearance_obstacle=np.full(samples, 5.0), clearance_agents=np.full(samples, 6.0),
                  metrics={"status": "finished"})


def close(a, b, tol=1e-9) -> bool:
    return bool(np.allclose(np.asarray(a, dtype=float), np.asarray(b, dtype=float), atol=tol))


# ----------------------------------------------------------------------------- trajectory.png

def circles(ax):
    return [p for p in ax.patches if isinstance(p, Circle)]


def test_every_obstacle_of_the_run_is_drawn_where_and_when_it_was(scripted):
    res = scripted
    ax = render.plot_trajectory(res).axes[0]
    t, where = res.t, res.obstacle_positions
    texts = [a for a in ax.texts]

    # the added obstacle: a circle of its radius at its recorded centre, labelled from when
    present = np.isfinite(where[:, 3]).all(axis=1)
    first = int(np.flatnonzero(present)[0])
    assert ADDED_AT <= t[first] <= ADDED_AT + 0.2
    added = [c for c in circles(ax) if c.get_gid() == "obstacle 3"]
    assert len(added) == 1
    assert close(added[0].center, where[first, 3]) and added[0].radius == res.obstacle_radii[3]
    label = [a for a in texts if a.get_gid() == "obstacle 3 window"]
    assert len(label) == 1 and close(label[0].xy, where[first, 3])
    assert label[0].get_text() == f"from t = {round(t[first], 1):g} s"

    # the removed one: at its scenario place, labelled until when it was there
    last = int(np.flatnonzero(np.isfinite(where[:, 1]).all(axis=1))[-1])
    assert REMOVED_AT - 0.2 <= t[last] <= REMOVED_AT
    (removed,) = [c for c in circles(ax) if c.get_gid() == "obstacle 1"]
    assert close(removed.center, [12.0, 8.0])
    (label,) = [a for a in texts if a.get_gid() == "obstacle 1 window"]
    assert label.get_text() == f"until t = {round(t[last], 1):g} s"

    # the moved one: at both places, each with its window
    moved = sorted(tuple(c.center) for c in circles(ax) if c.get_gid() == "obstacle 2")
    assert moved == sorted([(20.0, -9.0), (25.0, -12.0)])
    windows = {a.get_text() for a in texts if a.get_gid() == "obstacle 2 window"}
    assert len(windows) == 2 and all(w.startswith(("until", "from")) for w in windows)

    labels = [h.get_label() for h in ax.figure.legends[0].legend_handles]
    assert "obstacle for part of the run" in labels
    assert "moving obstacle at labelled times" in labels


def test_a_moving_obstacle_is_labelled_with_times_at_its_recorded_positions(scripted):
    res = scripted
    ax = render.plot_trajectory(res).axes[0]
    marks = [a for a in ax.texts if a.get_gid() == "obstacle 0 at t"]
    assert len(marks) >= 3
    times = []
    for mark in marks:
        found = re.fullmatch(r"t = ([0-9.]+) s", mark.get_text())
        assert found, mark.get_text()
        when = float(found.group(1))
        k = int(np.argmin(np.abs(res.t - when)))
        assert abs(res.t[k] - when) <= 0.05 + 1e-9
        assert close(mark.xy, res.obstacle_positions[k, 0])           # label sits there
        assert any(c.get_gid() == "obstacle 0" and close(c.center, res.obstacle_positions[k, 0])
                   for c in circles(ax))                               # and so does a circle
        times.append(when)
    assert times == sorted(times) and len(set(times)) == len(times)
    assert times[0] == 0.0 and times[-1] >= 0.5 * res.t[-1]          # spread along the run
    # the path itself, as recorded
    assert any(close(line.get_xydata(), res.obstacle_positions[:, 0]) for line in ax.lines)


def grid100_like() -> Result:
    """The grid100 scenario with its team carried straight to the target in 40 samples."""
    sc = pmform.load_scenario(Path(pmform.PAPER_SCENARIO).with_name("grid100.py"))
    t = np.linspace(0.0, 120.0, 40)
    shift = (sc.goal - sc.positions[sc.leader]) * (t / t[-1])[:, None]
    positions = sc.positions[None] + shift[:, None, :]
    n = sc.n_agents
    return Result(scenario=sc, t=t, positions=positions, velocities=np.zeros_like(positions),
                  modes=np.zeros((len(t), n), dtype=np.int8), formation_error=np.zeros(len(t)),
                  clearance_obstacle=np.full(len(t), 5.0), clearance_agents=np.full(len(t), 5.0),
                  metrics={"status": "goal_reached"})


def test_a_wide_run_fills_its_axes_and_its_figure_and_the_legend_stays_off_the_data():
    res = grid100_like()
    sc = res.scenario
    fig = render.plot_trajectory(res)
    ax = fig.axes[0]
    reach = sc.obstacle_radii[:, None] + sc.data["control"]["detection_radius"]
    pts = res.positions.reshape(-1, 2)
    low = np.min([pts.min(0), (sc.obstacle_centers - reach).min(0), sc.goal], axis=0)
    high = np.max([pts.max(0), (sc.obstacle_centers + reach).max(0), sc.goal], axis=0)
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    assert x0 <= low[0] and high[0] <= x1 and y0 <= low[1] and high[1] <= y1
    extent = high - low
    assert extent[0] / (x1 - x0) > 0.85 and extent[1] / (y1 - y0) > 0.8

    fig.canvas.draw()
    box = ax.get_window_extent()
    aspect = (box.height / box.width) / ((y1 - y0) / (x1 - x0))
    assert aspect == pytest.approx(1.0, rel=0.02)                  # equal aspect kept
    width, height = fig.canvas.get_width_height()
    assert box.width / width > 0.8 and box.height / height > 0.45  # not a strip in white
    assert fig.get_size_inches()[1] < 0.75 * fig.get_size_inches()[0]
    legend = fig.legends[0].get_window_extent()
    assert legend.y1 <= box.y0                                      # below the data


# ----------------------------------------------------------------------------- frames

def arrow_heads(renderer) -> int:
    (graph,) = [c for c in renderer.axes.collections if c.get_gid() == "graph"]
    paths = graph.get_paths()
    if not paths:
        return 0
    return sum(int(np.count_nonzero(p.codes == MplPath.CLOSEPOLY)) for p in paths if
               p.codes is not None)


def test_no_graph_draws_no_arrows_and_the_default_one_per_edge(tmp_path):
    res = team(n=8, leader=None, samples=3)
    edges = int(np.count_nonzero(np.asarray(res.scenario.adjacency) > 0))
    assert edges == 56
    style = render.FrameStyle(size=(400, 400), heatmap=False, trail=0.0)
    drawn = render.FrameRenderer(res, style)
    drawn.draw(1)
    assert arrow_heads(drawn) == edges
    hidden = render.FrameRenderer(res, style, graph=False)
    hidden.draw(1)
    assert arrow_heads(hidden) == 0

    # pixels: the middle of the arrow 0 -> 1 is drawn only with the graph
    x = res.positions[1]
    tail, vector = render.edge_arrows(x, res.scenario.radius, np.array([1]), np.array([0]),
                                      shift=0.25 * float(np.min(res.scenario.radius)))
    row, col = drawn.pixel(tail[0] + 0.5 * vector[0])
    darkest = [r.image()[row - 1:row + 2, col - 1:col + 2].astype(int).sum(axis=2).min()
               for r in (drawn, hidden)]
    assert darkest[0] < 3 * 255 - 60 and darkest[1] == 3 * 255

    # the command line: --no-graph gives the same frames as graph=False
    folder = res.save(tmp_path / "run", plots=False)
    assert main(["render", str(folder), "--every", "1", "--no-graph", "--no-heatmap",
                 "--quiet", "--workers", "1"]) == 0
    frame = (folder / "frames" / "frame_00001.png").read_bytes()
    plain = render.FrameRenderer(res, render.FrameStyle(heatmap=False), graph=False)
    assert frame == plain.save(1, tmp_path / "same.png").read_bytes()
    assert main(["render", str(folder), "--every", "1", "--no-heatmap", "--quiet",
                 "--workers", "1"]) == 0
    assert (folder / "frames" / "frame_00001.png").read_bytes() != frame


def test_the_heat_map_has_a_colour_bar_and_no_heat_map_has_none():
    res = team()
    with_map = render.FrameRenderer(res, render.FrameStyle(size=(400, 400)))
    assert with_map.colorbar is not None and len(with_map.figure.axes) == 2
    bar = with_map.colorbar.ax
    assert bar in with_map.figure.axes and "ln(1 + U)" in bar.get_ylabel()
    image = with_map.axes.images[0]
    assert bar.get_window_extent().x0 > with_map.axes.get_window_extent().x1   # beside the map
    lo, hi = with_map.colorbar.mappable.get_clim()
    assert (lo, hi) == image.get_clim()
    without = render.FrameRenderer(res, render.FrameStyle(size=(400, 400), heatmap=False))
    assert without.colorbar is None and len(without.figure.axes) == 1


def test_an_avoiding_leader_keeps_the_leader_colour_inside_an_avoiding_ring():
    res = team(samples=4)
    leader = res.scenario.leader
    res.modes[2:, leader] = AVOIDING
    res.modes[2:, 0] = AVOIDING                           # and a follower avoids as well
    renderer = render.FrameRenderer(res, render.FrameStyle(size=(400, 400), heatmap=False))
    (agents,) = [c for c in renderer.axes.collections if c.get_gid() == "agents"]
    (ring,) = [c for c in renderer.axes.collections if c.get_gid() == "leader avoiding"]
    red, orange = to_rgba(render.MODE_COLORS[LEADER]), to_rgba(render.MODE_COLORS[AVOIDING])

    renderer.draw(1)                                      # cruising: red, no ring
    assert close(agents.get_facecolor()[leader], red) and len(ring.get_offsets()) == 0
    renderer.draw(3)                                      # avoiding: still red, ringed orange
    faces = agents.get_facecolor()
    assert close(faces[leader], red) and close(faces[0], orange)
    assert close(ring.get_offsets(), res.positions[3, [leader]])
    assert close(ring.get_edgecolor()[0], orange)
    row, col = renderer.pixel(res.positions[3, leader])
    assert np.abs(renderer.image()[row, col].astype(int)
                  - np.array(red[:3]) * 255).max() <= 3
    assert "leader avoiding" in renderer.legend_labels


def test_moving_and_added_obstacles_have_their_detection_ring_in_frames(scripted):
    res = scripted
    renderer = render.FrameRenderer(res, render.FrameStyle(size=(400, 400), heatmap=False))
    rings = [c for c in renderer.axes.collections if c.get_gid() == "detection"]
    bodies = [c for c in renderer.axes.collections if c.get_gid() == "obstacles"]
    assert len(rings) == 1 and len(bodies) == 1 and isinstance(rings[0], EllipseCollection)
    k = int(np.searchsorted(res.t, 15.0))                 # the added one is there by now
    renderer.draw(k)
    where = res.obstacle_positions[k]
    shown = np.isfinite(where).all(axis=1)
    assert shown[3] and shown[0] and not shown[1]
    offsets = rings[0].get_offsets()
    assert close(offsets[shown], where[shown])
    assert (np.abs(offsets[~shown]) > 1e6).all()          # absent ones are out of view
    assert close(rings[0].get_widths(), 2 * (res.obstacle_radii + DETECTION))
    # the camera holds the moving obstacle's whole path with its ring
    x0, x1, y0, y1 = render.camera(res)
    track = res.obstacle_positions[:, 0]
    assert y0 <= track[:, 1].min() - 2.0 - DETECTION and track[:, 1].max() + 6.0 <= y1


# ----------------------------------------------------------------------------- contact sheet

def test_a_contact_sheet_of_frames_has_one_title_a_panel_one_legend_and_no_empty_slot(tmp_path):
    res = team(samples=5)
    renderer = render.FrameRenderer(res, render.FrameStyle(size=(320, 320)))
    frames = [renderer.save(k, tmp_path / f"{k}.png", title=f"sample {k}") for k in range(5)]
    captions = [f"panel {k}" for k in range(5)]
    fig = render.contact_sheet(frames, captions, columns=3)
    assert len(fig.axes) == 5 and all(ax.images for ax in fig.axes)     # no empty slot
    assert [ax.get_title() for ax in fig.axes] == captions
    assert len(fig.legends) == 1
    assert [h.get_label() for h in fig.legends[0].legend_handles] == renderer.legend_labels
    for ax in fig.axes:                                   # each frame without its header
        assert ax.images[0].get_array().shape[0] < 320 * 0.9
        assert all(not text.get_text() for text in ax.texts)
    # the short last row is centred
    fig.canvas.draw()
    left = min(ax.get_window_extent().x0 for ax in fig.axes)
    right = max(ax.get_window_extent().x1 for ax in fig.axes)
    last = sorted(fig.axes[3:], key=lambda ax: ax.get_window_extent().x0)
    gap_left = last[0].get_window_extent().x0 - left
    gap_right = right - last[-1].get_window_extent().x1
    assert gap_left > 10 and gap_left == pytest.approx(gap_right, abs=3)

    with Image.open(frames[0]) as png:                     # the layout a frame carries
        assert "pmform-frame" in png.info


@pytest.mark.parametrize(("count", "columns", "rows"), [(4, 3, 2), (6, 5, 2), (2, 5, 1)])
def test_the_sheet_grid_is_chosen_from_the_count(tmp_path, count, columns, rows):
    images = []
    for k in range(count):
        Image.new("RGB", (40, 30), "gray").save(tmp_path / f"{k}.png")
        images.append(tmp_path / f"{k}.png")
    fig = render.contact_sheet(images, [str(k) for k in range(count)], columns=columns)
    assert len(fig.axes) == count and not fig.legends
    fig.canvas.draw()
    tops = {round(ax.get_window_extent().y0) for ax in fig.axes}
    assert len(tops) == rows


# ----------------------------------------------------------------------------- metrics.png

def test_metrics_label_the_clearance_horizon_and_keep_legends_off_the_data():
    res = team(n=8, leader=0, samples=6)
    horizon = render.clearance_horizon(res.scenario)
    assert np.isfinite(horizon)
    res.clearance_obstacle[:] = horizon                  # sitting on the horizon
    fig = render.plot_metrics(res)
    gap_ax = fig.axes[1]
    (label,) = [t for t in gap_ax.texts if t.get_gid() == "horizon label"]
    assert "horizon" in label.get_text() and f"{horizon:g} m" in label.get_text()
    assert label.get_position()[1] == horizon
    assert gap_ax.get_ylim()[1] > horizon                # room above the line for the words
    assert any(np.all(np.asarray(line.get_ydata()) == horizon) and line.get_linestyle() == ":"
               for line in gap_ax.lines)
    fig.canvas.draw()
    for ax in fig.axes:
        legend = ax.get_legend()
        assert legend is not None
        assert legend.get_window_extent().x0 >= ax.get_window_extent().x1
    speed_labels = [t.get_text() for t in fig.axes[2].get_legend().get_texts()]
    assert speed_labels == ["leader"] + [f"agent {i}" for i in range(1, 8)]


def test_png_text_chunks_round_trip_and_leave_pixels_alone(tmp_path):
    rgb = np.arange(4 * 5 * 3, dtype=np.uint8).reshape(4, 5, 3)
    data = render.encode_png(rgb, text={"pmform-frame": '{"a":1}'})
    (tmp_path / "x.png").write_bytes(data)
    with Image.open(tmp_path / "x.png") as png:
        assert png.info["pmform-frame"] == '{"a":1}'
        assert (np.asarray(png.convert("RGB")) == rgb).all()
    assert data != render.encode_png(rgb)
