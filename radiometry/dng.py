"""A direct reader for the CFA mosaic of DNG files (tifffile, with imagecodecs for JPEG tiles).

LibRaw's ``unpack`` is most of the time of a raw decode, and rawpy runs it before it answers
any metadata question (``black_level_per_channel``, ``raw_pattern``, even ``other`` trigger it).
A DNG is a TIFF whose tags say everything needed to scale the mosaic [1]_, so for DNGs this
module reads the raw IFD with tifffile instead: 2-3x faster on public test DNGs (syoyo/tinydng's
colorchart.dng 7-10 ms against LibRaw's 20 ms; imageio/test_images' Blackmagic.dng, four JPEG
tiles decoded on two threads, in about 55 ms against 135 ms).

What it reproduces of LibRaw's unpack [2]_: the active area (``ActiveArea``, LibRaw's
``raw_image_visible``), the ``LinearizationTable`` (entries past its end repeat the last, as
LibRaw's ``linear_table``), black levels per CFA position (``BlackLevel`` with
``BlackLevelRepeatDim`` 1x1 or 2x2), ``WhiteLevel``, the CFA pattern, ``AsShotNeutral`` and the
``ColorMatrixN``/``CalibrationIlluminantN`` tags. Anything outside that (black-level deltas,
non-Bayer CFAs, several samples per pixel, an odd active-area origin, no ``AsShotNeutral``, a
compression tifffile cannot decode here) returns ``None``, and the caller falls back to LibRaw.

Agreement with LibRaw (tests/radiometry/test_dng.py): colorchart.dng (uncompressed, 14-bit
packed) bit for bit. Blackmagic.dng's tiles are *lossy* 12-bit DCT JPEG (SOF1, not lossless
JPEG 92): libjpeg-turbo's and LibRaw's inverse DCTs round differently, so 4 % of the samples
differ by one 12-bit code (one step of the linearisation table), with zero mean; both are
within the IDCT accuracy JPEG allows (ITU-T T.81 Annex A.3.3, IEEE 1180).

References
----------
.. [1] Adobe, Digital Negative (DNG) Specification 1.6 (2020), chapters 4 ("Tags": ActiveArea,
   LinearizationTable, BlackLevel, WhiteLevel, CFAPattern, AsShotNeutral) and 5 ("Mapping Raw
   Values to Linear Reference Values").
.. [2] LibRaw ``src/decoders/dng.cpp`` (``lossless_dng_load_raw``, ``adobe_copy_pixel``) and
   ``linear_table``: the behaviour matched here.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from camoptics.core.limits import PixelLimitError, check_pixels

__all__ = [
    "DngMosaic",
    "camera_from_srgb",
    "merged_tags",
    "opcode_lists",
    "read_dng_mosaic",
    "read_opcode_lists",
    "tag_rationals",
]

# CIE XYZ (D65) from linear sRGB, IEC 61966-2-1 (the xyz_rgb table of dcraw); used only to
# turn a DNG ColorMatrix (XYZ -> camera) into camera-from-sRGB, as LibRaw does.
_XYZ_FROM_SRGB = np.array(
    [[0.412453, 0.357580, 0.180423], [0.212671, 0.715160, 0.072169], [0.019334, 0.119193, 0.950227]]
)

#: TIFF/EP PhotometricInterpretation of a colour filter array, and DNG's LinearRaw.
_CFA = 32803
_LINEAR_RAW = 34892
#: CFAPattern colour codes (TIFF/EP): 0 red, 1 green, 2 blue.
_LETTERS = "RGB"


@dataclass(frozen=True)
class DngMosaic:
    """The visible CFA mosaic of a DNG and the tags that scale it.

    Attributes
    ----------
    data : ndarray, shape (H, W), uint16
        The active area, linearised (the ``LinearizationTable`` applied), in raw DN.
    pattern : str
        The 2x2 CFA pattern from the top-left active pixel, row by row (``"RGGB"`` ...).
    black : ndarray, shape (2, 2)
        Black level per CFA position, DN.
    white : float
        ``WhiteLevel``, DN (after linearisation, as the DNG specification defines it).
    as_shot_neutral : ndarray, shape (3,)
        Camera RGB of the scene white (``AsShotNeutral``).
    tags : dict
        The raw IFD's tags, then IFD 0's and the EXIF IFD's (first one wins), by name.
    decoder : str
        What decoded the pixels.
    opcode_lists : dict
        The raw IFD's OpcodeList1/2/3 bytes by list number (:mod:`camoptics.radiometry.dngopcodes`).
    opcode_records : tuple of dict
        What OpcodeList1 did to the stored values (applied here, before linearisation).
    """

    data: NDArray[np.uint16]
    pattern: str
    black: NDArray[np.float64]
    white: float
    as_shot_neutral: NDArray[np.float64]
    tags: dict[str, Any]
    decoder: str
    opcode_lists: dict[int, bytes] = field(default_factory=dict)
    opcode_records: tuple[dict[str, Any], ...] = ()


def _floats(v: Any) -> NDArray[np.float64]:
    """A TIFF value (int, float, rational pair or tuple of them) as a flat float array."""
    if isinstance(v, (int, float, np.integer, np.floating)):
        return np.array([float(v)])
    a = np.asarray(v, dtype=np.float64).ravel()
    return a


def tag_rationals(v: Any, n: int) -> NDArray[np.float64] | None:
    """``n`` values from a RATIONAL tag that tifffile gives as flattened (num, den) pairs."""
    a = _floats(v)
    if a.size == 2 * n:
        den = a[1::2]
        if np.any(den == 0):
            return None
        return a[0::2] / den
    return a if a.size == n else None


def _raw_page(tif: Any, photometrics: tuple[int, ...] = (32803,)) -> Any | None:
    """The full-resolution raw IFD (NewSubfileType 0, CFA by default), in IFD 0 or a SubIFD."""
    candidates = []
    for page in tif.pages:
        candidates.append(page)
        sub = getattr(page, "pages", None)
        if sub is not None:
            candidates.extend(sub)
    for page in candidates:
        tags = page.tags
        nst = tags.get("NewSubfileType")
        if (nst.value if nst is not None else 0) == 0 and int(page.photometric) in photometrics:
            return page
    return None


def merged_tags(pages: Any) -> dict[str, Any]:
    """The tags of several IFDs (tifffile pages) by name, the EXIF IFD's spread in; first wins."""
    tags: dict[str, Any] = {}
    for page in pages:
        for tag in page.tags.values():
            if tag.name == "ExifTag" and isinstance(tag.value, dict):
                for k, v in tag.value.items():
                    tags.setdefault(k, v)
            else:
                tags.setdefault(tag.name, tag.value)
    return tags


