"""pmform in a notebook: plot functions that return figures, short reprs, the Result's HTML
summary, the animation, and the first-afternoon notebook executed end to end."""

import base64
import io
import json
import math
import re
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from matplotlib import _pylab_helpers
from matplotlib.animation import FuncAnimation
from matplotlib.collections import EllipseCollection
from matplotlib.figure import Figure
from PIL import Image

import pmform
from pmform import Result, Scenario, render
from pmform.core.contacts import ContactEpisode
from pmform.core.modes import AVOIDING, FORMATION

NOTEBOOK = Path(__file__).parent.parent / "docs" / "notebooks" / "first_afternoon.ipynb"
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def paper():
    return pmform.simulate(pmform.load_scenario(pmform.PAPER_SCENARIO))


def small_result(samples: int = 23) -> Result:
    """Three agents moving right past an obstacle, one agent-agent contact."""
    sc = Scenario.from_dict({
        "agents": {"count": 3, "positions": [[0, 0], [0, 6], [0, 12]], "leader": 2},
        "graph": {"kind": "complete"},
        "obstacles": [{"x": 20.0, "y": 6.0, "radius": 2.0}],
        "goal": {"x": 40.0, "y": 6.0},
    })
    t = 0.1 * np.arange(samples)
    positions = sc.positions[None] + np.stack([t, np.sin(t)], axis=1)[:, None, :]
    modes = np.full((samples, 3), FORMATION, dtype=np.int8)
    modes[:, 1] = AVOIDING
    return Result(scenario=sc, t=t, positions=positions,
                  velocities=np.ones((samples, 3, 2)), modes=modes,
                  formation_error=np.linspace(1, 0, samples),
                  clearance_obstacle=np.full(samples, 5.0),
                  clearance_agents=np.linspace(4.0, 2.5, samples),
                  contacts=[ContactEpisode("agent-agent", 0, 1, begin=0.5, end=0.7, x=0, y=3)],
                  metrics={"status": "finished"})


def png_bytes(fig: Figure) -> bytes:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", metadata={"Software": None})
    return buffer.getvalue()


def pyplot_figures() -> int:
    return _pylab_helpers.Gcf.get_num_fig_managers()


# -- plot functions: a Figure without a path, today's file with one ------------------------

@pytest.mark.parametrize("make", [small_result, "paper"])
def test_plot_trajectory_without_a_path_returns_a_figure_of_the_paths(make, request):
    result = request.getfixturevalue("paper") if make == "paper" else make()
    before = pyplot_figures()
    fig = render.plot_trajectory(result)
    assert isinstance(fig, Figure) and pyplot_figures() == before
    lines = {line.get_label(): line for line in fig.axes[0].lines}
    sc = result.scenario
    for i in range(sc.n_agents):
        line = lines["leader" if i == sc.leader else f"agent {i}"]
        np.testing.assert_array_equal(line.get_xydata(), result.positions[:, i])
    assert tuple(fig.get_size_inches()) == (6, 6)
    assert png_bytes(fig).startswith(PNG)


def test_plot_trajectory_of_many_agents_draws_one_line_per_agent():
    sc = Scenario.from_dict({"agents": {"count": 30, "box": [0, 0, 60, 60]},
                             "graph": {"kind": "cycle"}})
    t = np.arange(5.0)
    positions = sc.positions[None] + t[:, None, None]
    result = Result(scenario=sc, t=t, positions=positions, velocities=np.zeros_like(positions),
                    modes=np.zeros((5, 30), dtype=np.int8), formation_error=np.zeros(5),
                    clearance_obstacle=np.full(5, np.inf), clearance_agents=np.ones(5),
                    metrics={"status": "finished"})
    (paths,) = [c for c in render.plot_trajectory(result).axes[0].collections
                if c.__class__.__name__ == "LineCollection"]
    segments = paths.get_segments()
    assert len(segments) == 30
    np.testing.assert_array_equal(segments[7], positions[:, 7])


def test_plot_metrics_without_a_path_returns_a_figure_of_the_measurements():
    result = small_result()
    fig = render.plot_metrics(result)
    assert isinstance(fig, Figure)
    error_ax, gap_ax, speed_ax, mode_ax = fig.axes[:4]
    np.testing.assert_array_equal(error_ax.lines[0].get_xdata(), result.t)
    np.testing.assert_array_equal(error_ax.lines[0].get_ydata(), result.formation_error)
    gaps = {line.get_label(): line.get_ydata() for line in gap_ax.lines}
    np.testing.assert_array_equal(gaps["agent-obstacle"], result.clearance_obstacle)
    np.testing.assert_array_equal(gaps["agent-agent"], result.clearance_agents)
    speeds = np.linalg.norm(result.velocities, axis=2)
    for i, line in enumerate(speed_ax.lines):
        np.testing.assert_array_equal(line.get_ydata(), speeds[:, i])
    np.testing.assert_array_equal(mode_ax.images[0].get_array(), result.modes.T)


