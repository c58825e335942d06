"""A small PNG encoder that writes no time stamp or software tag, so that two renders of a
run are byte-identical."""

from __future__ import annotations

import struct
import zlib
from collections.abc import Mapping

import matplotlib

matplotlib.use("Agg")
import numpy as np


def _png_chunk(tag: bytes, body: bytes) -> bytes:
    return (struct.pack(">I", len(body)) + tag + body
            + struct.pack(">I", zlib.crc32(tag + body)))


def encode_png(rgb: np.ndarray, level: int = 3, *,
               text: Mapping[str, str] | None = None) -> bytes:
    """An RGB image as PNG bytes: 8-bit truecolour, rows unfiltered, zlib at ``level``.

    Frames are large flat areas, where unfiltered rows compress as well as Pillow's adaptive
    filters at a third of the time. The file holds no time stamp and no text but ``text``,
    so equal pixels (and equal text) give equal bytes.

    Parameters
    ----------
    rgb : (H, W, 3) uint8 array
    level : int
        zlib level, 0-9.
    text : mapping of str to str, optional
        ``tEXt`` chunks to write before the pixels (keyword: 1-79 Latin-1 characters;
        Pillow reads them into ``Image.info``).
    """
    chunks = b""
    for keyword, value in (text or {}).items():
        if not 0 < len(keyword) < 80 or "\0" in keyword:
            raise ValueError(f"PNG text keyword {keyword!r}: expected 1-79 characters")
        chunks += _png_chunk(b"tEXt", keyword.encode("latin-1") + b"\0"
                             + value.encode("latin-1"))
    height, width, _ = rgb.shape
    rows = np.empty((height, 1 + 3 * width), dtype=np.uint8)
    rows[:, 0] = 0                                          # filter type "none"
    rows[:, 1:].reshape(height, width, 3)[...] = rgb         # one strided copy, no temporary
    header = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + _png_chunk(b"IHDR", header) + chunks
            + _png_chunk(b"IDAT", zlib.compress(rows.tobytes(), level))
            + _png_chunk(b"IEND", b""))
