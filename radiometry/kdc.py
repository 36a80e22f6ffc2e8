"""A direct decoder for Kodak DC50 raw files (KDC, TIFF compression 32867, "RADC").

The DC50's mosaic is a Huffman-coded stream of 2x2 blocks per colour plane with a per-band
quantiser, a plane predictor and a tone curve [1]_. LibRaw decodes it in ``unpack``, which is
two thirds of ``rawpy.postprocess(half_size=True)`` on rawpy's own test file
``RAW_KODAK_DC50.KDC`` (4.2 of 6.3 ms), so after it no post-processing could be 1.5x faster
than rawpy. This module decodes
the stream itself, in C (the optional extension ``camoptics.radiometry._radc``, ``radiometry/_radc.c``,
built by ``pip install``) in about 1.8 ms, and reads the metadata LibRaw would give from the
TIFF tags, so that a KDC never opens LibRaw.

What it reproduces of LibRaw's ``kodak_radc_load_raw`` [2]_, to the bit (tests/radiometry/
test_kdc.py compares both on the real file and on KDCs written by the tests around streams of
random codes, which exercise every table and wrap the 16-bit state around about 1100 times a
frame): the 19 code tables (the last one chosen by the CompressedBitsPerPixel tag), the
MSB-first bit reader without byte stuffing, the rescaling of the three planes' state by the
ratio of consecutive 6-bit quantisers, the run-length and escape codes, C's truncating integer
division, the reconstruction of red and blue from their differences to the neighbouring greens,
and the five-segment tone curve (in single precision, as LibRaw computes it). LibRaw's model table
supplies what the file does not say: the 768 x 512 frame, black 0, white 0x3fff, ISO 84 and unit
white-balance multipliers. The strip is read where the SubIFD's StripOffsets says (19712 in the
DC50's files, the offset LibRaw assumes).

The colour matrix is the file's own (tag 37400, :func:`color_matrix`), which LibRaw applies for
its sRGB output but rawpy does not expose; the LibRaw path of :mod:`camoptics.radiometry.raw` reads it too.

A file this module does not handle (another Kodak model, no RADC strip, a truncated or corrupt
stream, an install without the extension) gives ``None`` and the caller falls back to LibRaw.

References
----------
.. [1] D. Coffin, dcraw.c (1997-2018), ``kodak_radc_load_raw`` and the DC50 entry of
   ``identify``: the only public description of the format.
.. [2] LibRaw 0.21: ``src/decoders/kodak_decoders.cpp`` (``kodak_radc_load_raw``),
   ``src/metadata/identify.cpp`` (DC50: 768x512, data offset 19712, ISO 84, unit multipliers)
   and ``src/metadata/tiff.cpp`` (tag 37400, "old Kodak KDC tag", read into ``rgb_cam``).
"""

from __future__ import annotations

import itertools
import os
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["KdcMosaic", "color_matrix", "decode_radc", "have_decoder", "radc_curve", "radc_tables", "read_kdc_mosaic"]

#: TIFF Compression code of a Kodak DC50 RADC stream.
COMPRESSION_RADC = 32867
#: Frame of every RADC camera (LibRaw refuses larger ones as corrupt).
WIDTH, HEIGHT = 768, 512
#: The DC50's sensor pattern as the decoder lays it out: green at (even, even), red at
#: (even, odd), blue at (odd, even).
PATTERN = "GRBG"
#: White level: the tone curve's top (LibRaw sets ``maximum = 0x3fff``).
WHITE = 0x3FFF
#: The DC50's ISO, from LibRaw's model table (the file has no ISO tag).
ISO = 84.0