def camera_from_srgb(tags: dict[str, Any]) -> NDArray[np.float64] | None:
    """Camera RGB from linear sRGB (rows not normalised) from the DNG colour tags, or ``None``.

    Camera from XYZ is ``AB CC CM`` [1] (chapter 6): AnalogBalance (diagonal), and the
    CameraCalibrationN and ColorMatrixN of one calibration illuminant (D65, code 21, when there
    is one, else the last present), times XYZ from sRGB.
    """
    found = []
    for n in (1, 2, 3):
        v = tags.get(f"ColorMatrix{n}")
        cm = None if v is None else tag_rationals(v, 9)
        if cm is not None:
            found.append((tags.get(f"CalibrationIlluminant{n}"), n, cm.reshape(3, 3)))
    if not found:
        return None
    d65 = [f for f in found if f[0] == 21]
    _, n, cam_xyz = d65[0] if d65 else found[-1]
    v = tags.get(f"CameraCalibration{n}")
    cc = None if v is None else tag_rationals(v, 9)
    if cc is not None:
        cam_xyz = cc.reshape(3, 3) @ cam_xyz
    v = tags.get("AnalogBalance")
    ab = None if v is None else tag_rationals(v, 3)
    if ab is not None and np.all(ab > 0):
        cam_xyz = np.diag(ab) @ cam_xyz
    return cam_xyz @ _XYZ_FROM_SRGB


