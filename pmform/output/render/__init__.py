"""Pictures of a run, drawn headless with Matplotlib's Agg backend from a Result's arrays.

Four kinds of picture:

* :func:`plot_trajectory` and :func:`plot_metrics`: the two summary plots of every output
  folder (``trajectory.png``, ``metrics.png``); given no path, they (and
  :func:`contact_sheet`) return the Matplotlib figure instead of writing a file, for a
  notebook to show.
* :class:`FrameRenderer`: one frame of the run at a recorded sample, at a fixed camera that
  holds the whole run: potential heat map, obstacles with their detection radius, agents at
  their true radius coloured by mode, communication graph, target, fading trails, contact
  episodes, time and status.
* :func:`render_frames` and :func:`write_video`: every K-th sample as
  ``frames/frame_00000.png...``, split across worker processes, and optionally a GIF or MP4.
* :func:`animate`: a Matplotlib ``FuncAnimation`` of the run, which a notebook shows with
  ``HTML(anim.to_jshtml())``.

Frames are fast because nothing is rebuilt per frame: the static picture (axes, heat map,
obstacles, target, legend) is drawn once and kept as a pixel buffer; each frame restores it
and draws only the moving artists (a handful of collections whose offsets and colours are
updated in place). A frame is the same bytes whichever worker draws it, and PNGs carry no
time stamp or software tag, so two renders of one run are byte-identical.

Rooms: :mod:`~pmform.output.render.scene` (colours, style, camera, obstacles, heat map, graph
arrows), :mod:`~pmform.output.render.frames` (frames and their worker processes),
:mod:`~pmform.output.render.png` (the encoder), :mod:`~pmform.output.render.video`,
:mod:`~pmform.output.render.plots` (summary plots, contact sheet),
:mod:`~pmform.output.render.animate` (the notebook animation; the package's ``animate`` is
the function).
"""

import contextlib
import sys
from collections.abc import Iterator

import matplotlib


@contextlib.contextmanager
def _keeping_backend() -> Iterator[None]:
    """Give back the Matplotlib backend the program had chosen once the modules below are
    loaded: they call ``matplotlib.use("Agg")`` as they load, although every picture here
    is drawn on an Agg canvas of its own, so that importing pmform's pictures (in a Jupyter
    notebook, say) leaves the program's pyplot figures working as before."""
    pyplot = sys.modules.get("matplotlib.pyplot")
    backend = dict.__getitem__(matplotlib.rcParams, "backend")   # unresolved: may be "auto"
    fallback = matplotlib.rcParams["backend_fallback"]
    try:
        yield
    finally:
        if dict.__getitem__(matplotlib.rcParams, "backend") != backend:
            if pyplot is not None:
                pyplot.switch_backend(backend)
            else:
                dict.__setitem__(matplotlib.rcParams, "backend", backend)
        matplotlib.rcParams["backend_fallback"] = fallback


with _keeping_backend():
    from .animate import animate
    from .frames import (
        PROGRESS_ABOVE,
        FrameRenderer,
        default_workers,
        frame_path,
        frame_samples,
        render_frames,
    )
    from .plots import contact_sheet, plot_metrics, plot_trajectory
    from .png import encode_png
    from .scene import (
        AXES_RECT,
        BACKGROUND,
        CONTACT_COLOR,
        MODE_COLORS,
        OBSTACLE_COLOR,
        TRAIL_COLOR,
        FrameStyle,
        arrow_paths,
        camera,
        clearance_horizon,
        edge_arrows,
        graph_edges,
    )
    from .video import VIDEO_SUFFIXES, video_support, write_video

__all__ = ["AXES_RECT", "BACKGROUND", "CONTACT_COLOR", "MODE_COLORS", "OBSTACLE_COLOR",
           "PROGRESS_ABOVE", "TRAIL_COLOR", "VIDEO_SUFFIXES", "FrameRenderer", "FrameStyle",
           "animate", "arrow_paths", "camera", "clearance_horizon", "contact_sheet",
           "default_workers", "edge_arrows", "encode_png", "frame_path", "frame_samples",
           "graph_edges", "plot_metrics", "plot_trajectory", "render_frames", "video_support",
           "write_video"]