# The RADC code tables as (code length, value) pairs; a table holds 256 >> length entries of
# each pair, so the 8-bit peek of the stream indexes it directly. Tables 0-8: the next block
# kind given the last one ("tree"); 9: run length; 10: step of a run; 11-17: the difference
# added to the prediction for block kinds 1-7. (Table 18, the 8-bit escape, is built from
# CompressedBitsPerPixel.)
_CODES: tuple[tuple[tuple[int, int], ...], ...] = (
    ((1, 1), (2, 3), (3, 4), (4, 2), (5, 7), (6, 5), (7, 6), (7, 8)),
    ((1, 0), (2, 1), (3, 3), (4, 4), (5, 2), (6, 7), (7, 6), (8, 5), (8, 8)),
    ((2, 1), (2, 3), (3, 0), (3, 2), (3, 4), (4, 6), (5, 5), (6, 7), (6, 8)),
    ((2, 0), (2, 1), (2, 3), (3, 2), (4, 4), (5, 6), (6, 7), (7, 5), (7, 8)),
    ((2, 1), (2, 4), (3, 0), (3, 2), (3, 3), (4, 7), (5, 5), (6, 6), (6, 8)),
    ((2, 3), (3, 1), (3, 2), (3, 4), (3, 5), (3, 6), (4, 7), (5, 0), (5, 8)),
    ((2, 3), (2, 6), (3, 0), (3, 1), (4, 4), (4, 5), (4, 7), (5, 2), (5, 8)),
    ((2, 4), (2, 7), (3, 3), (3, 6), (4, 1), (4, 2), (4, 5), (5, 0), (5, 8)),
    ((2, 6), (3, 1), (3, 3), (3, 5), (3, 7), (3, 8), (4, 0), (5, 2), (5, 4)),
    ((2, 0), (2, 1), (3, 2), (3, 3), (4, 4), (4, 5), (5, 6), (5, 7), (4, 8)),
    ((1, 0), (2, 2), (2, -2)),
    ((1, -3), (1, 3)),
    ((2, -17), (2, -5), (2, 5), (2, 17)),
    ((2, -7), (2, 2), (2, 9), (2, 18)),
    ((2, -18), (2, -9), (2, -2), (2, 7)),
    ((2, -28), (2, 28), (3, -49), (3, -9), (3, 9), (4, 49), (5, -79), (5, 79)),
    ((2, -1), (2, 13), (2, 26), (3, 39), (4, -16), (5, 55), (6, -37), (6, 76)),
    ((2, -26), (2, -13), (2, 1), (3, -39), (4, 16), (5, -55), (6, -76), (6, 37)),
)

# Knots of the tone curve (code, output), joined by straight lines.
_CURVE_KNOTS = ((0, 0), (1280, 1344), (2320, 3616), (3328, 8000), (4095, 16383), (65535, 16383))


def radc_tables(cbpp: int) -> NDArray[np.uint16]:
    """The 19 lookup tables of 256 entries, each ``length << 8 | (value & 0xff)``.

    Parameters
    ----------
    cbpp : int
        Numerator of the file's CompressedBitsPerPixel tag: 243 makes the escape table 6-bit
        codes of 2-bit steps, anything else 5-bit codes of 3-bit steps.
    """
    table = np.zeros((19, 256), np.uint16)
    for t, codes in enumerate(_CODES):
        entries = [(length << 8) | (value & 0xFF) for length, value in codes for _ in range(256 >> length)]
        if len(entries) != 256:  # pragma: no cover - a typo in _CODES
            raise AssertionError(f"RADC table {t} has {len(entries)} entries, expected 256")
        table[t] = entries
    s = 2 if cbpp == 243 else 3
    c = np.arange(256)
    table[18] = ((8 - s) << 8) | (c >> s << s) | (1 << (s - 1))
    return table


def radc_curve() -> NDArray[np.uint16]:
    """The 65536-entry tone curve, in LibRaw's single-precision arithmetic, truncated."""
    curve = np.zeros(0x10000, np.uint16)
    for (x0, y0), (x1, y1) in itertools.pairwise(_CURVE_KNOTS):
        c = np.arange(x0, x1 + 1)
        t = (c - x0).astype(np.float32) / np.float32(x1 - x0) * np.float32(y1 - y0) + np.float32(y0)
        curve[x0 : x1 + 1] = (t.astype(np.float64) + 0.5).astype(np.uint16)
    return curve


_STATUS = {1: "the stream ends before the frame does", 2: "a band's quantiser is 0"}


def _extension() -> Any | None:
    """The compiled decoder ``camoptics.radiometry._radc``, or ``None`` when it was not built."""
    try:
        from camoptics.radiometry import _radc
    except ImportError:
        return None
    return _radc


def have_decoder() -> bool:
    """Whether this install can decode RADC streams itself (the C extension was built)."""
    return _extension() is not None


def decode_radc(stream: bytes | memoryview | NDArray[np.uint8], cbpp: int) -> NDArray[np.uint16]:
    """Decode a RADC stream into the 512 x 768 raw mosaic (tone curve applied, 0..0x3fff).

    Parameters
    ----------
    stream : bytes-like
        The image strip (from its first byte to the end of the file is fine).
    cbpp : int
        Numerator of CompressedBitsPerPixel (see :func:`radc_tables`).

    Raises
    ------
    ValueError
        If the stream is corrupt or truncated.
    ImportError
        If the C extension was not built (no compiler at install time).
    """
    ext = _extension()
    if ext is None:
        raise ImportError(
            "decoding a Kodak RADC stream needs the camoptics.radiometry._radc extension (reinstall with a C compiler)"
        )
    lengths, values = _tables(cbpp)
    out = np.empty((HEIGHT, WIDTH), np.uint16)
    status = ext.decode(stream, lengths, values, _CURVE, out, HEIGHT, WIDTH)
    if status:
        raise ValueError(f"Kodak RADC stream: expected {WIDTH}x{HEIGHT} pixels, but {_STATUS[int(status)]}")
    return out