def _pattern(tags: dict[str, Any]) -> NDArray[np.int64] | None:
    dim = tuple(int(x) for x in _floats(tags.get("CFARepeatPatternDim", (2, 2))))
    raw = tags.get("CFAPattern")
    if dim != (2, 2) or raw is None:
        return None
    codes = np.frombuffer(raw, np.uint8) if isinstance(raw, bytes) else np.asarray(raw).ravel()
    plane = tags.get("CFAPlaneColor")
    if plane is not None:
        plane_codes = np.frombuffer(plane, np.uint8) if isinstance(plane, bytes) else np.asarray(plane)
        if tuple(int(x) for x in plane_codes) != (0, 1, 2):
            return None
    if codes.size != 4 or sorted(codes.tolist()) != [0, 1, 1, 2]:
        return None
    quad = codes.reshape(2, 2).astype(np.int64)
    if not (quad[0, 0] == quad[1, 1] == 1 or quad[0, 1] == quad[1, 0] == 1):
        return None  # not a Bayer quad (the greens must sit on a diagonal)
    return quad


def _black(tags: dict[str, Any]) -> NDArray[np.float64] | None:
    for delta in ("BlackLevelDeltaH", "BlackLevelDeltaV"):
        if delta in tags and np.any(_floats(tags[delta]) != 0):
            return None  # per-row/column black: LibRaw's handling is not reproduced here
    dim = tuple(int(x) for x in _floats(tags.get("BlackLevelRepeatDim", (1, 1))))
    if dim not in ((1, 1), (2, 2)):
        return None
    vals = tag_rationals(tags.get("BlackLevel", 0), dim[0] * dim[1])
    if vals is None:
        return None
    return np.broadcast_to(vals.reshape(dim), (2, 2)).astype(np.float64).copy()


def opcode_lists(tags: dict[str, Any]) -> dict[int, bytes]:
    """OpcodeList1/2/3 of a raw IFD's tags (tifffile names) as bytes, by list number."""
    out = {}
    for n in (1, 2, 3):
        v = tags.get(f"OpcodeList{n}")
        if v is not None:
            out[n] = v if isinstance(v, bytes) else np.asarray(v, dtype=np.uint8).tobytes()
    return out


def read_opcode_lists(path: str | os.PathLike[str]) -> dict[int, bytes]:
    """The opcode lists of a DNG's raw IFD (CFA or LinearRaw), ``{}`` for anything else."""
    try:
        import tifffile

        with tifffile.TiffFile(path) as tif:
            if "DNGVersion" not in cast("tifffile.TiffPage", tif.pages[0]).tags:  # page 0: a TiffPage
                return {}
            page = _raw_page(tif, photometrics=(_CFA, _LINEAR_RAW))
            return {} if page is None else opcode_lists(merged_tags((page,)))
    except Exception:  # not a TIFF container: no DNG opcodes
        return {}