def test_contact_sheet_without_a_path_returns_a_figure_of_the_images(tmp_path):
    images = []
    for k, color in enumerate(["red", "blue"]):
        Image.new("RGB", (40, 30), color).save(tmp_path / f"{k}.png")
        images.append(tmp_path / f"{k}.png")
    fig = render.contact_sheet(images, ["one", "two"], columns=2)
    assert isinstance(fig, Figure)
    panels = [ax for ax in fig.axes if ax.images]
    assert [ax.get_title() for ax in panels] == ["one", "two"]
    assert panels[0].images[0].get_array().shape == (30, 40, 3)
    assert tuple(panels[1].images[0].get_array()[0, 0]) == (0, 0, 255)


@pytest.mark.parametrize(("plot", "size"), [(render.plot_trajectory, (720, 720)),
                                            (render.plot_metrics, (960, 1080))])
def test_with_a_path_the_file_is_written_and_its_path_returned(plot, size, tmp_path):
    result = small_result()
    before = pyplot_figures()
    path = plot(result, str(tmp_path / "plot.png"))
    assert path == tmp_path / "plot.png" and isinstance(path, Path)
    assert pyplot_figures() == before
    data = path.read_bytes()
    assert len(data) > 1000 and data.startswith(PNG)
    with Image.open(path) as png:
        assert png.format == "PNG" and png.size == size
        assert "Software" not in png.info
    # the figure returned without a path is the same picture, byte for byte
    assert png_bytes(plot(result)) == data


def test_contact_sheet_with_a_path_writes_the_sheet(tmp_path):
    images = []
    for k in range(3):
        Image.new("RGB", (40, 30), "gray").save(tmp_path / f"{k}.png")
        images.append(tmp_path / f"{k}.png")
    path = render.contact_sheet(images, ["a", "b", "c"], tmp_path / "sheet.png", columns=2,
                                panel=2.0, dpi=50)
    assert path == tmp_path / "sheet.png"
    with Image.open(path) as png:
        assert png.size == (200, round(2 * 2.35 * 50))
    assert png_bytes(render.contact_sheet(images, ["a", "b", "c"], columns=2, panel=2.0,
                                          dpi=50)) == path.read_bytes()


def test_a_returned_figure_shows_itself_as_png_in_a_notebook():
    fig = render.plot_trajectory(small_result(), dpi=40)
    data = fig._repr_png_()
    assert data.startswith(PNG)
    with Image.open(io.BytesIO(data)) as png:
        assert png.size == (240, 240)


@pytest.mark.parametrize("choose", ["import matplotlib; matplotlib.use('svg')",
                                    "import matplotlib.pyplot as plt; plt.switch_backend('svg')"])
def test_importing_the_pictures_keeps_the_programs_matplotlib_backend(choose):
    import subprocess

    code = f"{choose}; import matplotlib, pmform.render; print(matplotlib.get_backend())"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "svg"


# -- reprs --------------------------------------------------------------------------------

def test_result_and_scenario_reprs_of_the_paper_run(paper):
    assert repr(paper) == ("<Result goal_reached, N=4, 71.52 s, "
                           "contacts 0 (obstacle 0, agent 0, wall 0)>")
    assert repr(paper.scenario) == ("<Scenario paper.toml: N=4, mode paper, 1 obstacle, "
                                    "0 walls, goal (100, 100)>")


def test_result_repr_counts_contacts_by_kind():
    result = small_result()
    result.contacts.append(ContactEpisode("agent-obstacle", 2, 0, begin=1.0, end=math.nan,
                                          x=18, y=6))
    assert repr(result) == ("<Result finished, N=3, 2.20 s, "
                            "contacts 2 (obstacle 1, agent 1, wall 0)>")