_CURVE = radc_curve()
_TABLE_CACHE: dict[int, tuple[NDArray[np.uint8], NDArray[np.uint8]]] = {}


def _tables(cbpp: int) -> tuple[NDArray[np.uint8], NDArray[np.uint8]]:
    """Code lengths and value bytes of :func:`radc_tables`, as the extension takes them."""
    key = 243 if cbpp == 243 else 0
    if key not in _TABLE_CACHE:
        t = radc_tables(cbpp)
        _TABLE_CACHE[key] = ((t >> 8).astype(np.uint8), (t & 0xFF).astype(np.uint8))
    return _TABLE_CACHE[key]


@dataclass(frozen=True)
class KdcMosaic:
    """The mosaic of a Kodak DC50 file and what LibRaw would report of it.

    Attributes
    ----------
    data : uint16 array, shape (512, 768)
        The raw mosaic after the tone curve, black 0, white :data:`WHITE`.
    pattern : str
        :data:`PATTERN`.
    white : float
        :data:`WHITE`.
    tags : dict
        The tags RawInfo and its EXIF read (Make, Model, DateTime, ExposureTime, FNumber,
        FocalLength, ...), by tifffile's names, from IFD 0, its SubIFDs and its EXIF IFD.
    color_matrix : (3, 3) array or None
        Camera RGB (white-balanced) -> linear sRGB from the file (:func:`color_matrix`).
    decoder : str
        What decoded the pixels, for the sidecar.
    """

    data: NDArray[np.uint16]
    pattern: str
    white: float
    tags: dict[str, Any]
    color_matrix: NDArray[np.float64] | None
    decoder: str


#: What the sidecars name as the decoder of a DC50's pixels.
DECODER = "camoptics RADC (C extension camoptics.radiometry._radc)"
#: Where :func:`color_matrix` comes from, for RawInfo.color_matrix_source.
MATRIX_SOURCE = "KDC tag 37400 (LibRaw's rgb_cam)"


# TIFF field types: (struct code, bytes per value); 5 and 10 are pairs of 32-bit integers.
_TYPES = {1: ("B", 1), 2: ("s", 1), 3: ("H", 2), 4: ("I", 4), 5: ("I", 8), 6: ("b", 1), 7: ("s", 1),
          8: ("h", 2), 9: ("i", 4), 10: ("i", 8), 11: ("f", 4), 12: ("d", 8), 16: ("Q", 8)}
#: Tags the DC50 path reads, by the names tifffile gives them (RawInfo and EXIF use the names).
_NAMES = {271: "Make", 272: "Model", 306: "DateTime", 33434: "ExposureTime", 33437: "FNumber",
          34855: "ISOSpeedRatings", 36867: "DateTimeOriginal", 37386: "FocalLength"}
_SUBIFDS, _EXIF_IFD = 330, 34665


def _ifd(data: bytes, offset: int, order: str) -> dict[int, Any]:
    """The entries of the classic-TIFF IFD at ``offset``: code -> value, in tifffile's shapes
    (a single number as is, several as a tuple, rationals as flat (num, den, ...) tuples,
    ASCII as str without its NULs, UNDEFINED as bytes)."""
    (n,) = struct.unpack_from(order + "H", data, offset)
    if not 0 < n < 4096 or offset + 2 + 12 * n > len(data):
        raise ValueError(f"expected a TIFF IFD at byte {offset}, got {n} entries")
    out: dict[int, Any] = {}
    for k in range(n):
        code, typ, count = struct.unpack_from(order + "HHI", data, offset + 2 + 12 * k)
        if typ not in _TYPES:
            continue
        fmt, size = _TYPES[typ]
        at = offset + 10 + 12 * k
        if size * count > 4:
            (at,) = struct.unpack_from(order + "I", data, at)
        if at + size * count > len(data):
            continue  # a value past the end of the file: not one we can use
        if fmt == "s":
            raw = data[at : at + count]
            out[code] = raw.split(b"\0", 1)[0].decode("latin-1").strip() if typ == 2 else raw
            continue
        values = struct.unpack_from(f"{order}{count * (2 if typ in (5, 10) else 1)}{fmt}", data, at)
        out[code] = values[0] if len(values) == 1 else values
    return out