def read_dng_mosaic(path: str | os.PathLike[str], *, threads: int = 1, opcodes: bool = True) -> DngMosaic | None:
    """Read a DNG's visible CFA mosaic without LibRaw, or ``None`` when LibRaw must do it.

    Parameters
    ----------
    path : path-like
        A ``.dng`` file; any other suffix, or a DNG without a Bayer CFA this reader handles,
        gives ``None``.
    threads : int
        Threads for decoding tiles (tifffile's ``maxworkers``); 1 inside batch workers.
    opcodes : bool
        Apply OpcodeList1 to the stored values (before the LinearizationTable), as the DNG
        specification's chapter 7 orders it; lists 2 and 3 are returned for the decode.

    Returns
    -------
    DngMosaic or None
    """
    try:
        import tifffile
    except ImportError:  # pragma: no cover - a hard dependency
        return None
    p = Path(path)
    if p.suffix.lower() != ".dng":  # NEF, CR2, KDC ... are TIFF containers too: not worth a parse
        return None
    try:
        with open(p, "rb") as fh:
            head = fh.read(4)
        if head not in (b"II*\x00", b"MM\x00*"):
            return None
        with tifffile.TiffFile(p) as tif:
            if "DNGVersion" not in cast("tifffile.TiffPage", tif.pages[0]).tags:  # page 0: a TiffPage
                return None
            page = _raw_page(tif)
            if page is None or page.samplesperpixel != 1 or page.dtype is None:
                return None
            if page.dtype.kind != "u" or page.dtype.itemsize > 2:
                return None
            # the size the header states, before a tile is decoded (a corrupt ImageWidth of
            # 593653 would otherwise allocate 2.6 GB here)
            check_pixels(page.imagewidth, page.imagelength, f"{p}: raw image")
            tags = merged_tags((page, tif.pages[0]))
            # one segment (an uncompressed strip, the colorchart sample): no thread pool, whose
            # start-up tifffile pays even then (3 ms of a 40 ms half-size decode, cProfile)
            workers = 1 if len(page.dataoffsets) <= 1 else max(1, int(threads))
            data = page.asarray(maxworkers=workers)
            compression = int(page.compression)
    except PixelLimitError:
        raise
    except Exception:  # corrupt or unusual TIFF structure, a codec imagecodecs lacks: LibRaw
        return None
    if data.ndim != 2:
        return None
    lists = opcode_lists(merged_tags((page,)))
    records: tuple[dict[str, Any], ...] = ()
    if opcodes and 1 in lists:
        from camoptics.radiometry.dngopcodes import apply_opcodes, parse_opcode_list

        stored, recs = apply_opcodes(data, parse_opcode_list(lists[1], list_number=1), stage=1)
        data = np.clip(np.rint(stored), 0, np.iinfo(data.dtype).max).astype(data.dtype)
        records = tuple(recs)
    pat = _pattern(tags)
    black = _black(tags)
    neutral = tag_rationals(tags.get("AsShotNeutral"), 3) if "AsShotNeutral" in tags else None
    if pat is None or black is None or neutral is None or np.any(neutral <= 0):
        return None
    lin = tags.get("LinearizationTable")
    if lin is not None:
        table = np.asarray(lin, dtype=np.uint16).ravel()
        if table.size == 0:
            return None
        full = np.full(65536, table[-1], dtype=np.uint16)
        full[: min(table.size, 65536)] = table[:65536]
        data = full[data]
    top, left, bottom, right = 0, 0, data.shape[0], data.shape[1]
    if "ActiveArea" in tags:
        top, left, bottom, right = (int(x) for x in _floats(tags["ActiveArea"]))
        if top % 2 or left % 2 or not (0 <= top < bottom <= data.shape[0] and 0 <= left < right <= data.shape[1]):
            return None  # an odd origin would change the CFA phase; leave it to LibRaw
    data = np.ascontiguousarray(data[top:bottom, left:right], dtype=np.uint16)
    bps = int(_floats(tags.get("BitsPerSample", 16))[0])
    white = float(_floats(tags["WhiteLevel"])[0]) if "WhiteLevel" in tags else float(2**bps - 1)
    names = {1: "uncompressed", 7: "JPEG (libjpeg-turbo via imagecodecs)", 8: "Deflate"}
    return DngMosaic(
        data=data,
        pattern="".join(_LETTERS[c] for c in pat.ravel()),
        black=black,
        white=white,
        as_shot_neutral=neutral,
        tags=tags,
        decoder=f"tifffile, {names.get(compression, f'compression {compression}')}",
        opcode_lists=lists,
        opcode_records=records,
    )
