"""PNG files of the report's figures, written from the Agg canvas's pixels with zlib.

matplotlib's ``savefig(format="png")`` hands the RGBA buffer to Pillow, whose encoder tries the
five PNG row filters on every row and keeps the alpha channel. The report's figures are opaque
(white background) plots made of large flat areas, for which the filter search buys nothing: one
zlib pass over unfiltered RGB rows at level 3 took half of Pillow's time and gave 12 % smaller
files on the demo's 22 figures (docs/performance.md, round 4). The pixels are the same (tested
by decoding with Pillow); a figure with any transparent pixel keeps its alpha channel.
"""

from __future__ import annotations

import struct
import zlib

import matplotlib
import numpy as np
from numpy.typing import NDArray

__all__ = ["encode_png"]

_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_SOFTWARE = f"Matplotlib version{matplotlib.__version__}, https://matplotlib.org/"  # as savefig


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def encode_png(rgba: NDArray[np.uint8], *, dpi: float, level: int = 3) -> bytes:
    """An 8-bit PNG of ``rgba`` (height, width, 4), RGB when every pixel is opaque, with the
    resolution ``dpi`` (pHYs) and the Software text savefig writes; zlib ``level`` 0-9."""
    pixels = np.asarray(rgba, dtype=np.uint8)
    if pixels.ndim != 3 or pixels.shape[2] != 4:
        raise ValueError(f"encode_png: expected an RGBA array (h, w, 4), got shape {pixels.shape}")
    opaque = bool(np.all(pixels[..., 3] == 255))
    channels = pixels[..., :3] if opaque else pixels
    height, width, depth = channels.shape
    rows = np.empty((height, width * depth + 1), dtype=np.uint8)
    rows[:, 0] = 0  # filter type None on every row
    rows[:, 1:] = channels.reshape(height, width * depth)
    header = struct.pack(">IIBBBBB", width, height, 8, 2 if opaque else 6, 0, 0, 0)
    per_metre = round(dpi / 0.0254)
    return b"".join(
        (
            _SIGNATURE,
            _chunk(b"IHDR", header),
            _chunk(b"pHYs", struct.pack(">IIB", per_metre, per_metre, 1)),
            _chunk(b"tEXt", b"Software\x00" + _SOFTWARE.encode("latin-1")),
            _chunk(b"IDAT", zlib.compress(rows.tobytes(), level)),
            _chunk(b"IEND", b""),
        )
    )