def test_reprs_stay_short_whatever_the_size():
    raw = {
        "agents": {"count": 1000, "box": [0, 0, 400, 400], "leader": "none"},
        "graph": {"kind": "cycle"},
        "formation": {"shape": "grid"},
        "obstacles": [{"x": 500.0 + 3 * k, "y": 500.0, "radius": 1.0} for k in range(200)],
        "walls": [{"a": [-50, -50], "b": [-50, 450]}, {"a": [450, -50], "b": [450, 450]}],
        "control": {"mode": "blended"},
        "goal": {"x": 1234.5, "y": -7.25},
    }
    sc = Scenario.from_dict(raw, source="/some/folder/" + "a_very_long_scenario_name" * 8
                            + ".toml")
    text = repr(sc)
    assert len(text) < 200, text
    assert text.startswith("<Scenario a_very_long") and text.endswith(".toml: N=1000, "
        "mode blended, 200 obstacles, 2 walls, goal (1234.5, -7.25)>")
    assert repr(Scenario.from_dict(raw)).startswith("<Scenario <scenario>: N=1000,")

    samples = 3
    result = Result(scenario=sc, t=np.arange(samples) * 0.5,
                    positions=np.zeros((samples, 1000, 2)),
                    velocities=np.zeros((samples, 1000, 2)),
                    modes=np.zeros((samples, 1000), dtype=np.int8),
                    formation_error=np.zeros(samples), clearance_obstacle=np.ones(samples),
                    clearance_agents=np.ones(samples), clearance_walls=np.ones(samples),
                    metrics={"status": "stalled"})
    assert repr(result) == ("<Result stalled, N=1000, 1.00 s, "
                            "contacts 0 (obstacle 0, agent 0, wall 0)>")


# -- the HTML summary ---------------------------------------------------------------------

def decoded_image(page: str) -> Image.Image:
    (encoded,) = re.findall(r"<img src='data:image/png;base64,([A-Za-z0-9+/=]+)'", page)
    data = base64.b64decode(encoded, validate=True)
    assert data.startswith(PNG)
    return Image.open(io.BytesIO(data))


def test_html_summary_of_the_paper_run(paper):
    page = paper._repr_html_()
    for words in ["goal_reached", "time to goal", "71.52 s", "contacts",
                  "agent-obstacle 0", "agent-agent 0", "agent-wall 0", "min clearance",
                  f"{paper.metrics['min_clearance']:.3f} m", "formation error",
                  f"final {paper.metrics['final_formation_error']:.3f} m",
                  f"max {paper.metrics['max_formation_error']:.3f} m"]:
        assert words in page, words
    with decoded_image(page) as png:
        assert png.size == (400, 400)           # 5 x 5 inches at 80 dpi
    assert len(page) < 100_000


def test_html_summary_of_a_result_built_by_hand_uses_its_arrays():
    result = small_result()
    page = result._repr_html_()
    assert "finished" in page and "not reached" in page
    assert "agent-agent 1" in page
    assert "2.500 m" in page                  # the smallest agent-agent clearance
    assert "final 0.000 m, max 1.000 m" in page
    assert "&lt;Result finished" in page      # the repr, escaped
    with decoded_image(page) as png:
        assert png.size == (400, 400)


# -- the animation ------------------------------------------------------------------------

def unplayed(anim: FuncAnimation) -> None:
    """Tell Matplotlib that an animation left unrendered on purpose is no mistake (it warns
    when one is deleted without being drawn)."""
    anim._draw_was_started = True


def agent_markers(anim: FuncAnimation) -> EllipseCollection:
    (agents,) = [c for c in anim._fig.axes[0].collections
                 if isinstance(c, EllipseCollection) and c.get_zorder() == 5]
    return agents


@pytest.mark.parametrize(("samples", "every", "frames"), [(23, 5, 6), (21, 5, 5), (1, 3, 1),
                                                           (23, 1, 23)])
def test_animation_frames(samples, every, frames):
    result = small_result(samples)
    anim = render.animate(result, every=every, fps=5)
    assert isinstance(anim, FuncAnimation)
    shown = list(anim.new_frame_seq())
    assert len(shown) == frames
    assert shown[0] == 0 and shown[-1] == samples - 1
    assert shown == sorted(set(shown))
    unplayed(anim)


def test_animation_first_frame_draws_every_agent_and_plays_as_html():
    result = small_result()
    anim = render.animate(result, every=5, fps=5)
    agents = agent_markers(anim)
    np.testing.assert_array_equal(agents.get_offsets(), result.positions[0])
    assert len(agents.get_offsets()) == result.scenario.n_agents == 3
    page = anim.to_jshtml()
    frames = re.findall(r'frames\[\d+\] = "data:image/png;base64,([^"]+)"', page)
    assert len(frames) == 6
    with Image.open(io.BytesIO(base64.b64decode(frames[0]))) as png:
        assert png.size == (400, 400)
    np.testing.assert_array_equal(agents.get_offsets(), result.positions[-1])  # it played


def test_animation_default_frames_of_the_paper_run(paper):
    anim = render.animate(paper)
    n = len(list(anim.new_frame_seq()))
    assert 50 <= n <= 70
    assert len(agent_markers(anim).get_offsets()) == 4
    unplayed(anim)


