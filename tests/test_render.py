"""Frames, plots and videos: pixels where the scene says, frame counts, determinism, CLI."""

import subprocess
import sys

import numpy as np
import pytest
import scipy.sparse
from PIL import Image

from pmform import Result, Scenario, render
from pmform.cli import main
from pmform.core.contacts import ContactEpisode
from pmform.core.modes import AVOIDING, FORMATION, LEADER

AGENT_AT, OBSTACLE_AT = (20.0, 50.0), (60.0, 50.0)
EMPTY_AT = (35.0, 72.0)                       # inside the camera, away from everything drawn


def rgb(color: str) -> np.ndarray:
    return np.array([int(color[k:k + 2], 16) for k in (1, 3, 5)])


def tiny_result(samples: int = 1, contacts=()) -> Result:
    """One agent resting at AGENT_AT, one obstacle of radius 8 at OBSTACLE_AT."""
    sc = Scenario.from_dict({
        "agents": {"count": 1, "radius": 3.0, "positions": [list(AGENT_AT)], "leader": "none"},
        "graph": {"kind": "complete"},
        "obstacles": [{"x": OBSTACLE_AT[0], "y": OBSTACLE_AT[1], "radius": 8.0}],
        "control": {"detection_radius": 5.0},
        "goal": {"x": 80.0, "y": 80.0},
    })
    t = 0.1 * np.arange(samples)
    return Result(scenario=sc, t=t, positions=np.tile(AGENT_AT, (samples, 1, 1)),
                  velocities=np.zeros((samples, 1, 2)),
                  modes=np.full((samples, 1), FORMATION, dtype=np.int8),
                  formation_error=np.zeros(samples), clearance_obstacle=np.full(samples, 29.0),
                  clearance_agents=np.full(samples, np.inf), contacts=list(contacts),
                  metrics={"status": "finished"})


def team_result(samples: int = 23) -> Result:
    """Three agents on a complete graph moving right, the middle one avoiding."""
    sc = Scenario.from_dict({
        "agents": {"count": 3, "positions": [[0, 0], [0, 6], [0, 12]], "leader": "none"},
        "graph": {"kind": "complete"},
        "obstacles": [{"x": 20.0, "y": 6.0, "radius": 2.0}],
        "goal": {"x": 40.0, "y": 6.0},
    })
    t = 0.1 * np.arange(samples)
    positions = sc.positions[None] + np.stack([t, 0 * t], axis=1)[:, None, :]
    modes = np.zeros((samples, 3), dtype=np.int8)
    modes[:, 1] = AVOIDING
    return Result(scenario=sc, t=t, positions=positions,
                  velocities=np.ones((samples, 3, 2)), modes=modes,
                  formation_error=np.linspace(1, 0, samples), clearance_obstacle=np.full(
                      samples, 5.0), clearance_agents=np.full(samples, 4.0),
                  contacts=[ContactEpisode("agent-agent", 0, 1, begin=0.5, end=0.7, x=0, y=3)],
                  metrics={"status": "finished"})


def test_frame_pixels_show_the_agent_the_obstacle_and_the_background(tmp_path):
    style = render.FrameStyle(size=(480, 400), heatmap=False, trail=0.0)
    renderer = render.FrameRenderer(tiny_result(), style)
    path = renderer.save(0, tmp_path / "frame.png")
    with Image.open(path) as png:
        assert png.format == "PNG" and png.size == (480, 400)
        image = np.asarray(png.convert("RGB")).astype(int)

    def colour_at(xy):
        row, col = renderer.pixel(xy)
        return image[row, col]

    assert np.abs(colour_at(AGENT_AT) - rgb(render.MODE_COLORS[FORMATION])).max() <= 2
    assert np.abs(colour_at(OBSTACLE_AT) - rgb(render.OBSTACLE_COLOR)).max() <= 2
    assert (colour_at(EMPTY_AT) == 255).all()
    # true radius: 2.5 m from the agent's centre is still agent, 3.5 m is background
    assert np.abs(colour_at((AGENT_AT[0] + 2.5, AGENT_AT[1])) -
                  rgb(render.MODE_COLORS[FORMATION])).max() <= 2
    assert (colour_at((AGENT_AT[0] - 3.5, AGENT_AT[1])) == 255).all()


def test_agent_colour_follows_its_mode():
    result = tiny_result(samples=3)
    result.modes[1], result.modes[2] = AVOIDING, LEADER
    renderer = render.FrameRenderer(result, render.FrameStyle(size=(320, 320), heatmap=False))
    row, col = renderer.pixel(AGENT_AT)
    for k, mode in enumerate((FORMATION, AVOIDING, LEADER)):
        renderer.draw(k)
        assert np.abs(renderer.image()[row, col].astype(int)
                      - rgb(render.MODE_COLORS[mode])).max() <= 2


def test_contact_is_marked_while_it_happens_and_a_short_one_is_not_skipped():
    contact = ContactEpisode("agent-obstacle", 0, 0, begin=0.3, end=0.35, x=40.0, y=70.0)
    result = tiny_result(samples=10, contacts=[contact])
    renderer = render.FrameRenderer(result, render.FrameStyle(size=(400, 400), heatmap=False))
    row, col = renderer.pixel((contact.x, contact.y))
    marker = rgb(render.CONTACT_COLOR)

    def ring_drawn() -> bool:
        window = renderer.image()[row - 40:row + 41, col - 40:col + 41].astype(int)
        return bool((np.abs(window - marker).max(axis=2) <= 8).sum() > 20)

    renderer.draw(2)                # t = 0.2: before it
    assert not ring_drawn()
    renderer.draw(3)                # t = 0.3: it begins
    assert ring_drawn()
    renderer.draw(4, since=2)       # t = 0.4: over already, but it happened since t = 0.2
    assert ring_drawn()
    renderer.draw(6, since=4)       # t = 0.6: long over
    assert not ring_drawn()