def _ifds(data: bytes) -> list[dict[int, Any]]:
    """IFD 0 of a classic TIFF, then its SubIFDs and EXIF IFD (the DC50 needs no others)."""
    if data[:4] not in (b"MM\0*", b"II*\0"):
        raise ValueError("expected a classic TIFF header, got none")
    order = ">" if data[:2] == b"MM" else "<"
    (first,) = struct.unpack_from(order + "I", data, 4)
    ifd0 = _ifd(data, first, order)
    out = [ifd0]
    subs = ifd0.get(_SUBIFDS, ())
    for off in (subs,) if isinstance(subs, int) else subs:
        out.append(_ifd(data, off, order))
    if isinstance(ifd0.get(_EXIF_IFD), int):
        out.append(_ifd(data, ifd0[_EXIF_IFD], order))
    return out


def _named(ifds: list[dict[int, Any]]) -> dict[str, Any]:
    """The tags RawInfo and EXIF use, by name; the first IFD that has one wins."""
    tags: dict[str, Any] = {}
    for ifd in ifds:
        for code, name in _NAMES.items():
            if code in ifd:
                tags.setdefault(name, ifd[code])
    return tags


def _matrix_from_ifds(ifds: list[dict[int, Any]]) -> NDArray[np.float64] | None:
    for ifd in ifds:
        if 37400 not in ifd:
            continue
        v = np.asarray(ifd[37400], dtype=np.float64).ravel()
        if v.size != 24 or np.any(v[1::2] == 0):
            return None
        m = (v[0::2] / v[1::2]).reshape(3, 4)[:, 1:]
        return m if np.all(np.isfinite(m)) and np.any(m) else None
    return None


def color_matrix(path: str | os.PathLike[str]) -> NDArray[np.float64] | None:
    """The camera-to-sRGB matrix of an old Kodak KDC (TIFF tag 37400), or ``None``.

    The tag holds three rows of four signed rationals; dcraw and LibRaw skip the first of each
    row and take the other three as ``rgb_cam`` [1], the matrix from white-balanced camera RGB
    to linear sRGB that LibRaw's own sRGB output applies. rawpy does not expose ``rgb_cam``
    (its ``color_matrix`` is LibRaw's ``cmatrix``, all zero for the DC50), so without this
    tag the KDC would have no colour matrix at all.
    """
    try:
        return _matrix_from_ifds(_ifds(Path(path).read_bytes()))
    except (OSError, ValueError, struct.error):
        return None


def _strip(ifds: list[dict[int, Any]]) -> tuple[int, int] | None:
    """``(offset, cbpp)`` of the RADC strip, or ``None`` when the file has none."""
    for ifd in ifds:
        if ifd.get(259) != COMPRESSION_RADC:  # Compression
            continue
        offsets = ifd.get(273)  # StripOffsets: the DC50 writes one strip
        if not isinstance(offsets, int):
            return None
        # CompressedBitsPerPixel, a rational; LibRaw reads its numerator (0 when it is missing)
        cbpp = ifd.get(37122)
        return offsets, int(cbpp[0]) if isinstance(cbpp, tuple) and cbpp else 0
    return None


def read_kdc_mosaic(path: str | os.PathLike[str]) -> KdcMosaic | None:
    """Read a Kodak DC50 KDC without LibRaw, or ``None`` when this module cannot.

    ``None`` means: not a TIFF, not a DC50 (LibRaw's test: the model contains "DC50"), no RADC
    strip, no ``camoptics.radiometry._radc`` extension, or a stream that does not decode (LibRaw then
    decodes it and reports what it finds).
    """
    p = Path(path)
    if _extension() is None:
        return None
    try:
        data = p.read_bytes()
        ifds = _ifds(data)
    except (OSError, ValueError, struct.error):  # not a classic TIFF: LibRaw decides
        return None
    tags = _named(ifds)
    if "DC50" not in str(tags.get("Model", "")) or "kodak" not in str(tags.get("Make", "")).lower():
        return None
    strip = _strip(ifds)
    if strip is None or not 0 < strip[0] < len(data):
        return None
    offset, cbpp = strip
    stream = memoryview(data)[offset:]  # LibRaw reads on to the end of the file, not to the strip's count
    try:
        raw = decode_radc(stream, cbpp)
    except ValueError:
        return None
    matrix = _matrix_from_ifds(ifds)
    return KdcMosaic(data=raw, pattern=PATTERN, white=float(WHITE), tags=tags, color_matrix=matrix, decoder=DECODER)