def test_animation_of_moving_obstacles_moves_them():
    sc = Scenario.from_dict({
        "agents": {"count": 2, "positions": [[0, 0], [0, 5]], "leader": "none"},
        "graph": {"kind": "complete"},
        "obstacles": [{"x": 20.0, "y": 2.0, "radius": 2.0, "velocity": [-1.0, 0.0]}],
        "goal": {"x": 40.0, "y": 2.0},
    })
    t = np.arange(4.0)
    track = np.stack([20.0 - t, np.full(4, 2.0)], axis=1)[:, None, :]
    result = Result(scenario=sc, t=t, positions=np.zeros((4, 2, 2)),
                    velocities=np.zeros((4, 2, 2)), modes=np.zeros((4, 2), dtype=np.int8),
                    formation_error=np.zeros(4), clearance_obstacle=np.ones(4),
                    clearance_agents=np.ones(4), metrics={"status": "finished"},
                    obstacle_positions=track, obstacle_radii=np.array([2.0]))
    anim = render.animate(result, every=1)
    (obstacles,) = [c for c in anim._fig.axes[0].collections
                    if isinstance(c, EllipseCollection) and c.get_zorder() == 2]
    np.testing.assert_array_equal(obstacles.get_offsets(), track[0])
    anim._func(3)
    np.testing.assert_array_equal(obstacles.get_offsets(), track[3])
    unplayed(anim)


@pytest.mark.parametrize("bad", [{"every": 0}, {"every": 1.5}, {"every": True}, {"fps": 0},
                                 {"fps": float("nan")}])
def test_animation_refuses_bad_arguments(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        render.animate(small_result(), **bad)


def test_animate_is_reachable_by_every_name():
    from pmform.output.render import animate

    assert pmform.render.animate is animate is render.animate
    assert "animate" in pmform.render.__all__


# -- the notebook -------------------------------------------------------------------------

def outputs(nb, tag: str) -> list:
    (cell,) = [c for c in nb.cells if tag in c.metadata.get("tags", [])]
    return cell.outputs


def text_of(cell_outputs: list) -> str:
    return "".join(o.get("text", "") for o in cell_outputs if o.output_type == "stream")


def test_first_afternoon_notebook_runs_and_shows_its_outputs(tmp_path, monkeypatch):
    nbclient = pytest.importorskip(
        "nbclient", reason="the notebook test needs nbclient, nbformat and ipykernel "
                           "(python -m pip install -e '.[dev]')")
    nbformat = pytest.importorskip("nbformat", reason="the notebook test needs nbformat")
    pytest.importorskip("ipykernel", reason="the notebook test needs ipykernel")

    # a kernel of this very interpreter, whatever kernels this machine has installed
    kernel = tmp_path / "jupyter" / "kernels" / "pmform-test"
    kernel.mkdir(parents=True)
    (kernel / "kernel.json").write_text(json.dumps({
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": "pmform test", "language": "python"}))
    monkeypatch.setenv("JUPYTER_PATH", str(tmp_path / "jupyter"))
    work = tmp_path / "work"
    work.mkdir()

    nb = nbformat.read(NOTEBOOK, as_version=4)
    started = time.perf_counter()
    nbclient.NotebookClient(nb, kernel_name="pmform-test", timeout=300,
                            resources={"metadata": {"path": str(work)}}).execute()
    seconds = time.perf_counter() - started
    print(f"notebook executed in {seconds:.1f} s")

    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs
              if o.output_type == "error"]
    assert not errors
    assert list(work.iterdir()) == []          # it wrote nothing where it ran

    (scenario,) = [o for o in outputs(nb, "scenario") if o.output_type == "execute_result"]
    assert scenario.data["text/plain"].startswith("<Scenario paper.toml: N=4")

    (result,) = [o for o in outputs(nb, "result") if o.output_type == "execute_result"]
    assert result.data["text/plain"].startswith("<Result goal_reached, N=4")
    page = result.data["text/html"]
    assert "goal_reached" in page and "<img" in page
    with decoded_image(page) as png:
        assert png.size == (400, 400)

    (plot,) = [o for o in outputs(nb, "plot") if o.output_type == "execute_result"]
    assert base64.b64decode(plot.data["image/png"]).startswith(PNG)

    (animation,) = [o for o in outputs(nb, "animation") if o.output_type == "execute_result"]
    frames = re.findall(r'frames\[\d+\] = "data:image/png;base64,',
                        animation.data["text/html"])
    assert 5 <= len(frames) <= 40

    assert "alpha = 0.25: goal_reached" in text_of(outputs(nb, "override"))
    sweep = text_of(outputs(nb, "sweep"))
    assert sweep.count("alpha = ") == 3 and sweep.count("finished") == 3
    assert "all three hold" in text_of(outputs(nb, "testing"))
    assert "later than within = 60 s" in text_of(outputs(nb, "failure"))