def test_a_diverged_run_still_renders_at_a_finite_camera(tmp_path):
    result = team_result(samples=5)
    result.positions[-1, 1] = np.nan
    result.positions[-2, 0] = np.inf
    assert np.isfinite(render.camera(result)).all()
    renderer = render.FrameRenderer(result, render.FrameStyle(size=(320, 320)))
    renderer.save(4, tmp_path / "last.png", since=3)
    assert renderer.image().shape == (320, 320, 3)


def test_graph_edges_point_the_way_information_flows():
    adjacency = np.array([[0, 1, 0], [0, 0, 0], [1, 1, 0]], dtype=float)  # 0 <- 1, 2 <- 0, 1
    receivers, senders, total = render.graph_edges(adjacency, max_edges=10)
    assert total == 3 and list(zip(receivers, senders, strict=True)) == [
        (0, 1), (2, 0), (2, 1)]
    sparse = render.graph_edges(scipy.sparse.csr_array(adjacency), max_edges=10)
    assert [list(a) for a in sparse[:2]] == [list(receivers), list(senders)]
    assert len(render.graph_edges(adjacency, max_edges=2)[0]) == 2

    x = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])
    tail, vector = render.edge_arrows(x, np.ones(3), receivers[:1], senders[:1])
    np.testing.assert_allclose(tail, [[9.0, 0.0]])           # leaves agent 1's surface
    np.testing.assert_allclose(tail + vector, [[1.0, 0.0]])  # ends at agent 0's surface


def test_frame_count_follows_every_frames_are_png_and_renders_are_identical(tmp_path):
    folder = team_result(samples=23).save(tmp_path / "run")
    assert main(["render", str(folder), "--every", "5", "--quiet", "--workers", "2"]) == 0
    frames = sorted((folder / "frames").glob("*.png"))
    assert [p.name for p in frames] == [f"frame_{k:05d}.png" for k in range(5)]  # 0, 5, ..., 20
    first = [p.read_bytes() for p in frames]
    for data in first:
        assert data.startswith(b"\x89PNG\r\n\x1a\n")
    for p in frames:
        with Image.open(p) as png:
            png.verify()

    assert main(["render", str(folder), "--every", "5", "--quiet", "--workers", "1"]) == 0
    assert [p.read_bytes() for p in sorted((folder / "frames").glob("*.png"))] == first

    assert main(["render", str(folder), "--every", "7", "--quiet"]) == 0
    assert len(list((folder / "frames").glob("*.png"))) == 4                  # 0, 7, 14, 21


def test_run_frames_every_writes_frames_and_every_folder_has_metrics_png(tmp_path):
    scenario = tmp_path / "short.toml"
    scenario.write_text("[simulation]\nduration = 1.0\nrecord_every = 5\n")
    out = tmp_path / "out"
    assert main(["run", str(scenario), "--out", str(out), "--frames-every", "4",
                 "--quiet"]) == 0
    samples = len(Result.load(out).t)                                        # 21: t = 0..1
    assert len(list((out / "frames").glob("frame_*.png"))) == len(range(0, samples, 4))
    for name in ("metrics.png", "trajectory.png"):
        with Image.open(out / name) as png:
            assert png.size[0] > 500 and np.ptp(np.asarray(png.convert("L"))) > 100


def test_plot_files_are_deterministic(tmp_path):
    result = team_result()
    render.plot_metrics(result, tmp_path / "a.png")
    render.plot_metrics(result, tmp_path / "b.png")
    assert (tmp_path / "a.png").read_bytes() == (tmp_path / "b.png").read_bytes()


@pytest.mark.parametrize("make", [lambda p: p, lambda p: p / "missing"])
def test_render_without_a_result_exits_2_with_one_clear_line(tmp_path, make):
    folder = make(tmp_path)
    done = subprocess.run([sys.executable, "-m", "pmform", "render", str(folder)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "a pmform run folder" in lines[0] and str(folder) in lines[0]
    assert not (folder / "frames").exists()


def test_video_without_the_extra_says_how_to_get_it(tmp_path, monkeypatch, capsys):
    folder = team_result().save(tmp_path / "run")
    monkeypatch.setitem(sys.modules, "imageio", None)          # import imageio fails
    assert main(["render", str(folder), "--video", str(tmp_path / "v.gif"), "--quiet"]) == 2
    message = capsys.readouterr().err.strip()
    assert "pmform[video]" in message and len(message.splitlines()) == 1
    assert not (folder / "frames").exists()
    assert main(["render", str(folder), "--video", str(tmp_path / "v.avi")]) == 2


def test_gif_and_mp4_when_the_extra_is_installed(tmp_path):
    pytest.importorskip("imageio")
    pytest.importorskip("imageio_ffmpeg")
    folder = team_result().save(tmp_path / "run")
    for name in ("v.gif", "v.mp4"):
        assert main(["render", str(folder), "--every", "4", "--video", str(tmp_path / name),
                     "--quiet", "--workers", "1"]) == 0
    import imageio.v3 as iio

    assert iio.imread(tmp_path / "v.gif", index=None).shape[:3] == (6, 800, 800)
    with Image.open(tmp_path / "v.gif") as gif:
        gif.seek(1)
        assert gif.info["duration"] == 50                           # ms: 20 frames/s
    assert (tmp_path / "v.mp4").stat().st_size > 1000
