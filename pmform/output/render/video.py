"""Frames encoded as a GIF or an MP4 (the optional extra ``pmform[video]``)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")

from ..folders import check_file, record_file

if TYPE_CHECKING:

    pass


VIDEO_SUFFIXES = (".gif", ".mp4")


def video_support(path: str | Path) -> str | None:
    """Why a video cannot be written to ``path`` (wrong suffix, missing optional extra), or
    None when it can."""
    suffix = Path(path).suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        return f"video {path}: expected a file name ending in {' or '.join(VIDEO_SUFFIXES)}"
    needed = ["imageio"] + (["imageio_ffmpeg"] if suffix == ".mp4" else [])
    for module in needed:
        try:
            __import__(module)
        except ImportError:
            return (f"video {path}: needs the optional extra 'video' "
                    f"(pip install 'pmform[video]', i.e. imageio and imageio-ffmpeg); "
                    f"{module} is not installed")
    return None


def write_video(frames: list[Path], path: str | Path, *, fps: float = 20.0,
                owner: str | Path | None = None) -> Path:
    """Encode PNG frames as a GIF or an MP4 (H.264 through imageio-ffmpeg's own ffmpeg).

    Frames are read one at a time; an MP4 is streamed to the encoder, a GIF is assembled by
    Pillow in memory (keep GIFs short). The video is written under a temporary name and
    renamed into place. An existing file at ``path`` is replaced only when it is the video
    pmform wrote there from the run folder ``owner`` (see :func:`pmform.output.folders.check_file`);
    the new one is recorded there.

    Raises
    ------
    RuntimeError
        When the optional extra ``pmform[video]`` is missing or the suffix is not supported.
    OutputError
        When ``path`` holds a file pmform did not write, or cannot be written.
    """
    problem = video_support(path)
    if problem:
        raise RuntimeError(problem)
    check_file(path, owner=owner)
    import imageio.v2 as imageio

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp-{os.getpid()}{path.suffix}")
    options = ({"duration": 1000.0 / fps, "loop": 0} if path.suffix.lower() == ".gif"  # ms
               else {"fps": fps, "codec": "libx264", "pixelformat": "yuv420p",
                     "macro_block_size": 16})
    try:
        with imageio.get_writer(tmp, **options) as writer:
            for frame in frames:
                writer.append_data(imageio.imread(frame))
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    if owner is not None:
        record_file(owner, path)
    return path
