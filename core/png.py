"""A fast reader for the common PNG: 8 bits a sample, not interlaced, no palette.

The reader follows the PNG specification [1]_ (chunk layout, IHDR, the five scanline filters)
and inflates with libdeflate [2]_. Decoding a 24-MP grey PNG with OpenCV (libpng and zlib) takes
about 240 ms, and in the
calibration pipeline both we and the baseline (``cv2.imread``) pay it for every view, so it was
three quarters of either's CPU time (``benchmarks/bench_calibrate.py``). Here the IDAT stream is
inflated by libdeflate (through imagecodecs, already a dependency: 46 ms instead of zlib's
95-140 ms) and the scanline filters are undone by the small C extension
``camoptics.core._pngc`` (50 ms): about 100 ms in all, with the same pixels as libpng.

Anything else (16-bit samples, palettes, interlacing, a damaged file, no C extension) makes
:func:`read_png_u8` return ``None``, and the caller decodes the file with OpenCV as before, which
also reports the errors.

References
----------
.. [1] W3C, "Portable Network Graphics (PNG) Specification (Second Edition)", ISO/IEC
   15948:2003, sections 5.3 (chunk layout), 11.2.2 (IHDR), 9 (filtering), 10 (compression).
.. [2] E. Biggers, libdeflate, https://github.com/ebiggers/libdeflate (zlib-format inflate).
"""

from __future__ import annotations

import os
import struct
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

__all__ = ["have_fast_png", "read_png_u8"]

_SIGNATURE = b"\x89PNG\r\n\x1a\n"
#: Channels of each 8-bit colour type this reader handles (grey, RGB, grey + alpha, RGBA).
_CHANNELS = {0: 1, 2: 3, 4: 2, 6: 4}


def _extension() -> Any | None:
    try:
        from camoptics.core import _pngc
    except ImportError:
        return None
    return _pngc


def have_fast_png() -> bool:
    """Whether :func:`read_png_u8` can decode (the C extension ``camoptics.core._pngc`` was
    built and imagecodecs has libdeflate)."""
    if _extension() is None:
        return False
    try:
        import imagecodecs
    except ImportError:
        return False
    return bool(getattr(imagecodecs, "DEFLATE", None) and imagecodecs.DEFLATE.available)


def read_png_u8(path: str | os.PathLike[str]) -> NDArray[np.uint8] | None:
    """Decode an 8-bit, non-interlaced, non-palette PNG file, or return ``None``.

    Parameters
    ----------
    path : path-like
        The file.

    Returns
    -------
    ndarray of uint8, shape (H, W) or (H, W, C), or None
        The samples in the file's order (grey; grey, alpha; R, G, B; R, G, B, A), equal to
        libpng's; ``None`` when the file is not such a PNG or cannot be decoded here (the caller
        then uses OpenCV).
    """
    ext = _extension()
    if ext is None or not have_fast_png():
        return None
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except OSError:
        return None
    if not data.startswith(_SIGNATURE):
        return None
    import imagecodecs

    pos, n = len(_SIGNATURE), len(data)
    header: tuple[int, ...] | None = None
    idat: list[memoryview] = []
    view = memoryview(data)
    while pos + 12 <= n:
        length, kind = struct.unpack_from(">I4s", data, pos)
        end = pos + 12 + length
        if end > n:
            return None
        body = view[pos + 8 : pos + 8 + length]
        # the chunk's CRC-32 (of its type and data), as libpng checks it: 4 ms for 10 MB
        crc = imagecodecs.deflate_crc32  # cast: its stubs say bytes; it takes any buffer, as this memoryview
        if kind in (b"IHDR", b"IDAT") and crc(cast(bytes, body), crc(kind)) != (
            struct.unpack_from(">I", data, end - 4)[0]
        ):
            return None
        if kind == b"IHDR":
            if length != 13:
                return None
            header = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat.append(body)
        elif kind == b"IEND":
            break
        elif kind == b"PLTE":
            return None
        pos = end
    if header is None or not idat:
        return None
    width, height, depth, colour, compression, filtering, interlace = header
    channels = _CHANNELS.get(colour)
    if depth != 8 or channels is None or compression or filtering or interlace or not width or not height:
        return None
    stride = width * channels
    size = height * (stride + 1)
    try:  # libdeflate checks the stream's Adler-32: a damaged file fails here
        raw = imagecodecs.deflate_decode(b"".join(idat), out=size)
    except Exception:
        return None
    if len(raw) != size:
        return None
    out = np.empty((height, width, channels) if channels > 1 else (height, width), dtype=np.uint8)
    if ext.unfilter(raw, out, height, stride, channels) != -1:  # a line with an unknown filter type
        return None
    return out
